"""Every source of randomness in training, seeded from one number and checkpointed."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass

import torch

from daor.common.heap import return_freed_memory

#: Offsets from the run's seed of the generators each part of training draws from, so that
#: no two parts share a stream and each is fixed by the seed alone.
AUGMENT_SEED_OFFSET = 1_000_003
ALPHA_FIT_SEED_OFFSET = 2_000_003
HEAD_EPISODES_SEED_OFFSET = 3_000_017
HEAD_INIT_SEED_OFFSET = 4_000_037
FOLD_SEED_OFFSET = 5_000_011  # fold trunk f: this + f
JOINT_SEED_OFFSET = 6_000_011


@dataclass
class RandomState:
    """Every source of randomness in training: episodes, exploration, augmentation, dropout."""

    episodes: torch.Generator
    policy: torch.Generator
    augment: torch.Generator

    @classmethod
    def from_seed(cls, seed: int, seed_global: bool = True) -> RandomState:
        if seed_global:
            torch.manual_seed(seed)  # dropout draws from the global generators
        return cls(
            torch.Generator().manual_seed(seed * 2 + 1),
            torch.Generator().manual_seed(seed * 2 + 2),
            torch.Generator().manual_seed(seed + AUGMENT_SEED_OFFSET),
        )

    def state_dict(self) -> dict[str, torch.Tensor]:
        states = {
            "episodes": self.episodes.get_state(),
            "policy": self.policy.get_state(),
            "augment": self.augment.get_state(),
            "torch": torch.get_rng_state(),
        }
        if torch.cuda.is_available():
            states["cuda"] = torch.cuda.get_rng_state()
        return states

    def load_state_dict(self, states: dict[str, torch.Tensor]) -> None:
        self.episodes.set_state(states["episodes"])
        self.policy.set_state(states["policy"])
        self.augment.set_state(states["augment"])
        torch.set_rng_state(states["torch"])
        if "cuda" in states and torch.cuda.is_available():
            torch.cuda.set_rng_state(states["cuda"])


@contextlib.contextmanager
def process_state_kept(threads: int = 0) -> Iterator[None]:
    """Run training inside with `threads` torch threads (0: as set), and leave the caller's
    process as it was: its thread count and its global generators (CPU, and CUDA where it
    is), which a run seeds for dropout, and the memory the work freed given back to the
    operating system (`daor.common.heap`), also where the work fails."""
    before = torch.get_num_threads()
    devices = list(range(torch.cuda.device_count())) if torch.cuda.is_available() else []
    try:
        with torch.random.fork_rng(devices=devices):
            if threads:
                torch.set_num_threads(threads)
            try:
                yield
            finally:
                torch.set_num_threads(before)
    finally:
        return_freed_memory()
