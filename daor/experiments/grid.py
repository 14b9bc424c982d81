"""The paper's experiment grid (Table 3): models × arms × seeds, and what each run does.

Models: NB (Naive Bayes), DR (Dirichlet, repeats allowed), DN (Dirichlet, no revisits). Each
model is evaluated on the test tracks of its arm with the learned policy (DAOR), random
actions (Rnd, the paper's baseline) and the extra baselines, all under the model's own
revisit rule: the paper's DN-RND is also forced to visit novel poses.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch

from daor.atomic import remove_stale_temporaries, write_text_atomic
from daor.bts.plan import PlanConfig
from daor.evaluation.accuracy import evaluate
from daor.evaluation.results import read_evaluation, write_evaluation
from daor.evaluation.trained_run import TrainedRun
from daor.experiments.directory import run_path
from daor.experiments.planning import plan_run
from daor.train.config import preset
from daor.train.recipes import train
from daor.train.run_dir import EVAL_DIR, SUMMARY_NAME, TIMINGS_NAME, eval_path, planned
from daor.vocabulary import BTS, DAOR, POLICY_KEYS, VARIANT_NAMES, VARIANTS, RunName

#: The policies of Table 3 first, then the extra baselines.
GRID_POLICIES = POLICY_KEYS
VISUALISED_SPLITS = ("train",)  # the DAOR policy is also run on training tracks (Fig. 7)


@dataclass(frozen=True)
class RunSpec:
    """One model of the grid: everything that makes it differ from the others."""

    variant: str
    arm: str
    seed: int
    data: str
    out_dir: str
    preset: str = "quick"
    overrides: tuple[tuple[str, Any], ...] = ()
    policies: tuple[str, ...] = GRID_POLICIES
    steps: int = 5
    threads: int = 0

    @property
    def name(self) -> str:
        return str(RunName(self.variant, self.arm, self.seed))

    @property
    def run_dir(self) -> Path:
        return run_path(self.out_dir, self.name)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def expected_outputs(spec: RunSpec) -> list[Path]:
    """The files a finished run has; a rerun skips runs that have them all."""
    no_revisit = VARIANTS[spec.variant].no_revisit
    evals = [eval_path(spec.run_dir, p, no_revisit, "test") for p in spec.policies]
    evals += [eval_path(spec.run_dir, DAOR, no_revisit, s) for s in VISUALISED_SPLITS]
    return [spec.run_dir / SUMMARY_NAME, *evals]


def is_finished(spec: RunSpec) -> bool:
    return all(p.exists() for p in expected_outputs(spec))


def run_one(spec: RunSpec, progress: Any = None) -> dict[str, Any]:
    """Train (or resume) one model and evaluate every policy; return a short summary."""
    if spec.threads:
        torch.set_num_threads(spec.threads)
    encoding, no_revisit = VARIANTS[spec.variant].encoding, VARIANTS[spec.variant].no_revisit
    if not is_finished(spec):
        timings: dict[str, Any] = {}
        began = time.perf_counter()
        config = preset(
            spec.preset,
            data=spec.data,
            out=str(spec.run_dir),
            encoding=encoding,
            no_revisit=no_revisit,
            arm=spec.arm,
            seed=spec.seed,
            **dict(spec.overrides),
        )
        if not (spec.run_dir / SUMMARY_NAME).exists():
            train(config, resume=True, progress=progress)
            timings["train"] = _lap(timings, began)
        cache: dict = {}  # the trunk runs once per frame of each split, the plan's included
        if BTS in spec.policies and not planned(spec.run_dir):
            plan_run(spec.run_dir, PlanConfig(seed=spec.seed), resume=True, cache=cache)
            timings["plan"] = _lap(timings, began)
        run = TrainedRun.load(spec.run_dir)
        if (spec.run_dir / EVAL_DIR).is_dir():
            remove_stale_temporaries(spec.run_dir / EVAL_DIR)
        results, env = evaluate(
            run, list(spec.policies), no_revisit, spec.steps, "test", seed=spec.seed, cache=cache
        )
        timings["evaluate"] = {r.policy: r.seconds for r in results}
        for split in VISUALISED_SPLITS:
            more, train_env = evaluate(
                run, [DAOR], no_revisit, spec.steps, split, seed=spec.seed, cache=cache
            )
            write_evaluation(spec.run_dir, more[0].to_json(train_env, train_env.num_actions))
        for r in results:
            write_evaluation(spec.run_dir, r.to_json(env, env.num_actions))
        timings["evaluate_total"] = _lap(timings, began)
        write_text_atomic(spec.run_dir / TIMINGS_NAME, json.dumps(timings, indent=2))
    summary = {"name": spec.name, "variant": spec.variant, "arm": spec.arm, "seed": spec.seed}
    for policy in spec.policies:
        summary[policy] = read_evaluation(spec.run_dir, policy, no_revisit)["accuracy"]
    return summary


def _lap(timings: dict[str, Any], began: float) -> float:
    """Seconds since `began` not yet counted in `timings`' top-level laps."""
    counted = sum(v for k, v in timings.items() if isinstance(v, float))
    return time.perf_counter() - began - counted


def grid(
    data: str,
    out_dir: str,
    seeds: int,
    arms: list[str],
    preset_name: str = "quick",
    variants: tuple[str, ...] = VARIANT_NAMES,
    base_seed: int = 0,
    overrides: dict[str, Any] | None = None,
    policies: tuple[str, ...] = GRID_POLICIES,
    threads: int = 0,
) -> list[RunSpec]:
    """All runs of the grid, in a fixed order."""
    items = tuple(sorted((overrides or {}).items()))
    return [
        RunSpec(
            v,
            arm,
            base_seed + s,
            str(data),
            str(out_dir),
            preset_name,
            items,
            policies,
            threads=threads,
        )
        for arm in arms
        for v in variants
        for s in range(seeds)
    ]
