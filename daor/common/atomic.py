"""Atomic file writes: a reader sees the old file, or the complete new one, never a part."""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from daor.common.errors import InputError

#: The errors of a disk that has no room left (full, or over its quota).
NO_SPACE = (errno.ENOSPC, errno.EDQUOT)
#: The errors of a folder this process may not write: a read-only mount, or modes that say no.
READ_ONLY = (errno.EROFS, errno.EACCES, errno.EPERM)


def is_read_only(err: OSError) -> bool:
    """Whether `err` says the place cannot be written (rather than that something broke)."""
    return isinstance(err, PermissionError) or err.errno in READ_ONLY


def can_write(folder: str | os.PathLike[str]) -> bool:
    """Whether a file can be made in `folder` (the nearest existing folder above it where it
    does not exist yet). Tried, not read from the modes: root writes where the modes say no,
    and no one writes on a read-only mount."""
    place = Path(folder).absolute()
    while not place.exists():
        place = place.parent
    try:
        fd, name = tempfile.mkstemp(prefix=".daor-probe.", suffix=".tmp", dir=place)
    except OSError as err:
        if is_read_only(err):
            return False
        raise
    os.close(fd)
    os.unlink(name)
    return True


def check_can_write(folder: str | os.PathLike[str], why: str) -> None:
    """InputError naming `folder` where it cannot be written: for a command whose work is
    to write there (`why`), said before it starts."""
    if not can_write(folder):
        raise InputError(f"{folder}: cannot be written (read-only); {why}")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success rename it onto `path`, else delete it.

    The temporary name starts with a dot and ends in ``.tmp``, so it never looks like the
    finished file. The rename is atomic on POSIX and Windows file systems.
    """
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; the finished file gets the usual mode
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, final)
    except OSError as err:
        if err.errno in NO_SPACE:  # name the file meant, not the temporary
            raise OSError(err.errno, err.strerror, str(final)) from err
        raise
    finally:
        tmp.unlink(missing_ok=True)


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> None:
    """Write `data` to `path` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write `text` (UTF-8) to `path` atomically."""
    write_bytes_atomic(path, text.encode("utf-8"))


def remove_stale_temporaries(folder: str | os.PathLike[str]) -> None:
    """Delete the hidden temporaries that writers killed mid-write (kill -9) left in `folder`.

    Only for folders with one writer at a time, such as a run directory: a temporary of a
    live writer there would be deleted too.
    """
    for stale in Path(folder).glob(".*.tmp"):
        stale.unlink(missing_ok=True)


def check_space(path: str | os.PathLike[str], nbytes: int) -> None:
    """InputError unless the disk that `path` goes on has room for `nbytes` (and 1% and
    1 MiB to spare): a write that would fill it is refused before anything is written, for
    writers (HDF5) that fail badly when the disk fills under them."""
    folder = Path(path).absolute().parent
    while not folder.exists():
        folder = folder.parent
    free = shutil.disk_usage(folder).free
    if free < nbytes * 1.01 + 2**20:
        raise InputError(f"{path}: no room on its disk (it needs about {_mib(nbytes)}, "
                         f"{_mib(free)} free)")


def no_space_left(err: BaseException) -> OSError | None:
    """The OSError of a full disk behind `err` (itself, or what it was raised from or while
    handling), or None."""
    seen: set[int] = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        if isinstance(err, OSError) and err.errno in NO_SPACE:
            return err
        err = err.__cause__ or err.__context__
    return None


def _mib(nbytes: int) -> str:
    return f"{nbytes / 2**20:,.1f} MiB"
