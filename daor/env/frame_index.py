"""Where store frames sit in a list of them: the one inverse of a frame index.

An environment, a table of out-of-fold scores and the kept trunk outputs each hold some store
frames, in an order of their own (`global_frame`); `positions` finds given frames among them.
"""

from __future__ import annotations

import torch


def positions(held: torch.Tensor, wanted: torch.Tensor) -> torch.Tensor:
    """The position in `held` (distinct store frame indices) of each store frame of
    `wanted`, −1 where `held` has none; on `held`'s device."""
    if held.numel() == 0:
        return torch.full(wanted.shape, -1, dtype=torch.long, device=held.device)
    wanted = wanted.to(held.device)
    size = int(held.max()) + 1 if wanted.numel() == 0 else int(max(held.max(), wanted.max())) + 1
    inverse = torch.full((size,), -1, dtype=torch.long, device=held.device)
    inverse[held] = torch.arange(held.shape[0], device=held.device)
    return inverse[wanted]
