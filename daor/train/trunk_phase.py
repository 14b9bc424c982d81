"""The two-phase recipe, phase 1: the visual trunk trained on single frames (eq. 10's C_CL).

Readable top to bottom. Every epoch is one pass over the training frames of the arm (the
validation tracks left out) in a seeded random order, in batches of `trunk_batch` augmented
images; each batch is one Adam step on the cross-entropy of the trunk's belief and the true
label. After every epoch the trunk scores the validation tracks (every
`validation_stride`-th frame), and the epoch with the lowest validation negative
log-likelihood (at its best temperature) is the trunk the run keeps (the last epoch where the
data leave no validation tracks). Its length, learning rate and warm-up are
`daor.train.schedules.trunk_schedule`. The epoch's state is checkpointed, so a resumed run
continues exactly where the last checkpointed epoch left it.

`TrunkPhase` is the phase as the run (daor/train/run.py) runs it. The action head and α are
not touched here: the value phase (`daor/train/value_phase.py`) fits them on this trunk's
kept outputs.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import torch
import torch.nn.functional as F

from daor.model.calibration import TEMPERATURE_GRID, nll_at_temperatures
from daor.model.network import DAORNetwork
from daor.run.config import TrainConfig
from daor.run.frame_cache import FrameOutputs, add_frame_outputs
from daor.train.adam import adam
from daor.train.augment import augment_as
from daor.train.context import Context, OnStep
from daor.train.metrics import TRUNK_METRICS
from daor.train.random_state import RandomState
from daor.train.schedules import steps_per_epoch, trunk_schedule


class CheckpointClock:
    """Whether an epoch's end is a checkpoint: `seconds` (`checkpoint_seconds`, 30 by
    default) since the last one; the run saves once more when the phase ends. A checkpoint
    holds the network and Adam's state (over 100 MB), and epochs of a few hundred frames
    take a second or two. Which epochs are checkpointed does not change the result: a run
    resumed from any of them ends as an uninterrupted one."""

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds
        self.last = time.monotonic()

    def due(self) -> bool:
        if time.monotonic() - self.last >= self.seconds:
            self.last = time.monotonic()
            return True
        return False


class Frames(Protocol):
    """What the trunk phase reads of its frames: a `RotationEnv`, or `FrameSubset`."""

    observations: torch.Tensor
    frame_label: torch.Tensor
    global_frame: torch.Tensor
    device: torch.device

    @property
    def num_frames(self) -> int: ...


@dataclass
class FrameSubset:
    """Some frames of an environment (a fold trunk's training frames)."""

    observations: torch.Tensor
    frame_label: torch.Tensor
    global_frame: torch.Tensor
    device: torch.device

    @classmethod
    def of(cls, env: Frames, keep: torch.Tensor) -> FrameSubset:
        """The frames of `env` where the boolean mask `keep` holds."""
        return cls(env.observations[keep], env.frame_label[keep], env.global_frame[keep],
                   env.device)

    @property
    def num_frames(self) -> int:
        return int(self.global_frame.shape[0])


@dataclass
class TrunkSelection:
    """The validation-best epoch so far, the trunk's weights after it, and its outputs of the
    scored validation frames (every `validation_stride`-th; the value phase reuses them)."""

    epoch: int = 0
    nll: float = float("inf")
    weights: dict[str, torch.Tensor] = field(default_factory=dict)
    validation_outputs: FrameOutputs | None = None

    def offer(self, epoch: int, nll: float, trunk: torch.nn.Module,
              outputs: FrameOutputs | None, latest: bool = False) -> None:
        """Keep `trunk`'s weights and `outputs` if `nll` is the lowest yet (ties keep the
        earlier epoch), or whatever it is with `latest` (no validation tracks to select by)."""
        if latest or not self.weights or nll < self.nll:
            self.epoch, self.nll, self.validation_outputs = epoch, nll, outputs
            self.weights = {k: v.detach().clone() for k, v in trunk.state_dict().items()}

    def state_dict(self, current: torch.nn.Module | None = None) -> dict:
        """What a checkpoint keeps; the weights are left out where they equal `current`'s
        (the trunk being trained), which `from_state` then reads back."""
        same = current is not None and all(
            torch.equal(v, current.state_dict()[k]) for k, v in self.weights.items())
        out = {"epoch": self.epoch, "nll": self.nll, "weights": {} if same else self.weights,
               "weights_are_current": same}
        if self.validation_outputs is not None:
            out["validation_outputs"] = dict(vars(self.validation_outputs))  # no deep copy
        return out

    @classmethod
    def from_state(cls, state: dict, current: torch.nn.Module | None = None) -> TrunkSelection:
        """The selection `state_dict` saved; `current` is the trunk loaded from the same
        checkpoint, whose weights are the selection's where the checkpoint says so."""
        weights = dict(state["weights"])
        if state.get("weights_are_current") and current is not None:
            weights = {k: v.detach().clone() for k, v in current.state_dict().items()}
        outputs = state.get("validation_outputs")
        return cls(int(state["epoch"]), float(state["nll"]), weights,
                   None if outputs is None else FrameOutputs(**outputs))



def build_trunk_optimizer(config: TrainConfig, net: DAORNetwork) -> torch.optim.Optimizer:
    """Adam (AdamW with `trunk_weight_decay`) on Conv1-3, ReLU1-2 and Softmax."""
    return adam(net.visual_parameters(), config.trunk_lr, config.trunk_weight_decay)


@torch.no_grad()
def validation_scores(net: DAORNetwork, images: torch.Tensor, labels: torch.Tensor,
                      ) -> tuple[float, float, tuple[torch.Tensor, torch.Tensor]]:
    """(mean NLL at the best temperature, accuracy, (unscaled scores, features)) of the
    trunk's beliefs on `images`.

    The NLL is taken at the temperature that minimises it on these frames, the temperature
    the value phase will fit: an epoch is judged by what its beliefs are worth once
    calibrated, not by how over- or under-confident they happen to be.
    """
    _, logits, features = net.perceive_frames(images)
    nll = float(nll_at_temperatures(logits, labels, TEMPERATURE_GRID).min())
    return nll, float((logits.argmax(-1) == labels).float().mean()), (logits, features)


def train_epoch(net: DAORNetwork, env: Frames, optimizer: torch.optim.Optimizer,
                config: TrainConfig, rng: RandomState,
                lr_at_step: Callable[[int], float],
                on_step: Callable[[int, float], None] | None = None,
                max_steps: int | None = None) -> dict[str, float]:
    """One pass over `env`'s frames in a random order (its first `max_steps` batches where
    given); mean C_CL and accuracy. `lr_at_step(step of the epoch)` sets the learning rate
    of each step."""
    order = torch.randperm(env.num_frames, generator=rng.episodes).to(env.device)
    if max_steps is not None:
        order = order[: max_steps * config.trunk_batch]
    params = net.visual_parameters()
    net.train()
    loss_sum = correct = 0.0
    for step, lo in enumerate(range(0, len(order), config.trunk_batch)):
        for group in optimizer.param_groups:
            group["lr"] = lr_at_step(step)
        pick = order[lo : lo + config.trunk_batch]
        images = env.observations[pick]
        if config.augment:
            images = augment_as(config, images, rng.augment)
        logits = net.scores(images)[0]
        labels = env.frame_label[pick]
        loss = F.cross_entropy(logits, labels, label_smoothing=config.trunk_label_smoothing)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if config.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(params, config.grad_clip)
        optimizer.step()
        loss_sum += float(loss.detach()) * len(pick)
        correct += float((logits.detach().argmax(-1) == labels).sum())
        if on_step is not None:
            on_step(step + 1, float(loss.detach()))
    return {"losses/cl": loss_sum / len(order), "trunk/accuracy": correct / len(order)}


@dataclass
class TrunkResult:
    """What the trunk phase did: summary.json's ``trunk`` (daor/train/summary.py)."""

    epochs: int  # the last may be short of a full pass
    steps: int
    lr_milestone_steps: list[int]
    selected_epoch: int
    selected_by: str
    validation_nll: float | None  # of the kept epoch
    train_frames: int
    validation_frames: int
    validation_frames_scored: int
    seconds_this_session: float
    shared_from: str | None = None  # a shared trunk: the trunk run, relative to this one
    shared_seconds: float | None = None  # its trunk phase, spent once for all who share it


def train_trunk(
    net: DAORNetwork,
    env: Frames,
    val_env: Frames | None,
    optimizer: torch.optim.Optimizer,
    config: TrainConfig,
    rng: RandomState,
    start_epoch: int,
    selection: TrunkSelection,
    end_of_epoch: Callable[[int, dict[str, float], TrunkSelection, bool], None],
    on_step: OnStep | None = None,
) -> TrunkResult:
    """Epochs `start_epoch` … of `trunk_schedule`, then the selected epoch's weights loaded.

    `end_of_epoch(epochs done, metrics, selection, last)` logs each epoch and checkpoints;
    `on_step(step of the whole phase, metrics)` reports progress. Returns what was selected.
    """
    began = time.perf_counter()
    per_epoch = steps_per_epoch(env.num_frames, config)
    schedule = trunk_schedule(config, env.num_frames, net.num_classes)
    stride = config.validation_stride
    net.trunk.fuse_backward(True)
    try:
        for epoch in range(start_epoch, schedule.epochs):
            report = None if on_step is None else (
                lambda s, loss, e=epoch: on_step(e * per_epoch + s, {"losses/cl": loss}))
            metrics = train_epoch(net, env, optimizer, config, rng,
                                  lambda s, e=epoch: schedule.lr_at(config, e * per_epoch + s),
                                  report, schedule.steps_in_epoch(epoch, per_epoch))
            lr = optimizer.param_groups[0]["lr"]  # the epoch's last step's
            nll = accuracy = float("nan")
            outputs = None
            if val_env is not None:
                nll, accuracy, (scores, features) = validation_scores(
                    net, val_env.observations[::stride], val_env.frame_label[::stride])
                outputs = FrameOutputs(val_env.global_frame[::stride].cpu(), scores, features)
            selection.offer(epoch + 1, nll, net.trunk, outputs, latest=val_env is None)
            metrics.update({"trunk/val_nll": nll, "trunk/val_accuracy": accuracy,
                            "schedule/lr": lr})
            end_of_epoch(epoch + 1, metrics, selection, epoch + 1 == schedule.epochs)
    finally:
        net.trunk.fuse_backward(False)
    net.trunk.load_state_dict(selection.weights)
    return TrunkResult(
        epochs=schedule.epochs, steps=schedule.steps,
        lr_milestone_steps=list(schedule.milestone_steps), selected_epoch=selection.epoch,
        selected_by="validation NLL" if val_env is not None else
                    "last epoch (no validation tracks)",
        validation_nll=selection.nll if val_env is not None else None,
        train_frames=env.num_frames,
        validation_frames=0 if val_env is None else val_env.num_frames,
        validation_frames_scored=0 if val_env is None else
                                 len(range(0, val_env.num_frames, stride)),
        seconds_this_session=time.perf_counter() - began)


class TrunkPhase:
    """The trunk phase as a step of the two-phase recipe (daor/train/run.py).

    Its checkpoint state is Adam's, the epochs done and the selection so far, saved by the
    clock (`CheckpointClock`); the run saves once more when it ends. The kept epoch's
    validation outputs go into the run's kept frame outputs, where the value phase finds
    them."""

    name = "trunk"
    timed_as = "trunk"

    def run(self, ctx: Context) -> TrunkResult | None:
        net, config = ctx.net, ctx.config
        if net.trunk is None:  # a belief store: nothing to train
            return None
        optimizer = build_trunk_optimizer(config, net)
        selection, start = TrunkSelection(), 0
        if (state := ctx.state_of(self.name)) is not None:
            optimizer.load_state_dict(state["optimizer"])
            selection = TrunkSelection.from_state(state["selection"], net.trunk)
            start = int(state["epoch"])
        clock = CheckpointClock(config.checkpoint_seconds)
        total = trunk_schedule(config, ctx.env.num_frames, ctx.env.num_classes).steps

        def end_of_epoch(done: int, metrics: dict[str, float], kept: TrunkSelection,
                         last: bool) -> None:
            log.log(done, metrics)
            if not last and clock.due():
                ctx.save(self.name, {"optimizer": optimizer.state_dict(), "epoch": done,
                                     "selection": kept.state_dict(net.trunk)})

        with ctx.metrics_log(TRUNK_METRICS, start) as log:
            result = train_trunk(net, ctx.env, ctx.val_env, optimizer, config, ctx.rng, start,
                                 selection, end_of_epoch, ctx.reporter(self.name, total))
        if selection.validation_outputs is not None:
            add_frame_outputs(ctx.run_dir, net, selection.validation_outputs)
        return result
