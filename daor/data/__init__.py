"""Data: the track store, what makes stores, and what reads them, in four rooms.

- `daor.data.store`: the store's file, fingerprint and summary, images as the network sees
  them, validation tracks and folds;
- `daor.data.importers`: COIL-100, GERMS (frames or beliefs), image folders, ROS bags;
- `daor.data.sim`: the GERMS-like simulator, and the toy store of the tests;
- `daor.data.analyses`: what a store's views say without a trained model (`daor data views`,
  the contact sheet).
"""

from daor.data.store.tracks import (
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
