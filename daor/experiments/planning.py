"""Planning a run's BTS policy, and the reference it is read against: the one place
`daor plan` and `daor reproduce` plan, so that both leave the same files.

The plan (`daor.bts.plan`) writes RUN/policies/bts; then the one-step oracle is evaluated on
the training split (RUN/eval, as `daor evaluate --policy oracle --split train` would) and its
accuracy recorded in the plan's summary beside the search's: both see the true label.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from daor.bts.plan import PlanConfig, plan
from daor.common.atomic import write_text_atomic
from daor.common.vocabulary import ORACLE
from daor.evaluation.accuracy import SplitOutputs, evaluate
from daor.evaluation.results import write_evaluation
from daor.evaluation.trained_run import TrainedRun
from daor.run.directory import BTS_SUMMARY


def plan_run(run_dir: str | Path, config: PlanConfig, resume: bool = False,
             progress: Callable[[int, int, dict[str, float]], None] | None = None,
             cache: SplitOutputs | None = None) -> tuple[Path, dict[str, Any]]:
    """Plan the run's BTS policy and record the oracle's reference; (its folder, summary).

    The run and its store are read once: the oracle's evaluation on the training split gives
    the plan its network, environment and per-frame beliefs. `cache` lets the caller's later
    evaluations reuse the training frames' trunk outputs.
    """
    run = TrainedRun.load(run_dir)  # fails early, with one line, on a run that is not one
    cache = SplitOutputs() if cache is None else cache
    oracle, env = evaluate(run, [ORACLE], run.config.no_revisit, config.depth, "train",
                           cache=cache)
    out = plan(run_dir, config, resume=resume, progress=progress, network=run.net,
               training=(env, cache.of(run, env)[0]))
    write_evaluation(run.path, oracle[0].to_json(env, env.num_actions))
    return out, reference_accuracy(out, oracle[0].accuracy)


def reference_accuracy(out: Path, one_step_oracle: list[float]) -> dict[str, Any]:
    """Record the one-step oracle's accuracy on the training split beside the search's (both
    see the true label) in the plan's summary; return the summary."""
    path = out / BTS_SUMMARY
    summary = json.loads(path.read_text())
    summary["one_step_oracle_train"] = list(one_step_oracle)
    write_text_atomic(path, json.dumps(summary, indent=2))
    return summary
