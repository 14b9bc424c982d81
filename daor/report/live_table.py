"""The recorded and the live (closed-loop) evaluation of the same runs, side by side.

`daor evaluate RUN --live` renders each view at the exact angle turned to; the recorded
evaluation reads the nearest recorded frame. Where runs of an experiment have both (under the
run's own revisit rule), the report shows them per policy, mean ± 95% CI over those runs, and
the paired difference live − recorded, so that the effect of nearest-frame quantisation
(and of the new scenes a live episode draws) is visible.
"""

from __future__ import annotations

import numpy as np

from daor.experiments.statistics import mean_ci
from daor.experiments.table import POLICY_LABELS, format_cell, row_name
from daor.report.experiment import VARIANT_ORDER, Experiment


def live_table(exp: Experiment) -> str | None:
    """Markdown: recorded, live and live − recorded accuracy (%) per arm, variant and policy;
    None when no run has a live evaluation."""
    out = []
    for arm in exp.arms:
        rows = []
        for variant in VARIANT_ORDER:
            runs = exp.runs_of(arm, variant)
            for policy in POLICY_LABELS:
                pairs = [(r.evaluation(policy), r.evaluation(policy, "live")) for r in runs]
                pairs = [(a, b) for a, b in pairs if a is not None and b is not None]
                if not pairs:
                    continue
                recorded = 100 * np.array([a["accuracy"] for a, _ in pairs])
                live = 100 * np.array([b["accuracy"] for _, b in pairs])
                name = row_name(variant, policy)
                for label, x, signed in (("recorded", recorded, False), ("live", live, False),
                                         ("live − recorded", live - recorded, True)):
                    mean, ci = mean_ci(x)
                    cells = [format_cell(m, c, signed) for m, c in zip(mean, ci, strict=True)]
                    rows.append(f"| {name} {label} | {len(pairs)} | {' | '.join(cells)} |")
        if rows:
            steps = len(rows[0].split("|")) - 4
            out += [f"### {arm.capitalize()} arm: recorded and live accuracy (%)", "",
                    "| policy | runs | " + " | ".join(str(t) for t in range(steps)) + " |",
                    "|---|---|" + "---|" * steps, *rows, ""]
    return "\n".join(out) if out else None
