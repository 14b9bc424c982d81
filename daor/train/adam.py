"""Adam, fused into one kernel where the installed torch has that for the device."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch


def fused_adam_available() -> bool:
    """torch ≥ 2.4 fuses Adam on CPU too; older versions only on CUDA."""
    major, minor = (int(x) for x in torch.__version__.split(".")[:2])
    return (major, minor) >= (2, 4)


def adam(params: Iterable[Any], lr: float) -> torch.optim.Adam:
    """`torch.optim.Adam(params, lr)`, fused where it can be."""
    return torch.optim.Adam(params, lr=lr, fused=fused_adam_available() or None)
