"""`train`: one model by its recipe, into a run directory, resumable at any moment.

A recipe is a list of phases (`recipe`). The paper's is Algorithm 1 (`daor/train/algorithm.py`),
which may be followed by the value phase. The default, two-phase recipe is the trunk phase
(`daor/train/trunk_phase.py`), the fold trunks where `folds` asks for them
(`daor/train/out_of_fold.py`), the value phase (`daor/train/value_phase.py`), and the joint
phase where `joint_iterations` asks for it (`daor/train/joint_phase.py`); a run that takes a
shared trunk takes the first two from it (`daor/train/shared_trunk.py`).

`train` builds the run's context once (`daor/train/context.py`) and runs each phase not yet
done, keeping its result; after each, a checkpoint holds the results so far. A finished run
drops its checkpoint (only a resume reads it); resuming a finished run does nothing. Within a phase,
the phase checkpoints its own state. So a run interrupted anywhere resumes to the same
weights and metrics as an uninterrupted one (on CPU). summary.json is the results written
out (`daor/train/summary.py`).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import torch

from daor.common.atomic import write_text_atomic
from daor.common.checks import check_device
from daor.common.output_paths import check_output_folder
from daor.data.store.fingerprint import store_fingerprint
from daor.run.config import ALGORITHM1, TrainConfig
from daor.run.directory import (
    CHECKPOINT_NAME,
    CONFIG_NAME,
    SUMMARY_NAME,
    WEIGHTS_NAME,
    config_json,
    read_config,
    read_metrics,
    run_parts,
)
from daor.run.resume import check_same_options, writing
from daor.run.weights import save_weights
from daor.train.algorithm import Algorithm1Phase
from daor.train.context import Context, Phase, Progress, result_dict
from daor.train.joint_phase import JointPhase
from daor.train.out_of_fold import FoldsPhase
from daor.train.random_state import process_state_kept
from daor.train.shared_trunk import SharedFoldsPhase, SharedTrunkPhase, check_shared_trunk
from daor.train.summary import SECONDS, RunSummary, summary_of
from daor.train.trunk_phase import TrunkPhase
from daor.train.value_phase import ValuePhase, has_value_phase


def recipe(config: TrainConfig, trunk_from: Path | None = None) -> list[Phase]:
    """The phases of `config`'s recipe, in order; `trunk_from`: a trunk run to take the
    trunk (and fold trunks) from, checked to fit."""
    joint = [JointPhase()] if config.joint_iterations else []
    if trunk_from is not None:
        shared = check_shared_trunk(trunk_from, config)
        folds = [SharedFoldsPhase(trunk_from, shared)] if config.folds else []
        return [SharedTrunkPhase(trunk_from, shared), *folds, ValuePhase(), *joint]
    if config.recipe == ALGORITHM1:
        return [Algorithm1Phase(), *([ValuePhase()] if has_value_phase(config) else [])]
    return [TrunkPhase(), *([FoldsPhase()] if config.folds else []), ValuePhase(), *joint]


def train(
    config: TrainConfig,
    resume: bool = False,
    progress: Progress | None = None,
    tensorboard: bool = True,
    trunk_from: str | Path | None = None,
) -> Path:
    """Train one model into `config.out`; return the run directory.

    With `resume`, a run interrupted at any moment carries on from its last checkpoint to
    the same weights and metrics as an uninterrupted run with the same seed (on CPU).
    `progress(phase, done, total, metrics)` is called after every step of every phase.
    `trunk_from`: a finished run of `trunk_run_config` with this run's trunk options, whose
    trunk (and fold trunks) this run takes instead of training its own.
    """
    config.validate()
    run_dir = check_output_folder(config.out)
    device = torch.device(check_device(config.device))
    with process_state_kept(config.threads):
        return _train(config, run_dir, device, resume, progress, tensorboard, trunk_from)


def _train(config: TrainConfig, run_dir: Path, device: torch.device, resume: bool,
           progress: Progress | None, tensorboard: bool, trunk_from: str | Path | None) -> Path:
    """`train`, with the run's threads set and the caller's generators kept aside."""
    began = time.perf_counter()
    with writing(run_dir, comparable(config), resume, lambda: run_parts(run_dir),
                 lambda: saved_config(run_dir, config), "run",
                 "pass `resume` or another `out`") as config:
        if resume and is_finished(run_dir):
            return run_dir  # nothing to carry on: the run is whole
        phases = recipe(config, None if trunk_from is None else Path(trunk_from))
        ctx = Context.open(config, run_dir, device, progress, tensorboard)
        with ctx.store:  # closed when the run ends or fails
            return _run_phases(ctx, phases, resume, began)


def _run_phases(ctx: Context, phases: list[Phase], resume: bool, began: float) -> Path:
    """Run the phases not done yet, then write the weights and the summary."""
    config, run_dir = ctx.config, ctx.run_dir
    if resume and (run_dir / CHECKPOINT_NAME).exists():
        ctx.resume()
    write_text_atomic(run_dir / CONFIG_NAME, config_json(config, run_dir))
    seconds = dict.fromkeys(SECONDS, 0.0)
    for phase in phases:
        if phase.name not in ctx.results:
            start = time.perf_counter()
            ctx.results[phase.name] = result_dict(phase.run(ctx))
            seconds[phase.timed_as] += time.perf_counter() - start
            ctx.save()
    save_weights(run_dir, ctx.net)
    seconds["total"] = time.perf_counter() - began
    write_summary(ctx, seconds)
    # only a resume reads the checkpoint, and a finished run has nothing to resume: it
    # would keep a copy of the weights (and the optimiser's state) no one reads again
    (run_dir / CHECKPOINT_NAME).unlink(missing_ok=True)
    return run_dir

def is_finished(run_dir: Path) -> bool:
    """Whether `run_dir` holds a finished run: its weights and summary, and no checkpoint
    (which `train` removes once it has written them)."""
    return ((run_dir / WEIGHTS_NAME).exists() and (run_dir / SUMMARY_NAME).exists()
            and not (run_dir / CHECKPOINT_NAME).exists())


def write_summary(ctx: Context, seconds: dict[str, float]) -> None:
    """RUN/summary.json: the phases' results, what the network reads and decides, and the
    session's timings."""
    rows = read_metrics(ctx.run_dir)
    final = {k: float(v) for k, v in rows[-1].items() if k != "iteration"} if rows else {}
    base = RunSummary(ctx.config.recipe, ctx.env.class_names, list(ctx.env.actions),
                      list(ctx.env.observations.shape[1:]), store_fingerprint(ctx.store),
                      final, seconds)
    write_text_atomic(ctx.run_dir / SUMMARY_NAME,
                      json.dumps(summary_of(base, ctx.results), indent=2))


def comparable(config: TrainConfig) -> TrainConfig:
    """`config` as a saved run's config is compared with it: the store resolved."""
    return dataclasses.replace(config, data=str(Path(config.data).resolve()))


def saved_config(run_dir: Path, config: TrainConfig) -> TrainConfig | None:
    """The config `run_dir` saved (None: none yet), its store resolved, `out` as `config`
    has it (the run directory is where it is found)."""
    if not (run_dir / CONFIG_NAME).exists():
        return None
    return dataclasses.replace(read_config(run_dir), out=config.out)


def check_same_run(run_dir: Path, config: TrainConfig) -> TrainConfig:
    """The saved config, if `config` asks for the same run: the same options and the same
    store (wherever the two now lie); RunError otherwise."""
    saved = dataclasses.replace(read_config(run_dir), out=config.out)
    check_same_options(run_dir, saved, comparable(config), "run")
    return saved
