"""The analogue of the paper's Table 3: accuracy (%) after 0-5 actions, mean ± 95% CI over
seeds, per arm, with the best of each column in bold, the paired difference of every policy
to random actions on the same model, and the paper's GERMS numbers beside.
"""

from __future__ import annotations

import csv
import io
from collections import defaultdict
from typing import Any

import numpy as np

from daor.common.vocabulary import DAOR, INFOGAIN, POLICY_KEYS, RANDOM, RowName
from daor.evaluation.document import Cell, Document, Heading, Paragraph, Table, to_markdown
from daor.evaluation.statistics import excludes_zero, mean_ci

#: Table 3 of Malmir et al. (2016), GERMS, accuracy (%) after 0-5 actions.
PAPER_TABLE3: dict[str, dict[str, list[float]]] = {
    "right": {
        "NB-Rnd": [31.3, 38.1, 41.3, 43.4, 45.0, 46.1],
        "NB-DAOR": [31.3, 42.1, 45.8, 48.0, 48.3, 49.0],
        "DR-Rnd": [40.3, 48.7, 51.9, 53.6, 54.6, 55.2],
        "DR-DAOR": [40.3, 49.7, 51.6, 53.0, 52.5, 52.6],
        "DN-Rnd": [39.4, 47.8, 50.8, 52.5, 53.6, 54.3],
        "DN-DAOR": [39.3, 48.4, 53.1, 55.4, 57.0, 57.1],
    },
    "left": {
        "NB-Rnd": [32.7, 39.5, 42.9, 44.9, 46.3, 47.4],
        "NB-DAOR": [32.7, 43.7, 47.5, 49.6, 50.0, 50.6],
        "DR-Rnd": [43.7, 52.5, 55.8, 57.5, 58.6, 59.3],
        "DR-DAOR": [43.7, 53.0, 54.9, 55.9, 55.5, 55.4],
        "DN-Rnd": [45.4, 54.5, 58.0, 60.0, 61.1, 61.9],
        "DN-DAOR": [45.4, 56.3, 60.7, 62.8, 64.1, 64.6],
    },
}
CSV_COLUMNS = ("arm", "variant", "policy", "row", "seed", "actions", "accuracy")


def row_name(variant: str, policy: str) -> str:
    """The shown name of a row, e.g. 'DN-DAOR'."""
    return str(RowName(variant, policy))


def long_rows(summaries: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (run, policy, number of actions): the content of results.csv."""
    rows = []
    for s in sorted(summaries, key=lambda s: (s["arm"], s["variant"], s["seed"])):
        for policy in POLICY_KEYS:
            for t, acc in enumerate(s.get(policy) or []):
                rows.append(
                    {
                        "arm": s["arm"],
                        "variant": s["variant"],
                        "policy": policy,
                        "row": row_name(s["variant"], policy),
                        "seed": s["seed"],
                        "actions": t,
                        "accuracy": acc,
                    }
                )
    return rows


def _by_seed(rows: list[dict[str, Any]]) -> dict[str, dict[RowName, dict[int, list[float]]]]:
    """arm → row (in table order) → seed → accuracy (%) per number of actions."""
    acc: dict = defaultdict(lambda: defaultdict(lambda: defaultdict(dict)))
    for r in rows:
        acc[r["arm"]][RowName(r["variant"], r["policy"])][r["seed"]][r["actions"]] = (
            100.0 * float(r["accuracy"])
        )
    return {
        arm: {key: {s: [v[t] for t in sorted(v)] for s, v in by_key[key].items()}
              for key in sorted(by_key, key=RowName.sort_key)}
        for arm, by_key in acc.items()
    }


def _summarise(samples: np.ndarray) -> dict[str, Any]:
    mean, ci = mean_ci(samples)
    return {"mean": mean, "std": samples.std(0), "ci": ci, "n": samples.shape[0]}


def _aggregate(rows: list[dict[str, Any]]) -> dict[str, dict[RowName, dict[str, Any]]]:
    return {
        arm: {key: _summarise(np.array(list(seeds.values()))) for key, seeds in by_key.items()}
        for arm, by_key in _by_seed(rows).items()
    }


def _paired(rows: list[dict[str, Any]], to: str = RANDOM,
            skip: tuple[str, ...] = ()) -> dict[str, dict[RowName, dict[str, Any]]]:
    out: dict = {}
    for arm, by_key in _by_seed(rows).items():
        out[arm] = {}
        for key, seeds in by_key.items():
            base = by_key.get(RowName(key.variant, to))
            if key.policy in (to, *skip) or base is None:
                continue
            common = sorted(set(seeds) & set(base))
            if common:  # an evaluation of a shorter horizon pairs over the actions it has
                n = min(min(len(seeds[s]), len(base[s])) for s in common)
                d = np.array([np.subtract(seeds[s][:n], base[s][:n]) for s in common])
                out[arm][key] = _summarise(d)
    return out


def _paired_rows(a: dict[int, list[float]], b: dict[int, list[float]] | None,
                 ) -> dict[str, Any] | None:
    """Summary over the seeds both have of a − b (b None: a − a's own first column)."""
    common = sorted(set(a) & set(b)) if b is not None else sorted(a)
    if not common:
        return None
    d = np.array([np.subtract(a[s], b[s] if b is not None else a[s][0]) for s in common])
    return _summarise(d)


def claim_differences(rows: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, Any]]]:
    """arm → claim → summary over seeds (points) of the paired difference that tests it:

    - (a) the Dirichlet state beats Naive Bayes: DR-Rnd − NB-Rnd and DN-Rnd − NB-Rnd (the same
      seed's trunk, the same start frames; random turns, so that the policies' skill is not
      in it);
    - (b) the learned policy beats random turns: DN-DAOR − DN-Rnd (DR where there is no DN);
    - (c) accuracy rises with views: DN-Rnd and DN-DAOR after t actions − after 0;
    - and the learned policy against the heuristic: DN-DAOR − DN-InfoGain (DR where there is
      no DN), where InfoGain was run.
    Only the claims whose rows were run."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for arm, by_key in _by_seed(rows).items():
        claims: dict[str, dict[str, Any] | None] = {}

        def get(variant: str, policy: str, by_key=by_key) -> dict[int, list[float]] | None:
            return by_key.get(RowName(variant, policy))

        nb = get("NB", RANDOM)
        for v in ("DR", "DN"):
            if nb is not None and get(v, RANDOM) is not None:
                claims[f"(a) {v}-Rnd − NB-Rnd"] = _paired_rows(get(v, RANDOM), nb)
        learned = next((v for v in ("DN", "DR") if get(v, DAOR) and get(v, RANDOM)), None)
        if learned is not None:
            claims[f"(b) {learned}-DAOR − {learned}-Rnd"] = _paired_rows(get(learned, DAOR),
                                                                       get(learned, RANDOM))
            for policy, name in ((RANDOM, "Rnd"), (DAOR, "DAOR")):
                claims[f"(c) {learned}-{name} after t − after 0"] = _paired_rows(
                    get(learned, policy), None)
            if get(learned, INFOGAIN) is not None:
                claims[f"{learned}-DAOR − {learned}-InfoGain"] = _paired_rows(
                    get(learned, DAOR), get(learned, INFOGAIN))
        out[arm] = {k: v for k, v in claims.items() if v is not None}
    return out


def _named(by_arm: dict[str, dict[RowName, Any]]) -> dict[str, dict[str, Any]]:
    return {arm: {str(k): v for k, v in table.items()} for arm, table in by_arm.items()}


def aggregate(rows: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, np.ndarray]]]:
    """arm → row name → {"mean", "std", "ci" (95% half-width), "n"} over seeds, arrays over
    actions; rows in table order."""
    return _named(_aggregate(rows))


def paired_differences(rows: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, Any]]]:
    """arm → row name → summary of (policy − random) on the same model, per seed, in points.

    Both policies of a pair ran on the same trained model and the same start frames, so the
    per-seed difference removes what the seeds share; only seeds with both are used.
    """
    return _named(_paired(rows))


def format_cell(mean: float, ci: float, signed: bool = False) -> str:
    """'51.2 ± 3.4' (or '+2.1 ± 0.8' when `signed`); the mean alone without an interval."""
    value = f"{mean:+.1f}" if signed else f"{mean:.1f}"
    return value if not np.isfinite(ci) else f"{value} ± {ci:.1f}"


def _row(key: RowName, summary: dict[str, Any], signed: bool, bold: list[bool]) -> list[Cell]:
    cells = [Cell(format_cell(m, c, signed), b)
             for m, c, b in zip(summary["mean"], summary["ci"], bold, strict=True)]
    return [Cell(str(key)), *cells]


def _paired_blocks(diffs: dict[RowName, dict[str, Any]], against: str, base: str,
                   head: list[str], spread: str) -> Document:
    """A paragraph and a table of paired differences to `base`, bold where the interval
    excludes 0."""
    return [
        Paragraph(f"Paired difference to {against} on the same model (points, {spread} over "
                  "seeds); bold where the interval excludes 0:"),
        Table([f"policy − {base}", *head], [
            _row(k, d, True, [bool(excludes_zero(m, c))
                              for m, c in zip(d["mean"], d["ci"], strict=True)])
            for k, d in diffs.items()
        ]),
    ]


def table_document(rows: list[dict[str, Any]], title: str = "") -> Document:
    """Per arm, this run's table then the paper's for the same rows, as a document."""
    agg, diffs_by_arm = _aggregate(rows), _paired(rows)
    to_daor = _paired(rows, DAOR, skip=(RANDOM,))
    doc: Document = [Heading(title)] if title else []
    for arm in sorted(agg):
        table = agg[arm]
        steps = len(next(iter(table.values()))["mean"])
        seeds = max(v["n"] for v in table.values())
        ranked = [k for k in table if not k.sees_label]
        best = [max((table[k]["mean"][t] for k in ranked), default=None) for t in range(steps)]
        head = [str(t) for t in range(steps)]
        spread = "mean ± 95% CI" if seeds > 1 else "one seed, no interval"
        doc.append(Heading(f"{arm.capitalize()} arm: test accuracy (%) after 0-{steps - 1} "
                           f"actions, {spread} over {seeds} seed{'s' if seeds != 1 else ''}", 2))
        doc.append(Table(["policy", *head], [
            _row(k, v, False, [k in ranked and b is not None and bool(np.isclose(m, b))
                               for m, b in zip(v["mean"], best, strict=True)])
            for k, v in table.items()
        ]))
        for diffs, against, base in ((diffs_by_arm.get(arm, {}), "random actions", "Rnd"),
                                     (to_daor.get(arm, {}), "the learned policy (DAOR)", "DAOR")):
            if diffs:
                doc += _paired_blocks(diffs, against, base, head, spread)
        claims = claim_differences(rows).get(arm, {})
        if claims:
            doc.append(Paragraph(f"The paper's claims as paired differences (points, {spread} "
                                 "over seeds); bold where the interval excludes 0:"))
            doc.append(Table(["claim", *head], [
                [Cell(name), *(Cell(format_cell(m, c, True), bool(excludes_zero(m, c)))
                               for m, c in zip(d["mean"], d["ci"], strict=True))]
                for name, d in claims.items()
            ]))
        paper = PAPER_TABLE3.get(arm, {})
        if paper:
            doc.append(Paragraph(f"Paper, GERMS, {arm} arm (Malmir et al. 2016, Table 3), "
                                 "for reference:"))
            width = len(next(iter(paper.values())))
            doc.append(Table(["paper", *(str(t) for t in range(width))], [
                [Cell(n), *(Cell(f"{x:.1f}") for x in v)] for n, v in paper.items()
            ]))
    doc.append(Paragraph("Bold: the best mean of each column among the policies that do not "
                         "see the true label (Oracle does, as an upper reference)."))
    return doc


def markdown_table(rows: list[dict[str, Any]], title: str = "") -> str:
    """Markdown: per arm, this run's table then the paper's for the same rows."""
    return to_markdown(table_document(rows, title))


def results_csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows({**r, "accuracy": f"{float(r['accuracy']):.6f}"} for r in rows)
    return buf.getvalue()


def read_results_csv(text: str) -> list[dict[str, Any]]:
    return [
        {
            **r,
            "seed": int(r["seed"]),
            "actions": int(r["actions"]),
            "accuracy": float(r["accuracy"]),
        }
        for r in csv.DictReader(io.StringIO(text))
    ]
