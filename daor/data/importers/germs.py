"""What the two GERMS importers share (Malmir et al., BMVC 2015): servo units to radians,
and what to do with frames of one track at the same joint position.

The importers: `daor/data/importers/germs_frames.py` (extracted frames in a folder) and
`daor/data/importers/germs_beliefs.py` (the authors' per-frame belief pickles); layouts in
docs/datasets.md. Joint positions are servo units, `units_per_turn` (4096) to a turn: 512
units = pi/4 rad. Frames of one track at the same position: ``duplicates="first"`` keeps the
first of them (in file order) and reports how many were dropped; ``duplicates="error"``
names the track.
"""


from __future__ import annotations

import math
import warnings
from collections.abc import Callable

import numpy as np

from daor.common.errors import InputError

UNITS_PER_TURN = 4096
DUPLICATE_POLICIES = ("first", "error")

Warn = Callable[[str], None]


def warn_default(message: str) -> None:
    """How an importer reports what it dropped, where the caller gives no `warn`."""
    warnings.warn(message, stacklevel=3)


def units_to_radians(
    units: np.ndarray | float, units_per_turn: float = UNITS_PER_TURN
) -> np.ndarray:
    """Servo units to radians: `units_per_turn` units make 2*pi (4096: 512 units = pi/4)."""
    return np.asarray(units, dtype=np.float64) * (2.0 * math.pi / units_per_turn)


def check_common(units_per_turn: float, duplicates: str) -> None:
    """InputError for a units-per-turn or duplicates policy an importer cannot use."""
    if not (math.isfinite(units_per_turn) and units_per_turn > 0):
        raise InputError(f"`units_per_turn` must be a positive number, got {units_per_turn}")
    if duplicates not in DUPLICATE_POLICIES:
        raise InputError(
            f"--duplicates must be one of {list(DUPLICATE_POLICIES)}, got {duplicates!r}"
        )


def first_at_each_angle(
    frame_track: np.ndarray, angle: np.ndarray, policy: str, track_name: Callable[[int], str]
) -> np.ndarray:
    """Mask of the frames to keep: the first frame of each (track, angle) pair.

    With policy "error", any repeated pair raises InputError naming the track instead.
    """
    pairs = np.column_stack([frame_track.astype(np.float64), angle.astype(np.float64)])
    _, first, counts = np.unique(pairs, axis=0, return_index=True, return_counts=True)
    if policy == "error" and (counts > 1).any():
        dup = int(first[np.flatnonzero(counts > 1)[0]])
        raise InputError(
            f"track {track_name(int(frame_track[dup]))}: two frames at joint position "
            f"{float(angle[dup]):.6g} rad (use --duplicates first to keep the first of them)"
        )
    keep = np.zeros(len(frame_track), dtype=bool)
    keep[first] = True
    return keep
