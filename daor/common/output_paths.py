"""Output paths, checked before any work starts: a command that would fail to write its
result finds out before it spends minutes computing it, and says why in one line.

A file is wanted where a command writes one (a store, a sheet), a folder where it writes
several (a run, an experiment). Either is refused where the path is of the other kind, where
a parent of it is a file, or where the nearest existing folder above it cannot be written.
"""

from __future__ import annotations

import os
from pathlib import Path

from daor.common.errors import InputError


def _refuse(path: Path, name: str | None, problem: str) -> InputError:
    """The error naming the parameter `name` (None: a positional argument) and `path`."""
    return InputError(f"{'' if name is None else f'`{name}` '}{path}: {problem}")


def _check_parents(path: Path, name: str | None) -> None:
    for parent in path.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise _refuse(path, name, f"lies under {parent}, which is a file")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise _refuse(path, name, f"no permission to write in {parent}")
            return


def check_output_file(path: str | os.PathLike[str], name: str | None = None) -> Path:
    """`path` as a Path, where a file can be written (replacing a file already there)."""
    path = Path(path)
    if path.is_dir():
        raise _refuse(path, name, "is a folder; a file is wanted")
    if path.exists() and not os.access(path, os.W_OK):
        raise _refuse(path, name, "no permission to write it")
    _check_parents(path, name)
    return path


def check_output_folder(path: str | os.PathLike[str], name: str | None = "out") -> Path:
    """`path` as a Path, where a folder is or can be made and written in."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise _refuse(path, name, "is a file; a folder is wanted")
    if path.is_dir() and not os.access(path, os.W_OK | os.X_OK):
        raise _refuse(path, name, "no permission to write in it")
    _check_parents(path, name)
    return path
