"""The benchmarks' goals, each declared once, by section: its key in the results' `goals`, the
label of its table row, what it measures and its threshold. Both the `goals` dictionary of a
run and the goal column of the table (benchmarks/report.py) come from these. Torch-free.

A goal whose measurement is unavailable (None: no live environment, no onnxruntime) is not met.
"""

from __future__ import annotations

import operator
from collections.abc import Callable
from dataclasses import dataclass

#: The comparisons a goal may make, by the symbol the table shows.
COMPARISONS: dict[str, Callable[[float, float], bool]] = {">=": operator.ge, "<": operator.lt}


@dataclass(frozen=True)
class Goal:
    """A goal, met when `measured(results) <comparison> threshold`: `results` is the whole
    results dictionary, its headline keys included (benchmarks/report.py, `headline`)."""

    key: str  # its key in the results' `goals`
    label: str  # the label of its table row (rows may add the encoding, the mode, ...)
    measured: Callable[[dict], float | None]  # the measurement, None when unavailable
    comparison: str  # a key of COMPARISONS
    threshold: float
    spec: str = "g"  # the format of the threshold in the table

    def __post_init__(self) -> None:
        if self.comparison not in COMPARISONS:
            raise ValueError(f"comparison {self.comparison!r} is not one of {list(COMPARISONS)}")

    def met(self, results: dict) -> bool:
        """Whether the measurement in `results` is there and meets the goal."""
        value = self.measured(results)
        return value is not None and COMPARISONS[self.comparison](value, self.threshold)

    @property
    def shown(self) -> str:
        """The goal as the table's goal column shows it, e.g. `>= 1e6`."""
        return f"{self.comparison} {self.threshold:{self.spec}}".replace("e+0", "e")


# ---------------------------------------------------------------- training (training.py)

TRAIN_VS_BARE_CNN = Goal(
    key="train_within_10pct_of_bare_cnn", label="full step / bare CNN step",
    measured=lambda r: r["train_vs_bare_cnn"], comparison=">=", threshold=0.9, spec=".2f",
)
TRAINING = (TRAIN_VS_BARE_CNN,)

# ---------------------------------------------------------------- environment (environment.py)

ENV_TRANSITIONS = Goal(
    key="env_1e6_transitions_per_s", label="env transitions/s, batch 128",
    measured=lambda r: min(r["env_transitions_per_s"].values()), comparison=">=",
    threshold=1e6,
)
LIVE_STEPS = Goal(
    key="live_300_steps_per_s", label="live env steps/s (1 process)",
    measured=lambda r: r["live_steps_per_s"], comparison=">=", threshold=300.0,
)
ENVIRONMENT = (ENV_TRANSITIONS, LIVE_STEPS)

# ---------------------------------------------------------------- decision (decision.py)

DECISION_MEDIAN = Goal(
    key="decision_median_under_3ms", label="decision latency ms, median",
    measured=lambda r: r["decision_latency_ms"]["median"], comparison="<", threshold=3.0,
)
ONNX_DECISION_MEDIAN = Goal(
    key="decision_onnxruntime_median_under_3ms",
    label="decision latency ms, median (onnxruntime)",
    measured=lambda r: (r["latency"].get("onnxruntime") or {}).get("median"), comparison="<",
    threshold=3.0,
)
DECISION = (DECISION_MEDIAN, ONNX_DECISION_MEDIAN)

#: Every goal, in the order of the results' `goals`.
GOALS = TRAINING + ENVIRONMENT + DECISION


def goals_met(results: dict, goals: tuple[Goal, ...] = GOALS) -> dict[str, bool]:
    """The results' `goals`: whether each goal is met, by its key."""
    return {goal.key: goal.met(results) for goal in goals}
