"""Training benchmarks: the full step against the bare CNN step, one `quick` model end to end,
paper-scale models, and the scaling of the step with batch size and classes.

Sections `train`, `quick_model`, `paper_model`, `paper_experiment` and `scaling` of
benchmarks/run.py; their FLOP counts are measured against a large fp32 matmul.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch
from common import (
    TRAIN_CLASSES,
    Sizes,
    bare_cnn_step,
    best_seconds,
    full_step,
    images_per_iteration,
    synthetic_store,
    train_setup,
)
from torch import nn

from daor.data.store.tracks import write_store
from daor.model.trunk import VisualTrunk

HERE = Path(__file__).resolve().parent


# ---------------------------------------------------------------- FLOPs


def matmul_flops_per_s(n: int, repeats: int, device: str = "cpu") -> float:
    """Practical fp32 FLOP/s: best time of an n×n by n×n matrix product (2n³ FLOPs)."""
    gen = torch.Generator().manual_seed(0)
    a = torch.randn(n, n, generator=gen).to(device)
    b = torch.randn(n, n, generator=gen).to(device)

    def product() -> None:
        torch.mm(a, b)
        if device == "cuda":
            torch.cuda.synchronize()

    return 2.0 * n**3 / min(best_seconds(product, repeats, warmup=1))


def cnn_forward_flops(num_classes: int, image_size: int = 64) -> int:
    """Conv and linear FLOPs (2 per multiply-add) of one image's forward pass, counted from
    the layer shapes that a forward pass of the trunk reports."""
    trunk = VisualTrunk(num_classes, image_size).eval()
    total = 0

    def count(module: nn.Module, _inputs: tuple, output: torch.Tensor) -> None:
        nonlocal total
        if isinstance(module, nn.Conv2d):
            k = module.in_channels // module.groups * math.prod(module.kernel_size)
            total += 2 * output[0].numel() * k
        elif isinstance(module, nn.Linear):
            total += 2 * module.in_features * module.out_features

    hooks = [m.register_forward_hook(count) for m in trunk.modules()]
    with torch.no_grad():
        trunk(torch.zeros(1, 3, image_size, image_size))
    for h in hooks:
        h.remove()
    return total


# ---------------------------------------------------------------- the training step


def interleaved_seconds(steps: dict[str, Callable[[], object]],
                        rounds: int) -> dict[str, list[float]]:
    """Each step once untimed (warm-up), then `rounds` rounds of one timed call of each in
    turn, so that a change in the machine's load reaches every step alike."""
    for fn in steps.values():  # warm-up
        fn()
    times: dict[str, list[float]] = {k: [] for k in steps}
    for _ in range(rounds):
        for name, fn in steps.items():
            times[name] += best_seconds(fn, 1, warmup=0)
    return times


def bench_training(store: Path, device: str, sizes: Sizes, matmul: float) -> dict:
    """Full step (both encodings) and bare CNN step at batch 128, interleaved round by round."""
    setups = {enc: train_setup(store, 128, enc, device) for enc in ("dirichlet", "nb")}
    steps: dict[str, Callable[[], object]] = {
        "dirichlet": full_step(setups["dirichlet"]),
        "nb": full_step(setups["nb"]),
        "bare_cnn": bare_cnn_step(setups["dirichlet"]),
    }
    times = interleaved_seconds(steps, sizes.train_repeats)
    images = images_per_iteration(setups["dirichlet"].config)
    flops_per_image = 2 * cnn_forward_flops(TRAIN_CLASSES)  # (3F + F) per 2 images
    bare = images / min(times["bare_cnn"])
    out = {
        "device": device,
        "batch": 128,
        "horizon": setups["dirichlet"].config.horizon,
        "optimizer": setups["dirichlet"].config.optimizer,
        "images_per_iteration": images,
        "bare_cnn_images_per_s": bare,
        "bare_cnn_seconds": times["bare_cnn"],
        "cnn_flops_per_image": flops_per_image,
        "cnn_flops_per_s": bare * flops_per_image,
        "matmul_flops_per_s": matmul,
        "cnn_fraction_of_matmul": bare * flops_per_image / matmul,
    }
    for enc in ("dirichlet", "nb"):
        full = images / min(times[enc])
        out[enc] = {
            "train_images_per_s": full,
            "train_vs_bare_cnn": full / bare,
            "seconds": times[enc],
        }
    return out


# ---------------------------------------------------------------- whole models


def trunk_phase_flops(trunk: dict, batch: int, num_classes: int) -> float:
    """Conv and linear FLOPs of a trunk phase as summary.json's `trunk` records it: forward
    and backward (3F) of every image trained on, and a forward (F) of every scored
    validation frame after each epoch."""
    flops = cnn_forward_flops(num_classes)
    trained = min(trunk["steps"] * batch, trunk["epochs"] * trunk["train_frames"])
    return (3 * trained + trunk["epochs"] * trunk["validation_frames_scored"]) * flops


def bench_paper_model(tmp: Path, store: Path, matmul: float, arm: str = "left") -> dict:
    """One paper-scale DN model as `daor reproduce` makes it (its shared trunk, then the value
    phase), then its evaluation with every policy, the BTS plan included, on a store of the
    `paper` preset (`daor data sim paper7.h5 --preset paper --seed 7`): the parts' seconds
    from the runs' timings and summaries, and the trunk phase's fraction of matmul."""
    from daor.experiments.reproduce import reproduce

    began = time.perf_counter()
    reproduce(str(store), str(tmp / "paper-exp"), seeds=1, arms=[arm], variants=("DN",))
    seconds = time.perf_counter() - began
    return {"store": str(store), "total_seconds": seconds,
            **paper_model_times(tmp / "paper-exp", arm, 0, matmul)}


def paper_model_times(exp: Path, arm: str, seed: int, matmul: float) -> dict:
    """The seconds of the parts of the DN model of `arm` and `seed` in an experiment folder of
    `daor reproduce` (its trunk's `timings.json`, its own, its summary), and the trunk
    phase's fraction of `matmul` FLOP/s."""
    trunk_dir, run_dir = exp / "trunks" / f"{arm}-s{seed}", exp / "runs" / f"DN-{arm}-s{seed}"
    trunk_times = json.loads((trunk_dir / "timings.json").read_text())
    run_times = json.loads((run_dir / "timings.json").read_text())
    summary = json.loads((run_dir / "summary.json").read_text())
    trunk = summary["trunk"]
    batch = json.loads((run_dir / "config.json").read_text())["trunk_batch"]
    flops = trunk_phase_flops(trunk, batch, len(summary["classes"]))
    trunk_seconds = trunk["seconds_this_session"]
    return {
        "arm": arm, "seed": seed, "classes": len(summary["classes"]),
        "train_frames": trunk["train_frames"], "trunk_steps": trunk["steps"],
        "model_seconds": trunk_times["trunk"] + trunk_times["test_frames"] + run_times["train"],
        "trunk_run_seconds": trunk_times["trunk"],
        "trunk_phase_seconds": trunk_seconds,
        "frame_outputs_seconds": trunk_times["test_frames"],
        "value_phase_seconds": run_times["train"],
        "plan_seconds": run_times.get("plan", 0.0),
        "evaluation_seconds": run_times.get("plan", 0.0) + run_times["evaluate_total"],
        "evaluate_seconds": run_times["evaluate"],
        "trunk_fraction_of_matmul": flops / trunk_seconds / matmul,
    }


def bench_paper_experiment(exp: Path, matmul: float) -> list[dict]:
    """`paper_model_times` of every DN model of a finished paper-scale experiment folder (the
    grid's own timings: its trunks and models were made by the code `paper_model` runs)."""
    manifest = json.loads((exp / "experiment.json").read_text())
    first = manifest.get("base_seed", 0)
    return [paper_model_times(exp, arm, seed, matmul)
            for seed in range(first, first + manifest["seeds"]) for arm in manifest["arms"]
            if (exp / "runs" / f"DN-{arm}-s{seed}" / "timings.json").exists()]


def bench_quick_model(tmp: Path, quick: bool, matmul: float) -> dict:
    """One `quick` model end to end (`daor train --preset quick`, DN, left arm, seed 0) on the
    simulated `small` store with seed 7 (the `tiny` store with --quick), the store made first.

    `trunk_fraction_of_matmul`: the trunk phase's conv+linear FLOP/s (each epoch: forward and
    backward of every training frame, 3F, and a forward of every scored validation frame, F)
    over the large fp32 matmul's."""
    from daor.data.sim.config import PRESETS
    from daor.data.sim.simulate import simulate
    from daor.train import preset, train

    name = "tiny" if quick else "small"
    store = write_store(tmp / f"{name}7.h5", simulate(PRESETS[name], seed=7, workers=2))
    config = preset("quick", data=str(store), out=str(tmp / "quick-run"), no_revisit=True)
    began = time.perf_counter()
    run = train(config, tensorboard=False)
    seconds = time.perf_counter() - began
    summary = json.loads((run / "summary.json").read_text())
    trunk = summary["trunk"]
    trunk_flops = trunk_phase_flops(trunk, config.trunk_batch, len(summary["classes"]))
    return {
        "store": f"{name}, seed 7",
        "quick_model_seconds": seconds,
        "trunk_seconds": trunk["seconds_this_session"],
        "value_phase_seconds": summary["seconds"]["values"],
        "head_phase_seconds": summary["head"]["seconds"],
        "head_members": summary["head"]["members"],
        "trunk_flops_per_s": trunk_flops / trunk["seconds_this_session"],
        "trunk_fraction_of_matmul": trunk_flops / trunk["seconds_this_session"] / matmul,
        "train_frames": trunk["train_frames"],
        "validation_frames": trunk["validation_frames"],
    }


# ---------------------------------------------------------------- scaling


def probe(mode: str, store: Path, batch: int, repeats: int, encoding: str = "dirichlet") -> dict:
    """One setting in a fresh process (benchmarks/memory_probe.py)."""
    cmd = [sys.executable, str(HERE / "memory_probe.py"), mode, str(store), "--batch",
           str(batch), "--encoding", encoding, "--repeats", str(repeats)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        return {"mode": mode, "batch": batch, "error": done.stderr.strip().splitlines()[-1:]}
    return json.loads(done.stdout.strip().splitlines()[-1])


def bench_scaling(tmp: Path, store: Path, sizes: Sizes) -> dict:
    """Full step vs batch size; belief layer alone (batch 128) and full step (batch 16) vs C."""
    r = sizes.scaling_repeats
    by_batch = [probe("full", store, b, r) for b in sizes.scaling_batches]
    by_classes = []
    for c in sizes.scaling_classes:
        path = synthetic_store(tmp, c, frames_per_track=8, tracks_per_class=1)
        row = {"classes": c, "belief_b128": probe("belief", path, 128, r)}
        if c in sizes.scaling_full_classes:
            row["full_b16"] = probe("full", path, 16, r)
        by_classes.append(row)
    return {"by_batch": by_batch, "by_classes": by_classes}
