"""What every phase of a training run reads and writes: its `Context`, built once by `train`.

A phase (`Phase`) is one step of a recipe: Algorithm 1, the trunk phase, the fold trunks or
the value phase. It reads the run's config, store, environments, network and generators from
the context; it reports its progress under its own name (`Context.reporter`), checkpoints
its own resumable state (`Context.save`), and returns a typed result, which the run keeps in
`Context.results` and writes into summary.json.

The checkpoint (RUN/checkpoint.pt, `daor/run/checkpoint.py`) holds the network's
constructor arguments and weights, every generator, the results of the phases done, and the
name and state of the phase under way: a resumed run rebuilds the network it holds and
carries on in that phase.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from daor.common.errors import InputError
from daor.data.store.folds import frame_folds
from daor.data.store.tracks import TrackStore, open_store
from daor.env.rotation import RotationEnv
from daor.model.network import DAORNetwork
from daor.run.checkpoint import load_checkpoint, save_checkpoint
from daor.run.config import TrainConfig
from daor.run.directory import network_args_of
from daor.train.metrics import MetricsLog
from daor.train.random_state import RandomState

#: `progress(phase, done, total, metrics)`: after every step of every phase.
Progress = Callable[[str, int, int, dict[str, float]], None]
#: `on_step(done, metrics)`: what a phase calls after each of its steps.
OnStep = Callable[[int, dict[str, float]], None]


def build_network(config: TrainConfig, env: RotationEnv) -> DAORNetwork:
    """The network for `config` on `env`'s store (images or beliefs), as a run builds it."""
    shape = list(env.observations.shape[1:])
    if env.is_image_store and shape[0] != shape[1]:
        raise InputError("the network needs square images")
    return DAORNetwork(**network_args_of(config, env.num_classes, shape))


@dataclass
class Context:
    """One training run: its config and folder, the store and its training tracks, the
    network, the generators, and the results of the phases done."""

    config: TrainConfig
    run_dir: Path
    device: torch.device
    store: TrackStore
    held_out: np.ndarray  # the validation tracks (store track ids)
    held_out_note: str  # why none are held out, where `validation_rule` gave them back
    env: RotationEnv  # the training tracks of the arm, the validation tracks left out
    val_env: RotationEnv | None  # the validation tracks
    net: DAORNetwork
    rng: RandomState
    store_fold: np.ndarray | None  # each store frame's fold (`folds`), else None
    progress: Progress | None = None
    tensorboard: bool = True
    results: dict[str, Any] = field(default_factory=dict)  # phase name → its result (a dict)
    resumed: tuple[str | None, dict] = (None, {})  # (phase, state) the checkpoint was in

    @classmethod
    def open(cls, config: TrainConfig, run_dir: Path, device: torch.device,
             progress: Progress | None, tensorboard: bool) -> Context:
        """The run's context from its config alone: the store opened (each environment reads
        its own frames from the file, so the store's other frames are never in memory), its
        validation tracks drawn, the network built from the seed."""
        store = open_store(config.data)  # each environment reads its own frames, not all
        held_out, held_out_note = config.validation_split(store.arrays)
        env = RotationEnv(store, "train", config.arm, config.actions,
                          no_revisit=config.no_revisit, device=device, exclude_tracks=held_out)
        val_env = None
        if len(held_out):
            val_env = RotationEnv(store, "train", config.arm, config.actions,
                                  config.no_revisit, device, only_tracks=held_out)
        rng = RandomState.from_seed(config.seed)
        net = build_network(config, env).to(device)
        store_fold = None
        if config.folds:
            if net.trunk is None:
                raise InputError("`folds` needs an image store: a belief store has no trunk")
            store_fold = frame_folds(store.arrays, config.arm, config.folds, config.seed,
                                     held_out)
        return cls(config, run_dir, device, store, held_out, held_out_note, env, val_env, net,
                   rng, store_fold, progress, tensorboard)

    def resume(self) -> None:
        """Carry on from the run's checkpoint: the network it holds, its generators, the
        results of the phases done, and the state of the phase it was in."""
        ckpt = load_checkpoint(self.run_dir, map_location=self.device)
        self.net = DAORNetwork(**ckpt["network"]).to(self.device)
        self.net.load_state_dict(ckpt["model"])
        self.rng.load_state_dict(ckpt["rng"])
        self.results = dict(ckpt["results"])
        self.resumed = (ckpt["phase"], ckpt["state"])

    def state_of(self, phase: str) -> dict | None:
        """The resumable state `phase` was checkpointed in, or None (it starts afresh)."""
        name, state = self.resumed
        return state if name == phase else None

    def save(self, phase: str | None = None, state: dict | None = None) -> None:
        """Checkpoint the run: in `phase`, with its resumable `state`, or between phases."""
        save_checkpoint(self.run_dir, {
            "network": self.net.constructor_args, "model": self.net.state_dict(),
            "rng": self.rng.state_dict(), "results": self.results, "phase": phase,
            "state": state or {}})

    def reporter(self, phase: str, total: int) -> OnStep:
        """`on_step(done, metrics)` for `phase` of `total` steps, passed on to `progress`."""
        def on_step(done: int, metrics: dict[str, float]) -> None:
            if self.progress is not None:
                self.progress(phase, done, total, metrics)

        return on_step

    @contextlib.contextmanager
    def metrics_log(self, metrics: tuple[str, ...], resume_from: int) -> Iterator[MetricsLog]:
        """RUN/metrics.csv (and TensorBoard), its rows after `resume_from` dropped."""
        log = MetricsLog(self.run_dir, metrics, resume_from=resume_from,
                         tensorboard=self.tensorboard)
        try:
            yield log
        finally:
            log.close()


class Phase(Protocol):
    """One step of a recipe. `name` keys its result, its progress and its checkpoint state;
    `timed_as` is its key in summary.json's ``seconds``."""

    name: str
    timed_as: str

    def run(self, ctx: Context) -> Any:
        """Run (or, from `ctx.state_of(name)`, carry on) the phase; its result (a dataclass,
        or None where it had nothing to do)."""
        ...


def result_dict(result: Any) -> dict | None:
    """A phase's result as the checkpoint and summary.json keep it."""
    return None if result is None else dataclasses.asdict(result)
