"""A folder seen read-only, as a run on a read-only share is: a read-only bind mount where
this process may mount (root, which writes through any mode), else the modes taken away."""

from __future__ import annotations

import contextlib
import os
import stat
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest


def _modes(root: Path, write: bool) -> None:
    for path in [root, *root.rglob("*")]:
        mode = path.stat().st_mode
        bits = stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH
        path.chmod(mode | stat.S_IWUSR if write else mode & ~bits)


@contextlib.contextmanager
def read_only(src: Path, mount_point: Path) -> Iterator[Path]:
    """`src` as a folder no one can write: `mount_point` (a read-only bind mount of it) as
    root, else `src` itself with its write bits cleared; skips where neither can be made."""
    if os.geteuid() != 0:
        _modes(src, write=False)
        try:
            yield src
        finally:
            _modes(src, write=True)
        return
    mount_point.mkdir()
    made = subprocess.run(["mount", "--bind", str(src), str(mount_point)], capture_output=True)
    if made.returncode != 0:
        pytest.skip("runs as root and cannot mount: no way to make a folder read-only")
    try:
        if subprocess.run(["mount", "-o", "remount,bind,ro", str(mount_point)],
                          capture_output=True).returncode != 0:
            pytest.skip("runs as root and cannot remount read-only")
        yield mount_point
    finally:
        subprocess.run(["umount", str(mount_point)], check=True)


def digests(root: Path) -> dict[str, bytes]:
    """Every file under `root` with its bytes: what a read-only command must leave as it is."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}
