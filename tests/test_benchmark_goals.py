"""The benchmarks' goals are data: the pass/fail of a result and its table both come from
them (benchmarks/goals.py, benchmarks/report.py; torch-free, so a stored result renders)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))

import goals  # noqa: E402
import report  # noqa: E402

STORED = BENCHMARKS / "results" / "bench_full_2026-12-12_idle.json"


def test_a_goal_is_met_by_its_measurement_and_threshold() -> None:
    fast = {"decision_latency_ms": {"median": 2.5}, "latency": {}}
    slow = {"decision_latency_ms": {"median": 3.0}, "latency": {"onnxruntime": {"median": 1.0}}}
    met = goals.goals_met(fast, goals.DECISION)
    assert met == {"decision_median_under_3ms": True,
                   "decision_onnxruntime_median_under_3ms": False}  # no onnxruntime: not met
    assert goals.goals_met(slow, goals.DECISION) == {
        "decision_median_under_3ms": False, "decision_onnxruntime_median_under_3ms": True}
    assert goals.ONNX_DECISION_MEDIAN.shown == "< 3" and goals.ENV_TRANSITIONS.shown == ">= 1e6"


def test_every_goal_has_one_key_and_a_stored_result_renders() -> None:
    keys = [g.key for g in goals.GOALS]
    assert len(keys) == len(set(keys))
    results = json.loads(STORED.read_text())
    table = report.table(results)
    for line in (g.label for g in goals.GOALS[:1] + goals.DECISION[:1]):
        assert line in table, line
