"""The allowed actions: the no-revisit rule's fallback, its default tolerance, and picking
the best or a random action among those allowed.

Every policy, the training loops and the robot API choose actions through these functions,
so each rule has this one home. The no-revisit rule itself has two views, on recorded frames
(`daor.env.rotation.RotationEnv.unseen`) and on joint angles (`daor.env.actions.unseen_turns`);
both end in `or_all_where_none`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, TypeVar

if TYPE_CHECKING:  # torch is imported where a function needs it: the action set reads without
    import torch

Mask = TypeVar("Mask")  # a torch.Tensor or a numpy array of bools


def or_all_where_none(unseen: Mask) -> Mask:
    """The no-revisit rule's allowed actions (…, H), on torch tensors or numpy arrays: the
    unseen ones, or every action where none is unseen, so that an episode always has a move."""
    return unseen | ~unseen.any(-1)[..., None]


def default_revisit_tolerance(actions: Sequence[float]) -> float:
    """An angle within half the smallest turn of one already seen counts as a revisit."""
    return min(abs(float(a)) for a in actions) / 2


def best_allowed(scores: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
    """Arg-max of `scores` (…, H) over the allowed actions (ties: the lowest action id)."""
    return scores.masked_fill(~allowed, float("-inf")).argmax(dim=-1)


def random_allowed(allowed: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """(B,) one uniformly random allowed action per row of `allowed` (B, H), drawn on the CPU
    from `generator` (so the same on any device), returned on `allowed`'s device."""
    import torch

    pick = torch.multinomial(allowed.float().cpu(), 1, generator=generator).squeeze(1)
    return pick.to(allowed.device)
