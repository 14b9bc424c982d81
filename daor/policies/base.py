"""What a policy sees, and the policy interface.

Policies act on batches: every tensor has the episodes along its first dimension.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import torch

from daor.common.errors import InputError


class LookAhead:
    """The label posterior one step ahead, after each action: (B, H, C) log P(O | views so
    far and the view the action leads to). Computed on first use, then kept, so that only
    the policies that ask for it pay for it."""

    def __init__(self, compute: Callable[[], torch.Tensor]) -> None:
        self._compute = compute
        self._value: torch.Tensor | None = None

    def __call__(self) -> torch.Tensor:
        if self._value is None:
            self._value = self._compute()
        return self._value


@dataclass(kw_only=True)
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
    #: offered where the next views are known (recorded tracks), None where they are not
    look_ahead: LookAhead | None = field(default=None, repr=False)

    def ahead(self) -> torch.Tensor:
        """(B, H, C) the label log posterior after each action; InputError where the
        evaluation cannot offer it (the live simulator renders only the view turned to)."""
        if self.look_ahead is None:
            raise InputError("this policy looks one step ahead, which needs recorded tracks")
        return self.look_ahead()


class Policy(Protocol):
    """Maps a situation to one action per episode, always among `allowed`."""

    name: str

    def act(self, s: Situation) -> torch.Tensor: ...


