"""Adam fused into one kernel (torch ≥ 2.4 fuses it on CPU as well as on CUDA)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch


def adam(params: Iterable[Any], lr: float) -> torch.optim.Adam:
    """`torch.optim.Adam(params, lr)`, fused: the same update as the default
    implementation up to rounding, in fewer passes over the parameters."""
    return torch.optim.Adam(params, lr=lr, fused=True)
