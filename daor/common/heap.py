"""Giving the operating system back the memory that a finished piece of work freed.

glibc keeps the freed part of its heap for reuse, and its mmap threshold grows (up to 32 MB)
as large blocks are freed, so that a run's arrays and tensors come to live on the heap: once
a model of a grid is done, the driver's resident memory stays where the model took it, and
grows with the grid (docs/performance.md). `malloc_trim(0)` returns the free pages to the
operating system. Where there is no glibc, nothing is done.
"""

from __future__ import annotations

import ctypes
import functools
import sys
from collections.abc import Callable


@functools.cache
def _malloc_trim() -> Callable[[int], int] | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL("libc.so.6").malloc_trim
    except (OSError, AttributeError):  # another C library (musl), or none by that name
        return None


def return_freed_memory() -> bool:
    """Return the heap's free pages to the operating system; whether it could."""
    trim = _malloc_trim()
    if trim is None:
        return False
    trim(0)
    return True
