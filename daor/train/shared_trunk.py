"""A trunk trained once and shared: runs that differ only in what the trunk does not read.

`daor reproduce` trains NB, DR and DN models of one arm and seed on the same trunk. It trains
that trunk once, in a run of `trunk_run_config` (the trunk options, Naive Bayes fusion, no
value phase), and each model's run takes it (`train(..., trunk_from=...)`) through
`SharedTrunkPhase` and, with `folds`, `SharedFoldsPhase` in place of the trunk phase and the
fold trunks: the run is then as it would have been had it trained them, and holds all it
needs (the weights, the metrics log, the kept frame outputs and the out-of-fold table).
"""

from __future__ import annotations

import dataclasses
import os
import shutil
from pathlib import Path

from daor.common.atomic import write_text_atomic
from daor.common.errors import InputError, RunError
from daor.common.vocabulary import NB_ENCODING
from daor.run.config import TWO_PHASE, TrainConfig, trunk_options
from daor.run.directory import (
    METRICS_NAME,
    SUMMARY_NAME,
    TENSORBOARD_DIR,
    read_config,
    read_summary,
)
from daor.run.frame_cache import share_frame_outputs
from daor.run.weights import load_weights
from daor.train.context import Context
from daor.train.out_of_fold import FoldsResult, read_out_of_fold, write_out_of_fold
from daor.train.trunk_phase import TrunkResult


def trunk_run_config(config: TrainConfig, out: str | Path) -> TrainConfig:
    """The config of the run that trains the trunk `config` would train, for others to share
    (`train(..., trunk_from=out)`): the same trunk options, Naive Bayes fusion and neither
    value phase nor joint phase, so that it trains the trunk and nothing else."""
    return dataclasses.replace(config, out=str(out), encoding=NB_ENCODING, no_revisit=False,
                               calibrate=False, head_iterations=0, joint_iterations=0)


def check_shared_trunk(trunk_dir: Path, config: TrainConfig) -> dict:
    """The summary of the finished trunk run `trunk_dir`, checked to have the trunk options
    of `config`; RunError otherwise."""
    if config.recipe != TWO_PHASE:
        raise InputError("a shared trunk needs recipe two-phase: Algorithm 1 trains the trunk "
                         "jointly with the rest")
    summary = read_summary(trunk_dir) if (trunk_dir / SUMMARY_NAME).exists() else {}
    if "trunk" not in summary:
        raise RunError(f"{trunk_dir}: not a finished trunk run")
    saved = trunk_options(read_config(trunk_dir))
    given = trunk_options(dataclasses.replace(config, data=str(Path(config.data).resolve())))
    saved["data"] = str(Path(saved["data"]).resolve())
    if saved != given:
        diff = next(k for k in given if given[k] != saved.get(k))
        raise RunError(f"{trunk_dir}: a trunk trained with other options than this run's "
                       f"({diff})")
    return summary


class SharedTrunkPhase:
    """The trunk phase, taken from a trunk run: its trunk's weights into the network, its
    metrics log and kept frame outputs into this run."""

    name = "trunk"
    timed_as = "trunk"

    def __init__(self, trunk_dir: Path, summary: dict) -> None:
        self.trunk_dir, self.summary = trunk_dir, summary

    def run(self, ctx: Context) -> TrunkResult:
        if ctx.net.trunk is None:
            raise InputError("a shared trunk needs an image store: a belief store has none")
        weights = load_weights(self.trunk_dir)
        ctx.net.trunk.load_state_dict({k.removeprefix("trunk."): v for k, v in weights.items()
                                       if k.startswith("trunk.")})
        write_text_atomic(ctx.run_dir / METRICS_NAME,
                          (self.trunk_dir / METRICS_NAME).read_text())
        if ctx.tensorboard and (self.trunk_dir / TENSORBOARD_DIR).is_dir():
            shutil.copytree(self.trunk_dir / TENSORBOARD_DIR, ctx.run_dir / TENSORBOARD_DIR,
                            dirs_exist_ok=True)
        share_frame_outputs(self.trunk_dir, ctx.run_dir)
        reference = os.path.relpath(self.trunk_dir.resolve(), ctx.run_dir.resolve())
        return TrunkResult(**{**self.summary["trunk"], "shared_from": reference,
                              "shared_seconds": self.summary["seconds"]["trunk"]})


class SharedFoldsPhase:
    """The fold trunks, taken from a trunk run: its out-of-fold table into this run."""

    name = "out_of_fold"
    timed_as = "folds"

    def __init__(self, trunk_dir: Path, summary: dict) -> None:
        self.trunk_dir, self.summary = trunk_dir, summary

    def run(self, ctx: Context) -> FoldsResult:
        global_frame, scores = read_out_of_fold(self.trunk_dir)
        write_out_of_fold(ctx.run_dir, global_frame, scores, ctx.config.folds)
        return FoldsResult(**self.summary["out_of_fold"])
