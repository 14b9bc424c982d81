"""Old flag spellings that users may have in scripts: accepted, with one line saying the new."""

from __future__ import annotations

import argparse
import sys
from typing import Any


class DeprecatedFlag(argparse.Action):
    """A store_true flag under an old name: sets `dest` and prints a one-line notice naming
    `new`, the spelling to use. Hidden from --help."""

    def __init__(self, option_strings: list[str], dest: str, new: str, **kwargs: Any) -> None:
        kwargs.setdefault("default", None)
        super().__init__(option_strings, dest, **kwargs)
        self.new = new

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        sys.stderr.write(f"daor: {option_string} is deprecated, use {self.new}\n")
        setattr(namespace, self.dest, True)
