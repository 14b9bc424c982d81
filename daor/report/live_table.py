"""The recorded and the live (closed-loop) evaluation of the same runs, side by side.

`daor evaluate RUN --live` renders each view at the exact angle turned to; the recorded
evaluation reads the nearest recorded frame. Where runs of an experiment have both (under the
run's own revisit rule), the report shows them per policy, mean ± 95% CI over those runs, and
the paired difference live − recorded, so that the effect of nearest-frame quantisation
(and of the new scenes a live episode draws) is visible.
"""

from __future__ import annotations

import numpy as np

from daor.common.vocabulary import POLICY_KEYS, VARIANT_NAMES
from daor.evaluation.document import Cell, Document, Heading, Table, to_markdown
from daor.evaluation.statistics import mean_ci
from daor.evaluation.table import format_cell, row_name
from daor.report.experiment import Experiment


def live_document(exp: Experiment) -> Document | None:
    """Recorded, live and live − recorded accuracy (%) per arm, variant and policy; None
    when no run has a live evaluation."""
    doc: Document = []
    for arm in exp.arms:
        rows = []
        for variant in VARIANT_NAMES:
            runs = exp.runs_of(arm, variant)
            for policy in POLICY_KEYS:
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
                    rows.append([Cell(f"{name} {label}"), Cell(str(len(pairs))),
                                 *(Cell(format_cell(m, c, signed))
                                   for m, c in zip(mean, ci, strict=True))])
        if rows:
            steps = len(rows[0]) - 2
            doc += [Heading(f"{arm.capitalize()} arm: recorded and live accuracy (%)", 3),
                    Table(["policy", "runs", *(str(t) for t in range(steps))], rows)]
    return doc or None


def live_table(exp: Experiment) -> str | None:
    """`live_document` as Markdown (None when no run has a live evaluation)."""
    doc = live_document(exp)
    return None if doc is None else to_markdown(doc)
