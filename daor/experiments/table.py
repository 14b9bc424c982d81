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

from daor.atomic import write_text_atomic
from daor.experiments.statistics import excludes_zero, mean_ci

POLICY_LABELS = {
    "random": "Rnd",
    "daor": "DAOR",
    "sequential": "Seq",
    "infogain": "InfoGain",
    "oracle": "Oracle",
}
#: Rows that use the true label: shown, but never bold.
REFERENCE_POLICIES = ("oracle",)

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
    return f"{variant}-{POLICY_LABELS.get(policy, policy)}"


def long_rows(summaries: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (run, policy, number of actions): the content of results.csv."""
    rows = []
    for s in sorted(summaries, key=lambda s: (s["arm"], s["variant"], s["seed"])):
        for policy in POLICY_LABELS:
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


def _by_seed(rows: list[dict[str, Any]]) -> dict:
    """arm → (variant, policy) → seed → accuracy (%) per number of actions."""
    acc: dict = defaultdict(lambda: defaultdict(lambda: defaultdict(dict)))
    for r in rows:
        acc[r["arm"]][(r["variant"], r["policy"])][r["seed"]][r["actions"]] = 100.0 * float(
            r["accuracy"]
        )
    return {
        arm: {key: {s: [v[t] for t in sorted(v)] for s, v in seeds.items()}
              for key, seeds in by_key.items()}
        for arm, by_key in acc.items()
    }


def _summarise(samples: np.ndarray) -> dict[str, Any]:
    mean, ci = mean_ci(samples)
    return {"mean": mean, "std": samples.std(0), "ci": ci, "n": samples.shape[0]}


def aggregate(rows: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, np.ndarray]]]:
    """arm → row → {"mean", "std", "ci" (95% half-width), "n"} over seeds, arrays over actions."""
    return {
        arm: {row_name(*key): _summarise(np.array(list(seeds.values())))
              for key, seeds in by_key.items()}
        for arm, by_key in _by_seed(rows).items()
    }


def paired_differences(rows: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, Any]]]:
    """arm → row → summary of (policy − random) on the same model, per seed, in points.

    Both policies of a pair ran on the same trained model and the same start frames, so the
    per-seed difference removes what the seeds share; only seeds with both are used.
    """
    out: dict = {}
    for arm, by_key in _by_seed(rows).items():
        out[arm] = {}
        for (variant, policy), seeds in by_key.items():
            base = by_key.get((variant, "random"))
            if policy == "random" or base is None:
                continue
            common = sorted(set(seeds) & set(base))
            if common:
                d = np.array([np.subtract(seeds[s], base[s]) for s in common])
                out[arm][row_name(variant, policy)] = _summarise(d)
    return out


def format_cell(mean: float, ci: float, signed: bool = False) -> str:
    """'51.2 ± 3.4' (or '+2.1 ± 0.8' when `signed`); the mean alone without an interval."""
    value = f"{mean:+.1f}" if signed else f"{mean:.1f}"
    return value if not np.isfinite(ci) else f"{value} ± {ci:.1f}"


def _order(rows: list[str]) -> list[str]:
    variants = ["NB", "DR", "DN"]
    labels = list(POLICY_LABELS.values())
    return sorted(
        rows,
        key=lambda r: (
            labels.index(r.split("-", 1)[1]) >= 2,
            variants.index(r.split("-")[0]) if r.split("-")[0] in variants else 9,
            labels.index(r.split("-", 1)[1]),
        ),
    )


def markdown_table(rows: list[dict[str, Any]], title: str = "") -> str:
    """Markdown: per arm, this run's table then the paper's for the same rows."""
    agg = aggregate(rows)
    parts = [f"# {title}\n" if title else ""]
    for arm in sorted(agg):
        table = agg[arm]
        names = _order(list(table))
        steps = len(next(iter(table.values()))["mean"])
        seeds = max(v["n"] for v in table.values())
        ranked = [
            n for n in names if not any(n.endswith(POLICY_LABELS[p]) for p in REFERENCE_POLICIES)
        ]
        best = [max((table[n]["mean"][t] for n in ranked), default=None) for t in range(steps)]
        head = "| policy | " + " | ".join(str(t) for t in range(steps)) + " |"
        sep = "|---|" + "---|" * steps
        spread = "mean ± 95% CI" if seeds > 1 else "one seed, no interval"
        parts += [
            f"## {arm.capitalize()} arm: test accuracy (%) after 0-{steps - 1} actions, "
            f"{spread} over {seeds} seed{'s' if seeds != 1 else ''}\n",
            head,
            sep,
        ]
        for n in names:
            cells = []
            for t in range(steps):
                mean = table[n]["mean"][t]
                cell = format_cell(mean, table[n]["ci"][t])
                if n in ranked and best[t] is not None and np.isclose(mean, best[t]):
                    cell = f"**{cell}**"
                cells.append(cell)
            parts.append(f"| {n} | " + " | ".join(cells) + " |")
        diffs = paired_differences(rows).get(arm, {})
        if diffs:
            parts += [
                "",
                f"Paired difference to random actions on the same model (points, {spread} "
                "over seeds); bold where the interval excludes 0:",
                "",
                head.replace("policy", "policy − Rnd"),
                sep,
            ]
            for n in _order(list(diffs)):
                cells = []
                for t in range(steps):
                    mean, ci = diffs[n]["mean"][t], diffs[n]["ci"][t]
                    cell = format_cell(mean, ci, signed=True)
                    cells.append(f"**{cell}**" if excludes_zero(mean, ci) else cell)
                parts.append(f"| {n} | " + " | ".join(cells) + " |")
        paper = PAPER_TABLE3.get(arm, {})
        if paper:
            parts += [
                "",
                f"Paper, GERMS, {arm} arm (Malmir et al. 2016, Table 3), for reference:",
                "",
                head.replace("policy", "paper"),
                "|---|" + "---|" * 6,
            ]
            parts += [
                f"| {n} | " + " | ".join(f"{x:.1f}" for x in v) + " |" for n, v in paper.items()
            ]
        parts.append("")
    parts.append(
        "Bold: the best mean of each column among the policies that do not see the "
        "true label (Oracle does, as an upper reference)."
    )
    return "\n".join(parts) + "\n"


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


def write_tables(out_dir: Any, summaries: list[dict[str, Any]], title: str = "") -> str:
    """Write DIR/results.csv and DIR/table.md atomically; return the Markdown."""
    from pathlib import Path

    rows = long_rows(summaries)
    md = markdown_table(rows, title)
    write_text_atomic(Path(out_dir) / "results.csv", results_csv(rows))
    write_text_atomic(Path(out_dir) / "table.md", md)
    return md
