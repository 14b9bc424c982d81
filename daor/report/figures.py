"""Every figure of the report, built from an experiment directory, with its caption."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from daor.common.vocabulary import BTS, DAOR, SPLITS, VARIANT_NAMES
from daor.evaluation.results import horizon_of
from daor.evaluation.table import row_name
from daor.report.accuracy_curves import accuracy_by_arm, accuracy_figure, baseline_variant
from daor.report.dirichlet_nll import training_figure
from daor.report.experiment import Experiment
from daor.report.policy_graph import policy_figure, pooled
from daor.report.style import png_bytes
from daor.report.view_strips import strips_figure

SPLIT_NAMES = {"train": "training", "test": "test"}
#: The variants compared in the policy graphs, as in the paper's Figures 7 and 8.
POLICY_VARIANTS = ("NB", "DN")
#: The learned policies drawn there: the paper's, and the tree search distilled.
LEARNED = (DAOR, BTS)


@dataclass
class Figure:
    """One rendered figure: file stem, heading, caption and PNG bytes."""

    name: str
    title: str
    caption: str
    png: bytes


@dataclass
class Figures:
    items: list[Figure] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # what could not be drawn, and why


def _seeds(n: int) -> str:
    return f"{n} seed{'s' if n != 1 else ''}"


def chance_level(exp: Experiment) -> float | None:
    """100 / number of classes (%), from any evaluation; None if none is readable."""
    for run in exp.runs:
        ev = run.evaluation(DAOR)
        if ev and ev.get("class_names"):
            return 100.0 / len(ev["class_names"])
    return None


def accuracy_figures(exp: Experiment) -> list[Figure]:
    curves = accuracy_by_arm(exp.summaries)
    chance = chance_level(exp)
    out = []
    for arm in sorted(curves):
        seeds = max(int(c["n"]) for c in curves[arm].values())
        base = baseline_variant(curves[arm])
        caption = (
            f"Test label-prediction accuracy against the number of actions taken after the "
            f"first view, {arm} arm, mean ± 95% CI over {_seeds(seeds)} (error bars). "
            "(a) Naive Bayes (NB) against Dirichlet (DR) state encoding, each with the learned "
            "policy (DAOR, solid, filled) and random actions (Rnd, dashed, open): the paper's "
            "Figure 3. (b) Dirichlet with repeated visits (DR) against Dirichlet with no "
            "revisits (DN), where DN's policies, random included, may only move to unseen "
            "poses: the paper's Figure 4. "
            + (f"(c) The extra baselines for {base}: sequential sweeps (Seq), information gain "
               "from the training confusion (InfoGain), belief tree search distilled into a "
               "recurrent policy (BTS, where planned), and the Oracle, which looks one step "
               "ahead with the true label and so is an upper reference, not a competitor. "
               if base else "")
            + ("The dotted line is chance. " if chance else "")
            + "Colours are per state encoding throughout the report.")
        out.append(Figure(f"accuracy-{arm}", f"Accuracy against the number of actions, {arm} "
                          "arm", caption, png_bytes(accuracy_figure(curves[arm], arm, chance))))
    return out


def _graph_variants(exp: Experiment, arm: str) -> list[str]:
    present = [v for v in VARIANT_NAMES if exp.runs_of(arm, v)]
    wanted = [v for v in POLICY_VARIANTS if v in present]
    return wanted or present


def policy_figures(exp: Experiment, notes: list[str]) -> list[Figure]:
    out = []
    for arm in exp.arms:
        for split in SPLITS:
            panels, seeds = [], 0
            for v, policy in [(v, p) for p in LEARNED for v in _graph_variants(exp, arm)]:
                evs = [e for e in (r.evaluation(policy, split) for r in exp.runs_of(arm, v))
                       if e]
                if evs and horizon_of(evs[0]) >= 1:
                    graph = pooled(evs)
                    panels.append((f"{row_name(v, policy)}: {graph['episodes']} episodes, "
                                   f"{_seeds(len(evs))}", graph))
                    seeds = max(seeds, len(evs))
            if not panels:
                notes.append(f"No policy graph for the {arm} arm on {split} tracks: no "
                             f"daor-*-{split}.json evaluation.")
                continue
            where = SPLIT_NAMES[split]
            caption = (
                f"The learned policies on the {where} tracks of the {arm} arm (the paper's "
                f"Figure {7 if split == 'train' else 8}; BTS, the tree search distilled into a "
                "recurrent policy, where a run has one), "
                + " and ".join(p[0].split(":")[0] for p in panels) + " side by side. "
                "Rows are the actions, a rotation of the gripper by the offset named on the "
                "left; the arrow's length is proportional to the offset's size and it points "
                "right for positive, left for negative rotations. Columns are the steps 1-"
                f"{panels[0][1]['horizon']} of an episode. A line joins action a at step t to "
                "action b at step t+1 when the policy took them one after the other, with a "
                "width proportional to how often it did (relative to the most frequent pair in "
                "the panel); each pair of columns has its own colour. Dot areas show how often "
                "each action was taken at each step. Counts are pooled over "
                f"{_seeds(seeds)}.")
            fig = policy_figure(panels, f"Learned policies, {arm} arm, {where} episodes")
            out.append(Figure(f"policy-{split}-{arm}", f"Policies on {where} tracks, {arm} arm",
                              caption, png_bytes(fig)))
    return out


def training_figures(exp: Experiment, notes: list[str]) -> list[Figure]:
    groups: dict[tuple[str, str], list] = {}
    for run in exp.runs:
        metrics = run.metrics()
        if metrics:
            groups.setdefault((run.arm, run.variant), []).append(metrics)
    if not groups:
        notes.append("No training curves: no run has a metrics.csv.")
        return []
    caption = (
        "Training curves of every model. (a) The mean negative log-likelihood of each "
        "observed belief vector under the Dirichlet distribution of its true object and the "
        "action that led to it, −log Dir(B_t; α_{y,a}) (the paper's Figure 6, for the DR and "
        "DN models; Naive Bayes has no Dirichlet layer). A decreasing curve means that the "
        "belief-update layer is learning. Lines are means over seeds, bands ±1 std; curves "
        "are smoothed by a running mean when the runs are long. (b) Training accuracy of the "
        "label read from the state, under the ε-greedy training policy with dropout on. "
        "(c) The classification loss C_CL (cross-entropy of single-image beliefs). (d) The "
        "action-value loss C_RL (squared TD error of the taken action's value).")
    return [Figure("training-curves", "Dirichlet negative log-likelihood and training curves",
                   caption, png_bytes(training_figure(groups)))]


def _open_store(exp: Experiment, notes: list[str]) -> Any:
    from daor.common.errors import InputError
    from daor.data.store.tracks import TrackStore

    data = exp.manifest.get("data")
    if not data:
        notes.append("No view strips: the manifest names no track store.")
        return None
    try:
        store = TrackStore(Path(data))
    except InputError as err:
        notes.append(f"No view strips: {err}")
        return None
    if not store.is_image_store:
        store.close()
        notes.append(f"No view strips: {data} is a belief store and holds no images.")
        return None
    return store


def _strip_source(exp: Experiment, arm: str) -> tuple[Any, dict[str, Any]] | None:
    """The run and DAOR test evaluation shown for `arm`: the last variant (DN first) whose
    first evaluated seed has sample episodes."""
    for variant in reversed(VARIANT_NAMES):
        for run in exp.runs_of(arm, variant):
            ev = run.evaluation(DAOR)
            if ev and ev.get("samples"):
                return run, ev
    return None


def strip_figures(exp: Experiment, notes: list[str], count: int = 4) -> list[Figure]:
    candidates = []
    for arm in exp.arms:
        found = _strip_source(exp, arm)
        if found is None:
            notes.append(f"No view strips for the {arm} arm: no DAOR test evaluation with "
                         "sample episodes.")
        else:
            candidates.append((arm, *found))
    if not candidates:
        return []
    store = _open_store(exp, notes)
    if store is None:
        return []
    out = []
    with store:
        for arm, run, ev in candidates:
            title = f"{run.variant}-DAOR, {arm} arm, test episodes (model {run.name})"
            caption = (
                f"Views chosen by the {run.variant}-DAOR policy of model {run.name} in "
                f"{min(count, len(ev['samples']))} test episodes of the {arm} arm (one per "
                "row; the episodes start at frames spread over the test tracks). Above each "
                "view: the step, the action that led to it and the gripper angle; below: the "
                "label read from the state after that view and the posterior probability of "
                "the true label. Green frames mark a correct label, red a wrong one.")
            out.append(Figure(f"views-{arm}", f"View strips, {arm} arm", caption,
                              png_bytes(strips_figure(store, ev, title, count))))
    return out


def build_figures(exp: Experiment) -> Figures:
    """All figures the experiment's files allow; what is missing is named in `notes`."""
    result = Figures()
    result.items += accuracy_figures(exp)
    if not exp.runs:
        result.notes.append("Only the accuracy curves: no run directories under runs/ (the "
                            "results come from results.csv).")
        return result
    result.items += policy_figures(exp, result.notes)
    result.items += training_figures(exp, result.notes)
    result.items += strip_figures(exp, result.notes)
    return result
