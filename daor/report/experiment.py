"""Reading an experiment directory written by `daor reproduce`: manifest, runs, evaluations."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from daor.common.errors import InputError
from daor.common.vocabulary import POLICY_KEYS, RUN_GLOB, VARIANTS, RunName, variant_order
from daor.evaluation.table import read_results_csv
from daor.experiments.directory import RESULTS_NAME, RUNS_DIR, read_manifest, run_path
from daor.run.directory import CONFIG_NAME, eval_path
from daor.run.directory import read_metrics as read_metric_rows


@dataclass(frozen=True)
class Run:
    """One trained model of the grid and where its files are."""

    name: str
    variant: str
    arm: str
    seed: int
    path: Path
    no_revisit: bool

    def evaluation(self, policy: str, split: str = "test") -> dict[str, Any] | None:
        """The run's eval JSON for `policy` on `split`, or None if it was not written."""
        path = eval_path(self.path, policy, self.no_revisit, split)
        if not path.exists():
            return None
        try:
            return json.loads(path.read_text())
        except ValueError as err:
            raise InputError(f"{path}: not valid JSON ({err})") from None

    def metrics(self) -> dict[str, np.ndarray]:
        """metrics.csv as column → float array ({} if there is none)."""
        return read_metrics(self.path)


@dataclass
class Experiment:
    """An experiment directory: its manifest, its runs, and its results."""

    path: Path
    manifest: dict[str, Any]
    runs: list[Run] = field(default_factory=list)
    #: Per-run test accuracy by policy (what write_tables takes): from the runs' eval files,
    #: and, for a run whose folder is gone or unevaluated, from results.csv.
    summaries: list[dict[str, Any]] = field(default_factory=list)
    #: What the report says is missing: runs read from results.csv alone, runs of the
    #: manifest with no results anywhere.
    missing: list[str] = field(default_factory=list)

    @classmethod
    def load(cls, path: str | Path) -> Experiment:
        """Read DIR; raise InputError if it is missing or holds no results."""
        root = Path(path)
        if not root.exists():
            raise InputError(f"{root}: no such experiment directory")
        if not root.is_dir():
            raise InputError(f"{root}: not a directory, expected an experiment directory")
        manifest = read_manifest(root)
        exp = cls(root, manifest, find_runs(root, manifest))
        exp.summaries = _summaries_from_runs(exp)
        evaluated = {s["name"] for s in exp.summaries}
        tabled = _summaries_from_csv(root)
        if exp.summaries:  # rows of runs or evaluations gone since are kept, and said to be
            by_name = {s["name"]: s for s in tabled}
            for s in exp.summaries:
                kept = by_name.get(s["name"], {})
                lost = [k for k in kept if k not in s and k not in _SUMMARY_KEYS]
                s.update({k: kept[k] for k in lost})
                if lost:
                    exp.missing.append(f"{s['name']}: no evaluation of {', '.join(lost)} in "
                                       f"its run folder; those rows are those of {RESULTS_NAME}")
            gone = [s for s in tabled if s["name"] not in evaluated]
            exp.summaries += gone
            exp.missing += [f"{s['name']}: its run folder is missing or not evaluated; its "
                            f"rows are those of {RESULTS_NAME}" for s in gone]
        else:
            exp.summaries = tabled
        found = {s["name"] for s in exp.summaries}
        exp.missing += [f"{name}: in the manifest, with no results in runs/ or {RESULTS_NAME}"
                        for name in manifest.get("runs", []) if name not in found]
        if not exp.summaries:
            raise InputError(f"{root}: holds no results (no {RESULTS_NAME} and no evaluated runs "
                             "under runs/); run `daor reproduce --out DIR` first")
        return exp

    @property
    def arms(self) -> list[str]:
        return sorted({s["arm"] for s in self.summaries})

    def runs_of(self, arm: str, variant: str) -> list[Run]:
        return [r for r in self.runs if r.arm == arm and r.variant == variant]


#: The keys of a summary that are not a policy's accuracy.
_SUMMARY_KEYS = ("name", "variant", "arm", "seed")


def find_runs(root: Path, manifest: dict[str, Any]) -> list[Run]:
    """The runs named in the manifest (or all of runs/*) that exist, in variant order."""
    names = manifest.get("runs") or sorted(p.name for p in (root / RUNS_DIR).glob(RUN_GLOB))
    runs = []
    for name in names:
        parsed = RunName.parse(name)
        path = run_path(root, name)
        if parsed is None or not path.is_dir():
            continue
        config = _read_json(path / CONFIG_NAME)
        variant = VARIANTS.get(parsed.variant)
        runs.append(Run(name, parsed.variant, str(config.get("arm", parsed.arm)),
                        int(config.get("seed", parsed.seed)), path,
                        bool(config.get("no_revisit", variant is not None and variant.no_revisit))))
    return sorted(runs, key=lambda r: (r.arm, variant_order(r.variant), r.variant, r.seed))


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _summaries_from_runs(exp: Experiment) -> list[dict[str, Any]]:
    policies = exp.manifest.get("policies") or list(POLICY_KEYS)
    out = []
    for run in exp.runs:
        s: dict[str, Any] = {"name": run.name, "variant": run.variant, "arm": run.arm,
                             "seed": run.seed}
        for policy in policies:
            ev = run.evaluation(policy)
            if ev is not None:
                s[policy] = ev["accuracy"]
        if len(s) > 4:
            out.append(s)
    return out


def _summaries_from_csv(root: Path) -> list[dict[str, Any]]:
    path = root / RESULTS_NAME
    if not path.exists():
        return []
    try:
        rows = read_results_csv(path.read_text())
    except (KeyError, ValueError) as err:
        raise InputError(f"{path}: not a results table ({err})") from None
    runs: dict[tuple[str, str, int], dict[str, Any]] = {}
    for r in sorted(rows, key=lambda r: r["actions"]):
        key = (r["arm"], r["variant"], r["seed"])
        s = runs.setdefault(key, {"name": str(RunName(key[1], key[0], key[2])), "variant": key[1],
                                  "arm": key[0], "seed": key[2]})
        s.setdefault(r["policy"], []).append(r["accuracy"])
    return list(runs.values())


def read_metrics(run_dir: Path) -> dict[str, np.ndarray]:
    """A run's metrics.csv as column → float array (NaN where empty); {} if missing."""
    rows = read_metric_rows(run_dir)
    if not rows:
        return {}
    return {k: np.array([_float(r.get(k)) for r in rows]) for k in rows[0]}


def _float(value: str | None) -> float:
    try:
        return float(value) if value not in (None, "") else float("nan")
    except ValueError:
        return float("nan")
