"""Starting or resuming work in a folder: one rule for `daor train` and `daor plan`.

A folder that holds a run (or a plan) is written to again only with `resume`, and only by
the options it was started with: its saved config must equal the given one, field by field.
`writing` checks this under the folder's writer lock (`daor.common.folder_lock`), before anything is
written, and leaves no temporary file of an interrupted write behind.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from daor.common.atomic import remove_stale_temporaries
from daor.common.errors import RunError
from daor.common.folder_lock import folder_lock


def first_difference(saved: Any, given: Any) -> str | None:
    """The first field of dataclass `given` whose value `saved` does not share (None: same)."""
    return next((f.name for f in dataclasses.fields(given)
                 if getattr(given, f.name) != getattr(saved, f.name)), None)


def check_same_options(folder: Path, saved: Any, given: Any, what: str) -> None:
    """RunError unless `given` (a dataclass config) equals `saved`, naming the first field
    that differs."""
    diff = first_difference(saved, given)
    if diff is not None:
        raise RunError(f"{folder}: holds a {what} of other options than those given ({diff})")


@contextlib.contextmanager
def writing(folder: Path, given: Any, resume: bool, held: Callable[[], list[str]],
            saved: Callable[[], Any | None], what: str, hint: str,
            lock: Path | None = None) -> Iterator[Any]:
    """Hold the writer lock of `lock` (default: `folder`) and yield the config to run in
    `folder`: `given`, or with `resume` the folder's `saved()` one (None where it has none).
    RunError where the saved config differs from `given`, or where the folder `held()` parts
    of a `what` and `resume` is not set (`hint` says what to do instead). Stale temporaries
    are removed once it is checked."""
    with folder_lock(folder if lock is None else lock):
        config = saved() if resume else None
        if config is not None:
            check_same_options(folder, config, given, what)
        elif parts := held():
            raise RunError(f"{folder}: already holds a {what} ({parts[0]}); {hint}")
        if folder.is_dir():
            remove_stale_temporaries(folder)
        yield given if config is None else config
