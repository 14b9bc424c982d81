"""The paper's experiment grid (Table 3): models × arms × seeds, and what each run does.

Models: NB (Naive Bayes), DR (Dirichlet, repeats allowed), DN (Dirichlet, no revisits). Each
model is evaluated on the test tracks of its arm with the learned policy (DAOR), random
actions (Rnd, the paper's baseline) and the extra baselines, all under the model's own
revisit rule: the paper's DN-RND is also forced to visit novel poses.

The two-phase recipe's trunk reads neither the encoding nor the revisit rule, so the models
of one arm and seed share one trunk: it is trained once, into EXP/trunks/ARM-sSEED (with
the trunk outputs of every frame of the arm, `daor/run/frame_cache.py`), and each model
takes a copy of it and fits its own value phase (`train(..., trunk_from=...)`). Algorithm 1
trains each model whole.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from daor.bts.plan import PlanConfig
from daor.common.atomic import remove_stale_temporaries, write_text_atomic
from daor.common.vocabulary import BTS, DAOR, POLICY_KEYS, VARIANT_NAMES, VARIANTS, RunName
from daor.env.rotation import RotationEnv
from daor.evaluation.accuracy import SplitOutputs, evaluate
from daor.evaluation.results import read_evaluation, write_evaluation
from daor.evaluation.trained_run import TrainedRun
from daor.experiments.directory import TRUNKS_DIR, run_path
from daor.experiments.planning import plan_run
from daor.run.config import TWO_PHASE, TrainConfig, preset
from daor.run.directory import (
    CONFIG_NAME,
    EVAL_DIR,
    SUMMARY_NAME,
    TABLE_HORIZON,
    TIMINGS_NAME,
    eval_path,
    planned,
    read_config,
)
from daor.run.frame_cache import frame_outputs
from daor.train.random_state import process_state_kept
from daor.train.run import check_same_run, train
from daor.train.shared_trunk import trunk_run_config

#: The policies of Table 3 first, then the extra baselines.
GRID_POLICIES = POLICY_KEYS
VISUALISED_SPLITS = ("train",)  # the DAOR policy is also run on training tracks (Fig. 7)


@dataclass(frozen=True)
class TrunkSpec:
    """The trunk that the models of one arm and seed share (two-phase recipe)."""

    arm: str
    seed: int
    data: str
    out_dir: str
    preset: str = "quick"
    overrides: tuple[tuple[str, Any], ...] = ()
    threads: int = 0

    @property
    def name(self) -> str:
        return f"{self.arm}-s{self.seed}"

    @property
    def run_dir(self) -> Path:
        return Path(self.out_dir) / TRUNKS_DIR / self.name

    def config(self) -> TrainConfig:
        return trunk_run_config(preset(self.preset, data=self.data, arm=self.arm,
                                       seed=self.seed, **dict(self.overrides)), self.run_dir)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def trunk_finished(spec: TrunkSpec) -> bool:
    """Whether the shared trunk is trained and its frames scored (its timings are last)."""
    return (spec.run_dir / TIMINGS_NAME).exists()


def run_trunk(spec: TrunkSpec, progress: Any = None) -> Path:
    """Train (or resume) the shared trunk, then keep the trunk outputs of its arm's test
    frames beside its training frames', so that no model sharing it runs its trunk again."""
    if trunk_finished(spec):
        return spec.run_dir
    with process_state_kept(spec.threads):  # and the trunk's peak not kept for the next
        return _run_trunk(spec, progress)


def _run_trunk(spec: TrunkSpec, progress: Any) -> Path:
    """`run_trunk` of a trunk not finished, with the spec's threads."""
    began = time.perf_counter()
    config = spec.config()
    train(config, resume=True, progress=progress)
    trained = time.perf_counter() - began
    run = TrainedRun.load(spec.run_dir)
    frame_outputs(run.net, RotationEnv(config.data, "test", config.arm), spec.run_dir)
    timings = {"trunk": trained, "test_frames": time.perf_counter() - began - trained}
    write_text_atomic(spec.run_dir / TIMINGS_NAME, json.dumps(timings, indent=2))
    return spec.run_dir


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
    horizon: int = TABLE_HORIZON  # the report reads the evaluations of this horizon
    threads: int = 0

    @property
    def name(self) -> str:
        return str(RunName(self.variant, self.arm, self.seed))

    @property
    def run_dir(self) -> Path:
        return run_path(self.out_dir, self.name)

    @property
    def trunk(self) -> TrunkSpec | None:
        """The trunk this model shares with the others of its arm and seed (None for
        Algorithm 1, which trains each model whole)."""
        overrides = dict(self.overrides)
        if overrides.get("recipe", preset(self.preset).recipe) != TWO_PHASE:
            return None
        return TrunkSpec(self.arm, self.seed, self.data, self.out_dir, self.preset,
                         self.overrides, self.threads)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def expected_outputs(spec: RunSpec) -> list[Path]:
    """The files a finished run has; a rerun skips runs that have them all."""
    no_revisit = VARIANTS[spec.variant].no_revisit
    evals = [eval_path(spec.run_dir, p, no_revisit, "test", spec.horizon)
             for p in spec.policies]
    evals += [eval_path(spec.run_dir, DAOR, no_revisit, s, spec.horizon)
              for s in VISUALISED_SPLITS]
    return [spec.run_dir / SUMMARY_NAME, *evals]


def is_finished(spec: RunSpec) -> bool:
    return all(p.exists() for p in expected_outputs(spec))


def spec_config(spec: RunSpec) -> TrainConfig:
    """The training config of the grid's run `spec`."""
    variant = VARIANTS[spec.variant]
    return preset(spec.preset, data=spec.data, out=str(spec.run_dir), encoding=variant.encoding,
                  no_revisit=variant.no_revisit, arm=spec.arm, seed=spec.seed,
                  **dict(spec.overrides))


def check_run_folder(spec: RunSpec) -> None:
    """RunError where the folder of `spec` holds a run of other options than the grid gives
    it: it is never carried on or tabled. Its store is not compared here: the experiment's
    manifest holds the store's fingerprint, and a run's evaluation checks its own."""
    if (spec.run_dir / CONFIG_NAME).exists():
        saved = read_config(spec.run_dir)
        check_same_run(spec.run_dir, replace(spec_config(spec), data=saved.data))


def run_one(spec: RunSpec, progress: Any = None) -> dict[str, Any]:
    """Train (or resume) one model and evaluate every policy; return a short summary."""
    with process_state_kept(spec.threads):  # and this model's peak not kept for the next
        return _run_one(spec, progress)


def _run_one(spec: RunSpec, progress: Any) -> dict[str, Any]:
    """`run_one`, with the spec's threads."""
    no_revisit = VARIANTS[spec.variant].no_revisit
    config = spec_config(spec)
    check_run_folder(spec)
    if not is_finished(spec):
        timings: dict[str, Any] = {}
        began = time.perf_counter()
        if not (spec.run_dir / SUMMARY_NAME).exists():
            trunk = spec.trunk
            if trunk is not None:  # trained once for all models of this arm and seed
                run_trunk(trunk, progress)
                began = time.perf_counter()  # its time is the trunk's own (its timings)
            train(config, resume=True, progress=progress,
                  trunk_from=None if trunk is None else trunk.run_dir)
            timings["train"] = _lap(timings, began)
        cache = SplitOutputs()  # the kept trunk outputs, read once for the plan and evaluations
        if BTS in spec.policies and not planned(spec.run_dir):
            plan_run(spec.run_dir, PlanConfig(seed=spec.seed), resume=True, cache=cache)
            timings["plan"] = _lap(timings, began)
        run = TrainedRun.load(spec.run_dir)
        if (spec.run_dir / EVAL_DIR).is_dir():
            remove_stale_temporaries(spec.run_dir / EVAL_DIR)
        results, env = evaluate(
            run, list(spec.policies), no_revisit, spec.horizon, "test", seed=spec.seed, cache=cache
        )
        timings["evaluate"] = {r.policy: r.seconds for r in results}
        for split in VISUALISED_SPLITS:
            more, train_env = evaluate(
                run, [DAOR], no_revisit, spec.horizon, split, seed=spec.seed, cache=cache
            )
            write_evaluation(spec.run_dir, more[0].to_json(train_env, train_env.num_actions))
        for r in results:
            write_evaluation(spec.run_dir, r.to_json(env, env.num_actions))
        timings["evaluate_total"] = _lap(timings, began)
        write_text_atomic(spec.run_dir / TIMINGS_NAME, json.dumps(timings, indent=2))
    summary = {"name": spec.name, "variant": spec.variant, "arm": spec.arm, "seed": spec.seed}
    for policy in spec.policies:
        summary[policy] = read_evaluation(spec.run_dir, policy, no_revisit,
                                          horizon=spec.horizon)["accuracy"]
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
    """All runs of the grid, in a fixed order: seed by seed, so that the models sharing a
    trunk follow each other and a grid cut short holds whole seeds."""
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
        for s in range(seeds)
        for arm in arms
        for v in variants
    ]
