"""The one check the tests use that two sets of named tensors (weights, a checkpoint's
state) are the same, bit for bit: the same names, and every tensor equal."""

from __future__ import annotations

from collections.abc import Mapping

import torch


def assert_same_tensors(a: Mapping[str, torch.Tensor], b: Mapping[str, torch.Tensor]) -> None:
    """`a` and `b` name the same tensors, each equal in shape, dtype and value."""
    assert a.keys() == b.keys(), f"names differ: {sorted(set(a) ^ set(b))}"
    for name in a:
        assert torch.equal(a[name], b[name]), f"{name} differs"


def same_tensors(a: Mapping[str, torch.Tensor], b: Mapping[str, torch.Tensor]) -> bool:
    """Whether `assert_same_tensors(a, b)` holds."""
    return a.keys() == b.keys() and all(torch.equal(a[name], b[name]) for name in a)
