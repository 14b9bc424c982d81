"""Adam fused into one kernel (torch ≥ 2.4 fuses it on CPU as well as on CUDA)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch


def adam(params: Iterable[Any], lr: float, weight_decay: float = 0.0) -> torch.optim.Adam:
    """`torch.optim.Adam(params, lr)`, fused: the same update as the default
    implementation up to rounding, in fewer passes over the parameters. With `weight_decay`,
    AdamW's decoupled decay (Loshchilov & Hutter, ICLR 2019), also fused."""
    if weight_decay:
        return torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay, fused=True)
    return torch.optim.Adam(params, lr=lr, fused=True)
