"""Out-of-fold beliefs: every training frame scored by a trunk that never trained on it.

Readable top to bottom. The training frames (the validation tracks left out) are dealt into
`folds` folds (`daor/data/store/folds.py`). For each fold f in turn, a fold trunk is trained by the
trunk phase (`train_trunk`, the run's trunk options, the epoch kept by the same validation
tracks) on the frames of the other folds, and it scores fold f. The unscaled scores of the
frames, each from the trunk that did not see it, are the out-of-fold table.

Fold trunk f is a fresh network with its own generators, all drawn from `fold_seed(seed, f)`
alone: it shares no weights and no random stream with the run's final trunk, which is
trained first on every fold and is the trunk the run deploys. The table only stands in for
what the final trunk's beliefs will look like on tracks it has not seen; the value phase and
the tree search learn from it (`head_beliefs`, `daor plan --beliefs`). Each fold's training
state is checkpointed as the trunk phase's is (`CheckpointClock`), and again when its fold is
scored, so a run killed in the loop resumes within it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from daor.common.errors import InputError
from daor.data.store.folds import fold_kinds
from daor.model.network import DAORNetwork
from daor.run.config import TrainConfig
from daor.run.directory import OUT_OF_FOLD_FORMAT, OUT_OF_FOLD_NAME
from daor.run.weights import read_safetensors, write_safetensors
from daor.train.context import Context, OnStep, build_network
from daor.train.random_state import FOLD_SEED_OFFSET, RandomState
from daor.train.schedules import trunk_schedule
from daor.train.trunk_phase import (
    CheckpointClock,
    Frames,
    FrameSubset,
    TrunkSelection,
    build_trunk_optimizer,
    train_trunk,
)


def fold_seed(seed: int, fold: int) -> int:
    """The number fold trunk `fold`'s weights and generators are drawn from."""
    return seed + FOLD_SEED_OFFSET + fold


def check_folds(fold: torch.Tensor, folds: int) -> None:
    """InputError unless every fold has frames to score and frames to train on."""
    counts = torch.bincount(fold[fold >= 0], minlength=folds)
    if (counts == 0).any() or int(counts.sum()) == int(counts.max()):
        raise InputError(f"the training frames do not fill {folds} folds "
                         f"(frames per fold: {counts.tolist()})")


def fold_steps(config: TrainConfig, fold: torch.Tensor, num_classes: int) -> list[int]:
    """Trunk steps of each fold trunk: each trains on the frames outside its fold."""
    return [trunk_schedule(config, int((fold != f).sum()), num_classes).steps
            for f in range(config.folds)]


def _fold_checkpoint(state: dict, f: int, epoch: int, net: DAORNetwork,
                     optimizer: torch.optim.Optimizer, rng: RandomState,
                     selection: TrunkSelection) -> dict:
    state["current"] = {"fold": f, "epoch": epoch, "model": net.state_dict(),
                        "optimizer": optimizer.state_dict(), "rng": rng.state_dict(),
                        "selection": selection.state_dict(net.trunk)}
    return state


def _fold_trunk(make_network: Callable[[], DAORNetwork], config: TrainConfig, f: int,
                current: dict | None) -> tuple[DAORNetwork, torch.optim.Optimizer,
                                                 RandomState, TrunkSelection, int]:
    """Fold trunk `f` as drawn from its seed, or as `current` (its checkpoint) left it."""
    rng = RandomState.from_seed(fold_seed(config.seed, f))
    net = make_network()
    optimizer = build_trunk_optimizer(config, net)
    selection, start = TrunkSelection(), 0
    if current is not None and current["fold"] == f:
        net.load_state_dict(current["model"])
        optimizer.load_state_dict(current["optimizer"])
        rng.load_state_dict(current["rng"])
        selection = TrunkSelection.from_state(current["selection"], net.trunk)
        start = int(current["epoch"])
    return net, optimizer, rng, selection, start


def train_fold_trunks(
    make_network: Callable[[], DAORNetwork],
    env: Frames,
    val_env: Frames | None,
    fold: torch.Tensor,
    config: TrainConfig,
    state: dict | None,
    save: Callable[[dict], None],
    on_step: OnStep | None = None,
) -> tuple[torch.Tensor, dict]:
    """(unscaled scores (N, C) of `env`'s frames, each by the trunk of the other folds, and
    what was done). `fold` (N,) is each frame's fold; `state` is what `save` last received
    (None: nothing done yet); `save(state)` checkpoints it (`CheckpointClock`, and after
    each fold)."""
    check_folds(fold, config.folds)
    state = state if state is not None else {"scores": {}, "folds": [], "current": None}
    steps = fold_steps(config, fold, int(env.frame_label.max()) + 1)
    for f in range(config.folds):
        held = fold == f
        frames = FrameSubset.of(env, ~held)
        if f in state["scores"]:
            continue
        began = time.perf_counter()
        net, optimizer, rng, selection, start = _fold_trunk(make_network, config, f,
                                                            state["current"])

        clock = CheckpointClock(config.checkpoint_seconds)

        def end_of_epoch(done: int, metrics: dict, kept: TrunkSelection, last: bool,
                         f: int = f, net: DAORNetwork = net, optimizer=optimizer, rng=rng,
                         clock: CheckpointClock = clock) -> None:
            if not last and clock.due():
                save(_fold_checkpoint(state, f, done, net, optimizer, rng, kept))

        before = sum(steps[:f])
        report = None if on_step is None else (
            lambda s, metrics, b=before: on_step(b + s, metrics))
        kept = train_trunk(net, frames, val_env, optimizer, config, rng, start, selection,
                           end_of_epoch, report)
        _, scores, _ = net.perceive_frames(env.observations[held])
        state["scores"][f] = scores
        state["folds"].append({
            "fold": f, "train_frames": frames.num_frames, "scored_frames": int(held.sum()),
            "selected_epoch": kept.selected_epoch,
            "accuracy": float((scores.argmax(-1) == env.frame_label[held]).float().mean()),
            "seconds_this_session": time.perf_counter() - began,
        })
        state["current"] = None
        save(state)
    first = next(iter(state["scores"].values()))
    table = first.new_empty(env.num_frames, first.shape[1])
    for f, scores in state["scores"].items():
        table[fold == f] = scores
    accuracy = float((table.argmax(-1) == env.frame_label).float().mean())
    return table, {"folds": config.folds, "per_fold": state["folds"], "accuracy": accuracy}


@dataclass
class FoldsResult:
    """What the fold trunks did: summary.json's ``out_of_fold`` (daor/train/summary.py)."""

    folds: int
    per_fold: list[dict]  # each fold trunk's train_frames, scored_frames, selected_epoch,
    #                       accuracy on its fold and seconds_this_session
    accuracy: float  # of the table, outside the validation tracks
    objects_by_tracks: int  # how the objects were dealt into folds
    objects_by_arcs: int


def write_out_of_fold(run_dir: Path, global_frame: torch.Tensor, scores: torch.Tensor,
                      folds: int) -> None:
    """RUN/out_of_fold.safetensors: store frames and their out-of-fold unscaled scores."""
    write_safetensors(run_dir / OUT_OF_FOLD_NAME,
                      {"global_frame": global_frame.cpu(), "scores": scores.cpu().contiguous()},
                      {"format": OUT_OF_FOLD_FORMAT, "folds": str(folds)})


def read_out_of_fold(run_dir: Path) -> tuple[torch.Tensor, torch.Tensor]:
    """(store frames, out-of-fold unscaled scores) of RUN/out_of_fold.safetensors."""
    _, tensors = read_safetensors(run_dir / OUT_OF_FOLD_NAME)
    return tensors["global_frame"], tensors["scores"]


class FoldsPhase:
    """The fold trunks as a step of the two-phase recipe (daor/train/run.py), after the
    trunk phase: its table goes to RUN/out_of_fold.safetensors, where the value phase reads
    it (and completes it with the validation frames' scores)."""

    name = "out_of_fold"
    timed_as = "folds"

    def run(self, ctx: Context) -> FoldsResult:
        config, env = ctx.config, ctx.env
        fold = torch.as_tensor(ctx.store_fold, device=ctx.device)[env.global_frame]
        total = sum(fold_steps(config, fold, env.num_classes))
        table, done = train_fold_trunks(
            lambda: build_network(config, env).to(ctx.device), env, ctx.val_env, fold, config,
            ctx.state_of(self.name), lambda state: ctx.save(self.name, state),
            ctx.reporter(self.name, total))
        write_out_of_fold(ctx.run_dir, env.global_frame, table, config.folds)
        return FoldsResult(**done, **fold_kinds(ctx.store.arrays, ctx.store_fold, config.folds))

