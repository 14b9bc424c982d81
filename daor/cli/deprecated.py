"""Old flag spellings that users may have in scripts: accepted, with one line saying the new."""

from __future__ import annotations

import argparse
import sys
from typing import Any


def deprecated_name(old: str, new: str) -> None:
    """The one-line notice for an old spelling that still works."""
    sys.stderr.write(f"daor: {old} is deprecated, use {new}\n")


class DeprecatedFlag(argparse.Action):
    """A flag under an old name: sets `dest` (to True where it takes no value, else to its
    value) and prints a one-line notice naming `new`, the spelling to use. Hidden from
    --help."""

    def __init__(self, option_strings: list[str], dest: str, new: str, **kwargs: Any) -> None:
        kwargs.setdefault("default", None)
        super().__init__(option_strings, dest, **kwargs)
        self.new = new

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        deprecated_name(str(option_string), self.new)
        setattr(namespace, self.dest, True if self.nargs == 0 else values)
