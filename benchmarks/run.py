"""daor benchmarks: training throughput, environment, decision latency, data, scaling.

    python benchmarks/run.py [--quick] [--json FILE]

Prints a table and writes the results as JSON (see benchmarks/README.md for the keys).
Throughputs are best-of-repeats (the machine may be shared); latencies are median and p99.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import (
    IMAGE_DEFINITION,
    bare_cnn_step,
    best_seconds,
    full_step,
    images_per_iteration,
    load_average,
    synthetic_arrays,
    synthetic_store,
    train_setup,
)

from daor.data.store import TrackStore, write_store
from daor.env.rotation import RotationEnv
from daor.model.trunk import VisualTrunk

HERE = Path(__file__).resolve().parent
TRAIN_CLASSES = 10
GOALS = {
    "train_vs_bare_cnn": 0.9,
    "env_transitions_per_s": 1e6,
    "decision_latency_ms": 3.0,
    "live_steps_per_s": 300.0,
}


@dataclass(frozen=True)
class Sizes:
    """Repeat counts and problem sizes of one run (`--quick` or full)."""

    train_repeats: int
    matmul_n: int
    env_episodes: int
    decisions: int
    store_frames_per_track: int
    sim_objects: int
    scaling_batches: tuple[int, ...]
    scaling_classes: tuple[int, ...]
    scaling_full_classes: tuple[int, ...]
    scaling_repeats: int
    live_episodes: int


QUICK = Sizes(1, 2048, 100, 100, 50, 2, (16, 32, 64), (10, 100, 1000), (10, 100), 1, 60)
FULL = Sizes(4, 4096, 1000, 400, 250, 6, (16, 32, 64, 128), (10, 100, 1000), (10, 100, 1000), 2,
             400)


# ---------------------------------------------------------------- machine and FLOPs


def machine() -> dict:
    """CPU model, cores, torch version and threads, CUDA device if any."""
    model = platform.processor() or "unknown"
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name:"):
                model = line.split(":", 1)[1].strip()
    except OSError:
        pass
    cuda = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    return {
        "cpu": model,
        "cores": len(os.sched_getaffinity(0)),
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "python": platform.python_version(),
        "cuda": cuda,
    }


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


# ---------------------------------------------------------------- 1. training throughput


def bench_training(store: Path, device: str, sizes: Sizes, matmul: float) -> dict:
    """Full step (both encodings) and bare CNN step at batch 128, interleaved round by round."""
    setups = {enc: train_setup(store, 128, enc, device) for enc in ("dirichlet", "nb")}
    steps: dict[str, Callable[[], object]] = {
        "dirichlet": full_step(setups["dirichlet"]),
        "nb": full_step(setups["nb"]),
        "bare_cnn": bare_cnn_step(setups["dirichlet"]),
    }
    for fn in steps.values():  # warm-up
        fn()
    times: dict[str, list[float]] = {k: [] for k in steps}
    for _ in range(sizes.train_repeats):
        for name, fn in steps.items():
            times[name] += best_seconds(fn, 1, warmup=0)
    images = images_per_iteration(setups["dirichlet"].config)
    flops_per_image = 2 * cnn_forward_flops(TRAIN_CLASSES)  # (3F + F) per 2 images
    bare = images / min(times["bare_cnn"])
    out = {
        "device": device,
        "batch": 128,
        "moves": setups["dirichlet"].config.moves,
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
    from daor.data.sim import simulate
    from daor.data.sim_config import PRESETS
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
        "value_phase_seconds": summary["value_phase_seconds"],
        "head_phase_seconds": summary["head"]["seconds"],
        "head_members": summary["head"]["members"],
        "trunk_flops_per_s": trunk_flops / trunk["seconds_this_session"],
        "trunk_fraction_of_matmul": trunk_flops / trunk["seconds_this_session"] / matmul,
        "train_frames": trunk["train_frames"],
        "validation_frames": trunk["validation_frames"],
    }


# ---------------------------------------------------------------- 2. environment


def bench_env(store: Path, sizes: Sizes, batch: int = 128, moves: int = 5) -> dict:
    """Transitions per second: episodes of `moves` × (allowed(), step()), reset included."""
    ts = TrackStore(store, in_memory=True)
    gen = torch.Generator().manual_seed(0)
    result = {"batch": batch, "moves_per_episode": moves}
    for name, no_revisit in (("plain", False), ("no_revisit", True)):
        env = RotationEnv(ts, "train", "left", no_revisit=no_revisit)
        actions = torch.randint(env.num_actions, (moves, batch), generator=gen)
        seconds = min(best_seconds(lambda e=env, a=actions: _episodes(e, a, sizes, gen), 3))
        result[name] = sizes.env_episodes * moves * batch / seconds
    return result


def _episodes(env: RotationEnv, actions: torch.Tensor, sizes: Sizes, gen: torch.Generator) -> None:
    """`sizes.env_episodes` episodes of len(actions) moves, each a reset then allowed+step."""
    for _ in range(sizes.env_episodes):
        env.reset(actions.shape[1], generator=gen)
        for a in actions:
            env.allowed()
            env.step(a)


# ---------------------------------------------------------------- 3. decision latency


def _decisions(store: Path, count: int, context: Callable[[], object]) -> tuple[list, list]:
    """Latency (ms) of `count` decisions at batch 1, episodes of 5, and the Q values seen."""
    s = train_setup(store, 1, "dirichlet")
    net, env = s.net.eval(), RotationEnv(TrackStore(store, in_memory=True), "train", "left")
    gen = torch.Generator().manual_seed(1)
    times, qs = [], []
    with context():
        for i in range(count + 10):
            if i % 5 == 0:
                env.reset(1, generator=gen)
                state, prev = net.initial_state(1), None
            began = time.perf_counter()
            out = net.step(env.observe(), state, prev)
            action = out.q.masked_fill(~env.allowed(), -math.inf).argmax(-1)
            env.step(action)
            state, prev = out.state, action
            times.append((time.perf_counter() - began) * 1e3)
            qs.append(out.q.clone())
    return times[10:], qs


def _onnx_decisions(store: Path, count: int) -> dict | None:
    """Median and p99 latency (ms) of `count` decisions by onnxruntime on one thread, the
    network `_decisions` uses exported (`daor/model/decision.py`); None without onnxruntime."""
    try:
        import onnxruntime
    except ModuleNotFoundError:
        return None
    from daor.model.decision import (
        action_weights,
        export_onnx,
        first_view_weights,
        session_feeds,
    )

    s = train_setup(store, 1, "dirichlet")
    net = s.net.eval()
    env = RotationEnv(TrackStore(store, in_memory=True), "train", "left")
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "model.onnx")
        export_onnx(net, path)
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads, options.inter_op_num_threads = 1, 1
        session = onnxruntime.InferenceSession(path, options, providers=["CPUExecutionProvider"])
    gen, times, h = torch.Generator().manual_seed(1), [], env.num_actions
    for i in range(count + 10):
        if i % 5 == 0:
            env.reset(1, generator=gen)
            state, weights = net.initial_state(1).numpy(), first_view_weights(h).numpy()
        obs = env.observe().numpy()
        began = time.perf_counter()
        state, _, q = session.run(None, session_feeds(session, obs, state, weights))
        times.append((time.perf_counter() - began) * 1e3)
        action = int(np.where(env.allowed()[0].numpy(), q[0], -np.inf).argmax())
        env.step(torch.tensor([action]))
        weights = action_weights(action, h).numpy()
    t = times[10:]
    return {"median": float(np.median(t)), "p99": float(np.percentile(t, 99))}


def bench_latency(store: Path, sizes: Sizes) -> dict:
    """One robot decision on one thread: torch under no_grad and under inference_mode, and
    the exported decision step under onnxruntime."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        results = {name: _decisions(store, sizes.decisions, ctx)
                   for name, ctx in (("no_grad", torch.no_grad),
                                     ("inference_mode", torch.inference_mode))}
        onnx = _onnx_decisions(store, sizes.decisions)
    finally:
        torch.set_num_threads(threads)
    (_, q_a), (_, q_b) = results.values()
    identical = all(torch.equal(a, b) for a, b in zip(q_a, q_b, strict=True))
    summary = {
        name: {"median": float(np.median(t)), "p99": float(np.percentile(t, 99))}
        for name, (t, _) in results.items()
    }
    best = min(summary, key=lambda k: summary[k]["median"]) if identical else "no_grad"
    return {**summary[best], "mode": best, "by_mode": summary, "identical_outputs": identical,
            "onnxruntime": onnx, "decisions": sizes.decisions, "threads": 1}


# ---------------------------------------------------------------- 4. data


def bench_sim(sizes: Sizes) -> dict:
    """Frames per second of the simulator in one process (tiny preset, fewer objects)."""
    try:
        from daor.data.sim import simulate
        from daor.data.sim_config import config_from
    except ImportError as err:
        return {"available": False, "reason": f"daor.data.sim: {err}"}
    families = 1 if sizes.sim_objects >= 3 else 0
    cfg = config_from("tiny", num_objects=sizes.sim_objects, num_families=families)
    began = time.perf_counter()
    try:
        arrays = simulate(cfg, seed=0, workers=1)
    except Exception as err:
        return {"available": False, "reason": f"{type(err).__name__}: {err}"}
    seconds = time.perf_counter() - began
    return {"available": True, "frames": arrays.num_frames, "seconds": seconds,
            "frames_per_s": arrays.num_frames / seconds, "config": "tiny, "
            f"{sizes.sim_objects} objects, 1 worker (setup included)"}


def _live_episodes(env, episodes: int, seed: int) -> int:
    """Play `episodes` episodes of random discrete turns; returns the steps taken."""
    rng = np.random.default_rng(seed)
    steps = 0
    for e in range(episodes):
        env.reset(seed=seed + e)
        done = False
        while not done:
            done = env.step(int(rng.integers(env.action_space.n)))[3]
            steps += 1
    return steps


def bench_live(sizes: Sizes) -> dict:
    """Steps per second of `daor/LiveRotation-v0` (small preset, 64×64, 5 moves an
    episode, resets and their scene building included): one process, then Gymnasium's
    AsyncVectorEnv with one process per core."""
    try:
        import gymnasium as gym

        import daor
        from daor.env.live import LiveRotationEnv
    except ImportError as err:
        return {"available": False, "reason": str(err)}
    env = LiveRotationEnv(preset="small")
    _live_episodes(env, 2, seed=10_000)  # connect, load meshes
    began = time.perf_counter()
    steps = _live_episodes(env, sizes.live_episodes, seed=0)
    single = steps / (time.perf_counter() - began)
    env.close()
    workers = max(1, os.cpu_count() or 1)
    vec = gym.vector.AsyncVectorEnv(
        [lambda: gym.make(daor.LIVE_ENV_ID, preset="small") for _ in range(workers)]
    )
    vec.reset(seed=0)
    rng = np.random.default_rng(0)
    vec.step(rng.integers(10, size=workers))  # warm-up
    rounds = sizes.live_episodes * 5 // workers
    began = time.perf_counter()
    for _ in range(rounds):
        vec.step(rng.integers(10, size=workers))  # autoreset at the end of each episode
    vector = rounds * workers / (time.perf_counter() - began)
    vec.close()
    return {"available": True, "steps_per_s": single, "episodes": sizes.live_episodes,
            "vector_processes": workers, "vector_steps_per_s": vector,
            "config": "small preset, 64x64, 5 moves an episode, random discrete turns"}


def bench_store(tmp: Path, sizes: Sizes) -> dict:
    """Write a ~20k-frame (quick: 4k) store, then time opening it and loading it."""
    arrays = synthetic_arrays(40, frames_per_track=sizes.store_frames_per_track,
                              tracks_per_class=2)
    path = tmp / "store_bench.h5"
    began = time.perf_counter()
    write_store(path, arrays)
    write_s = time.perf_counter() - began

    def open_only() -> None:
        TrackStore(path).close()

    def load() -> None:
        TrackStore(path, in_memory=True)

    return {
        "frames": arrays.num_frames,
        "bytes": path.stat().st_size,
        "write_s": write_s,
        "open_s": min(best_seconds(open_only, 3)),
        "load_s": min(best_seconds(load, 3)),
        "note": "file just written: the OS page cache is warm",
    }


# ---------------------------------------------------------------- 5. scaling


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


# ---------------------------------------------------------------- report


def headline(results: dict) -> dict:
    """The top-level keys of the JSON (dirichlet on CPU for the training ones)."""
    cpu = results["train"]["cpu"]
    return {
        "train_images_per_s": cpu["dirichlet"]["train_images_per_s"],
        "bare_cnn_images_per_s": cpu["bare_cnn_images_per_s"],
        "train_vs_bare_cnn": cpu["dirichlet"]["train_vs_bare_cnn"],
        "cnn_fraction_of_matmul": cpu["cnn_fraction_of_matmul"],
        **{k: results["quick_model"][k] for k in ("quick_model_seconds",
                                                  "trunk_fraction_of_matmul",
                                                  "head_phase_seconds")},
        "env_transitions_per_s": {k: results["env"][k] for k in ("plain", "no_revisit")},
        "decision_latency_ms": {k: results["latency"][k] for k in ("median", "p99")},
        "sim_frames_per_s": results["sim"].get("frames_per_s"),
        "live_steps_per_s": results["live"].get("steps_per_s"),
        "live_vector_steps_per_s": results["live"].get("vector_steps_per_s"),
        "store_open_s": results["store"]["open_s"],
        "store_load_s": results["store"]["load_s"],
    }


def goals(h: dict) -> dict:
    """Each goal with its measured value and whether it is met."""
    return {
        "train_within_10pct_of_bare_cnn": h["train_vs_bare_cnn"] >= GOALS["train_vs_bare_cnn"],
        "env_1e6_transitions_per_s": min(h["env_transitions_per_s"].values())
        >= GOALS["env_transitions_per_s"],
        "decision_median_under_3ms": h["decision_latency_ms"]["median"]
        < GOALS["decision_latency_ms"],
        "live_300_steps_per_s": (h["live_steps_per_s"] or 0.0) >= GOALS["live_steps_per_s"],
    }


def _fmt(x: float | None) -> str:
    if x is None:
        return "unavailable"
    return f"{x:,.0f}" if abs(x) >= 100 else f"{x:.3g}"


def table(results: dict) -> str:
    """The human-readable summary."""
    h, m = results, results["meta"]
    t = h["train"]
    lines = [f"daor benchmarks ({'quick' if m['quick'] else 'full'}) {m['date']}",
             f"{m['machine']['cpu']}, {m['machine']['cores']} cores, "
             f"torch {m['machine']['torch']}, {m['machine']['threads']} threads; "
             f"load average {m['load_average_start']} -> "
             f"{m['load_average_end']}", IMAGE_DEFINITION, ""]
    row = "{:<44} {:>16} {:>16}"
    lines.append(row.format("measure", "value", "goal"))
    for device, r in t.items():
        if r is None:
            lines.append(row.format(f"train [{device}]", "unavailable", ""))
            continue
        for enc in ("dirichlet", "nb"):
            lines.append(row.format(f"train images/s, batch 128 [{device}, {enc}]",
                                    _fmt(r[enc]["train_images_per_s"]), ""))
            lines.append(row.format(f"  full step / bare CNN step [{enc}]",
                                    f"{r[enc]['train_vs_bare_cnn']:.3f}", ">= 0.90"))
        lines.append(row.format(f"bare CNN images/s [{device}]", _fmt(r["bare_cnn_images_per_s"]),
                                ""))
        lines.append(row.format(f"CNN GFLOP/s / matmul GFLOP/s [{device}]",
                                f"{r['cnn_flops_per_s'] / 1e9:.1f} / "
                                f"{r['matmul_flops_per_s'] / 1e9:.1f}", ""))
        lines.append(row.format("  CNN fraction of matmul", f"{r['cnn_fraction_of_matmul']:.3f}",
                                ""))
    q = h["quick_model"]
    lines.append(row.format(f"quick model s, end to end ({q['store']})",
                            f"{q['quick_model_seconds']:.1f}", ""))
    lines.append(row.format("  trunk phase s / value phase s / heads s",
                            f"{q['trunk_seconds']:.1f} / {q['value_phase_seconds']:.1f} / "
                            f"{q['head_phase_seconds']:.1f}", ""))
    lines.append(row.format("  trunk phase fraction of matmul",
                            f"{q['trunk_fraction_of_matmul']:.3f}", ""))
    e = h["env"]
    lines.append(row.format("env transitions/s, batch 128, plain", _fmt(e["plain"]), ">= 1e6"))
    lines.append(row.format("env transitions/s, batch 128, no-revisit", _fmt(e["no_revisit"]),
                            ">= 1e6"))
    lat = h["latency"]
    lines.append(row.format(f"decision latency ms, median ({lat['mode']})",
                            f"{lat['median']:.3f}", "< 3"))
    lines.append(row.format("decision latency ms, p99", f"{lat['p99']:.3f}", ""))
    if lat.get("onnxruntime"):
        lines.append(row.format("decision latency ms, median (onnxruntime)",
                                f"{lat['onnxruntime']['median']:.3f}", "< 3"))
    lines.append(row.format("sim frames/s (1 process)", _fmt(h["sim"].get("frames_per_s")), ""))
    live = h["live"]
    lines.append(row.format("live env steps/s (1 process)", _fmt(live.get("steps_per_s")),
                            ">= 300"))
    lines.append(row.format(f"live env steps/s ({live.get('vector_processes')} processes, "
                            "vector)", _fmt(live.get("vector_steps_per_s")), ""))
    s = h["store"]
    lines.append(row.format(f"store open s ({s['frames']} frames)", f"{s['open_s']:.4f}", ""))
    lines.append(row.format(f"store load s ({s['frames']} frames)", f"{s['load_s']:.3f}", ""))
    lines += ["", "scaling with batch (full step, dirichlet, C=10):",
              "{:>6} {:>12} {:>16}".format("batch", "images/s", "peak RSS MiB")]
    for r in h["scaling"]["by_batch"]:
        lines.append("{:>6} {:>12} {:>16}".format(r["batch"], _fmt(r.get("images_per_s")),
                                                  r.get("peak_rss_delta_mib", r.get("error"))))
    lines += ["", "scaling with classes (dirichlet, H=10 actions):",
              "{:>6} {:>8} {:>22} {:>10} {:>20} {:>10}".format(
                  "C", "C x H", "belief+head ms/iter", "MiB", "full b16 images/s", "MiB")]
    for r in h["scaling"]["by_classes"]:
        b, f = r["belief_b128"], r.get("full_b16", {})
        lines.append("{:>6} {:>8} {:>22} {:>10} {:>20} {:>10}".format(
            r["classes"], b.get("dirichlet_units", ""),
            f"{b['seconds_per_iteration'] * 1e3:.1f}" if "seconds_per_iteration" in b else "error",
            b.get("peak_rss_delta_mib", ""), _fmt(f.get("images_per_s")) if f else "-",
            f.get("peak_rss_delta_mib", "-")))
    lines += ["", "goals: " + ", ".join(f"{k}={'met' if v else 'NOT met'}"
                                        for k, v in h["goals"].items())]
    return "\n".join(lines)


def timed(meta: dict, name: str, fn: Callable[[], object]) -> object:
    """Run one section, logging the load average to stderr and its duration to `meta`."""
    print(f"[{name}] load average {load_average()}", file=sys.stderr, flush=True)
    began = time.perf_counter()
    value = fn()
    meta["section_seconds"][name] = round(time.perf_counter() - began, 1)
    return value


SECTIONS = ("train", "quick_model", "env", "latency", "sim", "live", "store", "scaling")
#: Sections run only when named in --only: they take many minutes.
LONG_SECTIONS = ("paper_model", "paper_experiment")


def run(quick: bool, only: tuple[str, ...] = SECTIONS, paper_store: Path | None = None,
        paper_experiment: Path | None = None) -> dict:
    """The benchmarks named in `only` (default: every one but the long ones); returns the
    results dictionary. The large matmul is measured whenever `train`, `quick_model` or
    `paper_model` runs."""
    sizes = QUICK if quick else FULL
    meta = {"date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
            "command": " ".join([Path(sys.executable).name, *sys.argv]), "quick": quick,
            "machine": machine(), "load_average_start": load_average()}
    results: dict = {"meta": meta, "image_definition": IMAGE_DEFINITION}
    with tempfile.TemporaryDirectory(prefix="daor-bench-") as tmp_name:
        tmp = Path(tmp_name)
        store = synthetic_store(tmp, TRAIN_CLASSES, frames_per_track=24, tracks_per_class=2)
        devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
        results["train"] = {"cpu": None, "cuda": None}
        meta["section_seconds"] = {}
        matmul: dict[str, float] = {}
        timed_models = {"train", "quick_model", "paper_model", "paper_experiment"}
        for d in devices if timed_models & set(only) else ():
            matmul[d] = timed(meta, f"matmul_{d}",
                              lambda d=d: matmul_flops_per_s(sizes.matmul_n, 5, d))
            if "train" in only:
                results["train"][d] = timed(
                    meta, f"train_{d}", lambda d=d: bench_training(store, d, sizes, matmul[d]))
        sections: dict[str, Callable[[], dict]] = {
            "quick_model": lambda: bench_quick_model(tmp, quick, matmul["cpu"]),
            "env": lambda: bench_env(store, sizes),
            "latency": lambda: bench_latency(store, sizes),
            "sim": lambda: bench_sim(sizes),
            "live": lambda: bench_live(sizes),
            "store": lambda: bench_store(tmp, sizes),
            "scaling": lambda: bench_scaling(tmp, store, sizes),
            "paper_model": lambda: bench_paper_model(tmp, paper_store, matmul["cpu"]),
            "paper_experiment": lambda: bench_paper_experiment(paper_experiment, matmul["cpu"]),
        }
        for name, fn in sections.items():
            if name in only:
                results[name] = timed(meta, name, fn)
    meta["load_average_end"] = load_average()
    if set(only) == set(SECTIONS):
        results.update(headline(results))
        results["goals"] = goals(results)
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description="daor benchmarks")
    parser.add_argument("--quick", action="store_true", help="small repeat counts (~2 minutes)")
    parser.add_argument("--json", type=Path, help="write the results here")
    parser.add_argument("--only", nargs="+", choices=SECTIONS + LONG_SECTIONS,
                        default=list(SECTIONS),
                        help="run only these sections (the table then lists what ran); "
                             "paper_model and paper_experiment run only when named")
    parser.add_argument("--paper-store", type=Path,
                        help="a `paper` preset store, for paper_model (daor data sim "
                             "paper7.h5 --preset paper --seed 7)")
    parser.add_argument("--paper-experiment", type=Path,
                        help="a finished `daor reproduce` folder on a `paper` store, for "
                             "paper_experiment (its DN models' timings)")
    args = parser.parse_args()
    if "paper_model" in args.only and args.paper_store is None:
        parser.error("paper_model needs --paper-store")
    if "paper_experiment" in args.only and args.paper_experiment is None:
        parser.error("paper_experiment needs --paper-experiment")
    began = time.perf_counter()
    results = run(args.quick, tuple(args.only), args.paper_store, args.paper_experiment)
    results["meta"]["seconds"] = time.perf_counter() - began
    print(table(results) if "goals" in results else json.dumps(
        {k: v for k, v in results.items() if k != "meta"}, indent=2))
    print(f"\n({results['meta']['seconds']:.0f} s)")
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
