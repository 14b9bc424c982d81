"""Data: the track store, what makes stores, and what reads them.

- the store: `store` (format, reading, atomic writing), `validation` (held-out tracks),
  `images` (images to the network's input size);
- the simulator: `sim` (presets, objects, tracks), `sim_scene` (the described scene),
  `meshes`, `quaternions`, `renderer`;
- importers: `coil100`, `germs` (shared), `germs_frames`, `germs_beliefs`, `toy`,
  `image_occluder` (COIL-100's occlusion protocol);
- analyses of a store, without a trained model: `summary` (Table 1), `informativeness` and
  `fusion_gain` (what views of a track can add, `daor data views`), `nearest_neighbour` (the
  thumbnail 1-NN they use), `sheet` (a contact sheet).
"""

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
