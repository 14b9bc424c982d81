"""Data: the track store, its generators and importers."""

from daor.data.store import (
    ARMS,
    FORMAT,
    SPLITS,
    VERSION,
    TrackArrays,
    TrackStore,
    open_store,
    validate_arrays,
    write_store,
)

__all__ = [
    "ARMS",
    "FORMAT",
    "SPLITS",
    "VERSION",
    "TrackArrays",
    "TrackStore",
    "open_store",
    "validate_arrays",
    "write_store",
]
