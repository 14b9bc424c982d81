"""The exceptions daor raises on purpose.

`InputError` and its subclasses mean the user gave something daor cannot use: the CLI prints
their message as one line on stderr and exits with code 2. Anything else is a bug (exit 1).
"""


class DaorError(Exception):
    """Base class of daor's own errors."""


class InputError(DaorError):
    """Bad input: a missing or invalid file, an impossible option. The message names it."""


class StoreError(InputError):
    """A track store that is missing, unreadable, or fails validation."""


class RunError(InputError):
    """A run directory that is missing, incomplete, or of another format version."""
