"""Checks of the values that enter daor, one function per kind of value.

The CLI, the configs, the Gymnasium environments and the recogniser call these where a value
comes in, so a bad value is refused in one line (InputError, which the CLI shows with exit
code 2) before any work starts, and the same value gets the same message everywhere. Each
message names the parameter in backticks (the CLI shows it as its flag).
"""

from __future__ import annotations

import math
import numbers
import warnings
from collections.abc import Sequence
from typing import Any

from daor.common.errors import InputError


def check_count(value: Any, name: str, minimum: int = 0) -> int:
    """An integer of at least `minimum` (a bool is not a count)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or \
            not math.isfinite(value) or value != int(value):
        raise InputError(f"`{name}` must be a whole number, got {value!r}")
    if value < minimum:
        raise InputError(f"`{name}` must be at least {minimum}, got {int(value)}")
    return int(value)


def check_number(value: Any, name: str, minimum: float | None = None,
                 maximum: float | None = None) -> float:
    """A finite real number within [`minimum`, `maximum`] (either bound may be left out)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise InputError(f"`{name}` must be a finite number, got {value!r}")
    if minimum is not None and value < minimum:
        raise InputError(f"`{name}` must be at least {minimum:g}, got {value:g}")
    if maximum is not None and value > maximum:
        raise InputError(f"`{name}` must be at most {maximum:g}, got {value:g}")
    return float(value)


def check_angles(values: Sequence[Any], name: str) -> tuple[float, ...]:
    """A non-empty sequence of finite angles (radians)."""
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise InputError(f"`{name}` must be numbers, got {values!r}") from None
    if not out:
        raise InputError(f"`{name}` is empty")
    if not all(math.isfinite(v) for v in out):
        raise InputError(f"`{name}` must be finite, got {list(out)}")
    return out


def check_joint_range(values: Sequence[Any], name: str = "joint_range") -> tuple[float, float]:
    """(low, high), two finite angles (radians) with low < high."""
    out = check_angles(values, name)
    if len(out) != 2 or not out[0] < out[1]:
        raise InputError(f"`{name}` must be (low, high) with low < high, got {list(out)}")
    return out[0], out[1]


def check_device(device: Any, name: str = "device", available: bool = True) -> str:
    """`cpu`, `cuda` or `cuda:N`; with `available`, one this machine has."""
    text = str(device)
    kind, _, index = text.partition(":")
    if kind not in ("cpu", "cuda") or (index and not index.isdigit()) or (kind == "cpu" and index):
        raise InputError(f"unknown `{name}` {text!r} (cpu, cuda or cuda:N)")
    if kind == "cuda" and available:
        import torch

        if not torch.cuda.is_available():
            raise InputError(f"`{name}` {text}, but no CUDA device is available")
        if index and int(index) >= torch.cuda.device_count():
            raise InputError(f"`{name}` {text}, but there are {torch.cuda.device_count()} "
                             "CUDA devices")
    return text


def check_threads(value: Any, name: str = "threads") -> int:
    """A CPU thread count: 0 (torch's default) or more."""
    return check_count(value, name, minimum=0)


def renamed_argument(old_value: Any, old: str, new_value: Any, new: str) -> Any:
    """`new_value`, or `old_value` given under an argument's old name `old` (a FutureWarning
    saying to use `new`)."""
    if old_value is None:
        return new_value
    warnings.warn(f"{old} is deprecated, use {new}", FutureWarning, stacklevel=3)
    return old_value
