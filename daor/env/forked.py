"""Environments made in a forked process (Gymnasium's `AsyncVectorEnv` with its default
fork context on Linux): torch's OpenMP thread pool does not survive `fork`, and a child
forked from a parent that had run a parallel torch operation hangs in its first one. An
environment's tensors are a batch of one, which threads do not speed up, so an environment
made in a forked child keeps torch to one thread there. In the parent and in spawned
children nothing changes."""

from __future__ import annotations

import os

import torch

_IMPORTED_IN = os.getpid()  # a forked child inherits this module already imported


def one_thread_if_forked() -> None:
    """torch to one thread, where this process is a fork of the one that imported daor."""
    if os.getpid() != _IMPORTED_IN and torch.get_num_threads() > 1:
        torch.set_num_threads(1)
