"""Environment benchmarks: transitions per second of `RotationEnv` on the synthetic store, and
steps per second of the live, rendering environment `daor/LiveRotation-v0`.

Sections `env` and `live` of benchmarks/run.py.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from common import Sizes, best_seconds

from daor.data.store.tracks import TrackStore
from daor.env.rotation import RotationEnv

if TYPE_CHECKING:
    import gymnasium


# ---------------------------------------------------------------- the stored environment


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


# ---------------------------------------------------------------- the live environment


def _live_episodes(env: gymnasium.Env, episodes: int, seed: int) -> int:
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
    single = _single_steps_per_s(LiveRotationEnv(preset="small"), sizes.live_episodes)
    workers = max(1, os.cpu_count() or 1)
    vector = _vector_steps_per_s(lambda: gym.make(daor.LIVE_ENV_ID, preset="small"), workers,
                                 sizes.live_episodes * 5 // workers)
    return {"available": True, "steps_per_s": single, "episodes": sizes.live_episodes,
            "vector_processes": workers, "vector_steps_per_s": vector,
            "config": "small preset, 64x64, 5 moves an episode, random discrete turns"}


def _single_steps_per_s(env: gymnasium.Env, episodes: int) -> float:
    """Steps per second of `episodes` episodes in this process, after 2 untimed ones (which
    connect and load the meshes); closes `env`."""
    _live_episodes(env, 2, seed=10_000)  # connect, load meshes
    began = time.perf_counter()
    steps = _live_episodes(env, episodes, seed=0)
    single = steps / (time.perf_counter() - began)
    env.close()
    return single


def _vector_steps_per_s(make: Callable[[], gymnasium.Env], workers: int, rounds: int) -> float:
    """Steps per second of `rounds` random steps of Gymnasium's AsyncVectorEnv over `workers`
    processes of `make` (resetting each episode's end itself), after one untimed step."""
    import gymnasium as gym

    vec = gym.vector.AsyncVectorEnv([make for _ in range(workers)])
    vec.reset(seed=0)
    rng = np.random.default_rng(0)
    vec.step(rng.integers(10, size=workers))  # warm-up
    began = time.perf_counter()
    for _ in range(rounds):
        vec.step(rng.integers(10, size=workers))  # autoreset at the end of each episode
    vector = rounds * workers / (time.perf_counter() - began)
    vec.close()
    return vector
