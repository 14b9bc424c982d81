r"""The exceptions daor raises on purpose.

`InputError` and its subclasses mean the user gave something daor cannot use: the CLI prints
their message as one line on stderr and exits with code 2. Anything else is a bug (exit 1).

A message names a parameter of the library in backticks, e.g. ``\`train_every\` must be
1..360 degrees``; the CLI shows it as its flag (``--train-every``), see `as_flag_message`.
"""

import re

_PARAMETER = re.compile(r"`([a-z][a-z0-9_]*)`")


class DaorError(Exception):
    """Base class of daor's own errors."""


class InputError(DaorError, ValueError):
    """Bad input: a missing or invalid file, an impossible option. The message names it. A
    ValueError too, as Python's own bad arguments are, for callers of the API."""


class StoreError(InputError):
    """A track store that is missing, unreadable, or fails validation."""


class RunError(InputError):
    """A run directory that is missing, incomplete, or of another format version."""


def as_flag_message(message: str, flags: dict[str, str] | None = None) -> str:
    """A library message with each `parameter` in backticks written as its --flag: the
    parameter's name with dashes, or the flag `flags` names for it."""
    flags = flags or {}
    return _PARAMETER.sub(lambda m: flags.get(m[1], "--" + m[1].replace("_", "-")), message)
