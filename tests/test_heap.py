"""Freed memory goes back to the operating system after each model of a grid."""

from __future__ import annotations

import sys
from types import SimpleNamespace

import numpy as np
import pytest

from daor.common.heap import return_freed_memory


def rss_mb() -> float:
    status = open("/proc/self/status").read()  # noqa: SIM115 (read whole)
    return int(status.split("VmRSS:")[1].split()[0]) / 1024


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim")
def test_freed_heap_blocks_are_returned() -> None:
    """3,000 blocks of 64 KB (below glibc's mmap threshold: on the heap) freed under one kept
    block stay resident until `return_freed_memory` gives them back."""
    blocks = [np.ones(8192) for _ in range(3000)]
    kept = np.ones(8192)  # allocated last: the top of the heap stays in use
    del blocks
    held = rss_mb()
    if not return_freed_memory():
        pytest.skip("no glibc here")
    assert held - rss_mb() > 100, "the freed blocks stayed resident"
    assert kept.sum() == 8192


def test_the_grid_returns_freed_memory_after_each_model_and_trunk_even_when_one_fails(
        monkeypatch) -> None:
    import daor.experiments.grid as grid
    import daor.train.random_state as random_state

    calls = []
    monkeypatch.setattr(random_state, "return_freed_memory", lambda: calls.append(1) or True)
    monkeypatch.setattr(grid, "_run_one", lambda spec, progress: {"name": "DN-left-s0"})
    spec = SimpleNamespace(threads=0)
    assert grid.run_one(spec) == {"name": "DN-left-s0"} and calls == [1]

    def fails(spec: object, progress: object) -> None:
        raise RuntimeError("a model that fails")

    monkeypatch.setattr(grid, "_run_one", fails)
    with pytest.raises(RuntimeError, match="a model that fails"):
        grid.run_one(spec)
    assert calls == [1, 1]
    monkeypatch.setattr(grid, "trunk_finished", lambda spec: False)
    monkeypatch.setattr(grid, "_run_trunk", lambda spec, progress: "trunk")
    assert grid.run_trunk(spec) == "trunk" and calls == [1, 1, 1]
