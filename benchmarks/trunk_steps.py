"""Single-view validation accuracy against trunk steps: what the trunk schedule's cap rests on.

For each budget of steps per class, a fresh trunk (the run's seed) is trained by the trunk
phase of the `quick` recipe with that budget as its cap, the learning rate halved at half and
three quarters of it; after each epoch and at its end it is scored on the validation tracks
(every other frame, as the trunk phase does; `--set validation_tracks=0` trains on every
training track and scores none). Prints one JSON line per budget:

    python benchmarks/trunk_steps.py STORE --arm left --budgets 8 16 32 56 --seeds 0 \
        --warmup 300 [--set dropout=0.5 trunk_weight_decay=0.05] [--test-stride 4]
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from daor.common.options import parse_text
from daor.data.store.tracks import open_store
from daor.data.store.validation import validation_tracks
from daor.env.rotation import RotationEnv
from daor.run.config import TrainConfig
from daor.train import trunk_phase
from daor.train.context import build_network
from daor.train.random_state import RandomState
from daor.train.schedules import trunk_schedule


def probe(store_path: str, arm: str, budget: int, seed: int, store=None,
          warmup: int = 0, overrides: dict | None = None, test_stride: int = 0) -> dict:
    """Train one trunk capped at `budget` steps per class (`overrides`: other TrainConfig
    fields); its validation scores, and its single-view accuracy on every `test_stride`-th
    test frame of the arm where that is not 0."""
    store = store or open_store(store_path, in_memory=True)
    config = TrainConfig(data=store_path, arm=arm, seed=seed, trunk_warmup=warmup,
                         trunk_max_steps_per_class=budget, **(overrides or {}))
    config.validate()
    held = validation_tracks(store.arrays, arm, config.validation_tracks, seed)
    env = RotationEnv(store, "train", arm, exclude_tracks=held)
    val = RotationEnv(store, "train", arm, only_tracks=held) if len(held) else None
    schedule = trunk_schedule(config, env.num_frames, env.num_classes)
    rng = RandomState.from_seed(seed)
    net = build_network(config, env)
    optimizer = trunk_phase.build_trunk_optimizer(config, net)
    epochs: list[dict] = []
    began = time.perf_counter()

    def end_of_epoch(done: int, metrics: dict, kept, last: bool) -> None:
        epochs.append({"epoch": done, "seconds": time.perf_counter() - began,
                       "val_accuracy": metrics.get("trunk/val_accuracy"),
                       "val_nll": metrics.get("trunk/val_nll")})

    kept = trunk_phase.train_trunk(net, env, val, optimizer, config, rng, 0,
                                   trunk_phase.TrunkSelection(), end_of_epoch)
    test_accuracy = None
    if test_stride:
        test = RotationEnv(store, "test", arm)
        _, test_accuracy, _ = trunk_phase.validation_scores(
            net, test.observations[::test_stride], test.frame_label[::test_stride])
    return {"budget_steps_per_class": budget, "steps": schedule.steps, "seed": seed,
            "warmup": warmup, "overrides": overrides or {}, "test_accuracy": test_accuracy,
            "train_frames": env.num_frames, "selected_epoch": kept.selected_epoch,
            "seconds": time.perf_counter() - began, "epochs": epochs}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("store")
    p.add_argument("--arm", default="left")
    p.add_argument("--budgets", type=int, nargs="+", default=[8, 16, 32, 56])
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--warmup", type=int, default=0, help="trunk_warmup (steps)")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="other TrainConfig fields, e.g. dropout=0.5 trunk_weight_decay=0.05")
    p.add_argument("--test-stride", type=int, default=0,
                   help="score every k-th test frame of the arm at the end (0: none)")
    args = p.parse_args()
    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        overrides[key] = parse_text(TrainConfig, key, value)
    if args.threads:
        torch.set_num_threads(args.threads)
    store = open_store(args.store, in_memory=True)
    for seed in args.seeds:
        for budget in args.budgets:
            print(json.dumps(probe(args.store, args.arm, budget, seed, store, args.warmup,
                                   overrides, args.test_stride)), flush=True)


if __name__ == "__main__":
    main()
