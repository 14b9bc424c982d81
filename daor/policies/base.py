"""What a policy sees, and the policy interface.

Policies act on batches: every tensor has the episodes along its first dimension.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import torch


@dataclass
class Situation:
    """Everything a policy may use to pick the next action of each episode."""

    t: int  # actions taken so far
    q: torch.Tensor  # (B, H) learned action values Q(s_t, ·)
    allowed: torch.Tensor  # (B, H) bool: actions allowed by the no-revisit rule (or all)
    label_log_posterior: torch.Tensor  # (B, C) log P(O | observations so far)
    current: torch.Tensor  # (B,) current local frame
    candidates: torch.Tensor  # (B, H) local frame each action leads to
    labels: torch.Tensor  # (B,) true labels: only the oracle may look
    generator: torch.Generator


class Policy(Protocol):
    """Maps a situation to one action per episode, always among `allowed`."""

    name: str

    def act(self, s: Situation) -> torch.Tensor: ...


def best_allowed(scores: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
    """Arg-max of `scores` over the allowed actions (ties: the lowest action id)."""
    return scores.masked_fill(~allowed, -torch.inf).argmax(dim=-1)
