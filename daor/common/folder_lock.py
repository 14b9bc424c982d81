"""One writer per folder: an exclusive lock held for the life of a command that writes there.

`daor train`, `daor plan`, `daor evaluate` (where it writes) and `daor reproduce` hold the
lock of the run or experiment folder they write into. A second writer is refused at once,
in one line naming the folder. The lock is an advisory `flock` on the folder itself (no lock
file is written), which the operating system releases when its process ends, even by
kill -9: nothing a killed process leaves behind blocks the next `--resume`.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

from daor.common.errors import RunError

try:  # POSIX; elsewhere the folders are not locked
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

_held: dict[Path, int] = {}  # folder → descriptor, for the locks this process holds


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike[str]) -> Iterator[Path]:
    """Hold `folder`'s writer lock (creating the folder) for the `with` block.

    Re-entrant within one process: a function that locks a folder its caller holds goes on.
    A folder this call created, and that is still empty when the block fails, is removed: a
    failed command leaves behind only what it wrote.
    """
    path = Path(folder).resolve()
    if path in _held or fcntl is None:
        yield path
        return
    created = not path.exists()
    path.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise RunError(f"{folder}: another daor command is writing here; wait for it to "
                       "finish") from None
    _held[path] = fd
    try:
        yield path
    except BaseException:
        if created and not any(path.iterdir()):
            path.rmdir()
        raise
    finally:
        del _held[path]
        os.close(fd)  # releases the lock
