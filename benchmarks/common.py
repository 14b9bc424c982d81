"""Shared pieces of the benchmarks: the run's sizes, synthetic stores, timing, the training
set-ups."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from daor.data.store.tracks import TrackArrays, TrackStore, write_store
from daor.env.rotation import RotationEnv
from daor.model.network import DAORNetwork
from daor.model.trunk import preprocess
from daor.run.config import TrainConfig, preset
from daor.train.algorithm import build_optimizer, train_iteration
from daor.train.context import build_network
from daor.train.random_state import RandomState

IMAGE_DEFINITION = (
    "images = batch x moves x 2 per training iteration: each move passes one image "
    "forward+backward (the step) and one forward (the look-ahead)"
)
#: Classes of the synthetic store that training, environment and latency run on.
TRAIN_CLASSES = 10


@dataclass(frozen=True, kw_only=True)
class Sizes:
    """Repeat counts and problem sizes of one run: `PRESETS["quick"]` or `PRESETS["full"]`."""

    train_repeats: int  # rounds of the interleaved training steps
    matmul_n: int  # side of the square matrices of the matmul
    env_episodes: int  # episodes in each timed call of the environment benchmark
    decisions: int  # timed decisions of each latency backend
    store_frames_per_track: int  # frames of each of the store benchmark's 81 tracks
    sim_objects: int  # objects the simulator makes
    scaling_batches: tuple[int, ...]  # batch sizes of the full step
    scaling_classes: tuple[int, ...]  # class counts of the belief layer alone
    scaling_full_classes: tuple[int, ...]  # class counts also run as a full step
    scaling_repeats: int  # timed repeats of each scaling setting
    live_episodes: int  # episodes of the live environment in one process


PRESETS = {
    "quick": Sizes(train_repeats=1, matmul_n=2048, env_episodes=100, decisions=100,
                   store_frames_per_track=50, sim_objects=2, scaling_batches=(16, 32, 64),
                   scaling_classes=(10, 100, 1000), scaling_full_classes=(10, 100),
                   scaling_repeats=1, live_episodes=60),
    "full": Sizes(train_repeats=4, matmul_n=4096, env_episodes=1000, decisions=400,
                  store_frames_per_track=250, sim_objects=6, scaling_batches=(16, 32, 64, 128),
                  scaling_classes=(10, 100, 1000), scaling_full_classes=(10, 100, 1000),
                  scaling_repeats=2, live_episodes=400),
}


def synthetic_arrays(
    num_classes: int, frames_per_track: int = 16, tracks_per_class: int = 1, image_size: int = 64,
    seed: int = 0,
) -> TrackArrays:
    """A store of random images: `tracks_per_class` train/left tracks per class (plus one
    test track), angles spread over 180 degrees. Content does not matter for timing."""
    rng = np.random.default_rng(seed)
    t = num_classes * tracks_per_class + 1
    n = t * frames_per_track
    labels = np.append(np.repeat(np.arange(num_classes), tracks_per_class), 0).astype(np.int32)
    angles = np.tile(np.linspace(0.0, math.pi, frames_per_track, dtype=np.float32), t)
    return TrackArrays(
        class_names=[f"c{i}" for i in range(num_classes)],
        frame_track=np.repeat(np.arange(t, dtype=np.int32), frames_per_track),
        frame_angle=angles,
        track_label=labels,
        track_arm=np.array(["left"] * t),
        track_session=np.array(["day1"] * t),
        track_split=np.array(["train"] * (t - 1) + ["test"]),
        images=rng.integers(0, 256, size=(n, image_size, image_size, 3), dtype=np.uint8),
        source={"generator": "benchmarks.common.synthetic_arrays", "seed": seed},
    )


def synthetic_store(directory: Path, num_classes: int, **kwargs: int) -> Path:
    """Write (once) and return the path of a synthetic store with `num_classes` classes."""
    path = directory / f"synthetic_c{num_classes}_{'_'.join(map(str, kwargs.values()))}.h5"
    if not path.exists():
        write_store(path, synthetic_arrays(num_classes, **kwargs))
    return path


def best_seconds(fn: Callable[[], object], repeats: int, warmup: int = 1) -> list[float]:
    """Wall-clock seconds of `repeats` calls of `fn` after `warmup` untimed calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        began = time.perf_counter()
        fn()
        times.append(time.perf_counter() - began)
    return times


def load_average() -> list[float]:
    """The 1, 5 and 15 minute load averages."""
    return [round(x, 2) for x in os.getloadavg()]


@dataclass
class TrainSetup:
    """A network, environment, optimiser and randomness, ready for `train_iteration`."""

    config: TrainConfig
    env: RotationEnv
    net: DAORNetwork
    optimizer: torch.optim.Optimizer
    rng: RandomState


def train_setup(
    store: Path, batch: int, encoding: str = "dirichlet", device: str = "cpu", seed: int = 0
) -> TrainSetup:
    """The paper preset (SGD, batch `batch`, 5 moves) on `store`'s left training tracks."""
    config = preset("paper", batch_size=batch, encoding=encoding, device=device, seed=seed)
    env = RotationEnv(TrackStore(store, in_memory=True), "train", "left", device=device)
    rng = RandomState.from_seed(seed)
    net = build_network(config, env).to(device)
    return TrainSetup(config, env, net, build_optimizer(config, net), rng)


def full_step(s: TrainSetup, epsilon: float = 0.5) -> Callable[[], object]:
    """One iteration of Algorithm 1 (`train_iteration`)."""
    return lambda: train_iteration(s.net, s.env, s.optimizer, s.config, epsilon, s.rng)


def bare_cnn_step(s: TrainSetup) -> Callable[[], None]:
    """The CNN alone on the same shapes: per move, forward+backward of the cross-entropy,
    gradient clipping and the same optimiser step, then a no-grad forward (the look-ahead's
    image). Images are gathered once, beforehand."""
    b, device = s.config.batch_size, s.env.device
    frames = torch.randint(s.env.num_frames, (2, b), generator=torch.Generator().manual_seed(0))
    images, labels = s.env.observations[frames.to(device)], s.env.frame_label[frames[0].to(device)]
    trunk, params = s.net.trunk, s.net.visual_parameters()

    def run() -> None:
        for _ in range(s.config.horizon):
            trunk.train()
            _, logits = trunk(preprocess(images[0]))
            loss = F.cross_entropy(logits, labels)
            s.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, s.config.grad_clip)
            s.optimizer.step()
            with torch.no_grad():
                trunk.eval()
                trunk(preprocess(images[1]))
        synchronize(device)

    return run


def synchronize(device: torch.device | str) -> None:
    """Wait for queued GPU work (no-op on CPU)."""
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize()


def images_per_iteration(config: TrainConfig) -> int:
    """The image count of one iteration (see IMAGE_DEFINITION)."""
    return config.batch_size * config.horizon * 2


def peak_rss_mib() -> float:
    """This process's peak resident memory so far (VmHWM), MiB."""
    return _status_kib("VmHWM") / 1024.0


def rss_mib() -> float:
    """This process's current resident memory (VmRSS), MiB."""
    return _status_kib("VmRSS") / 1024.0


def _status_kib(field: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return float(line.split()[1])
    return float("nan")
