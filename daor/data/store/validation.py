"""Validation tracks: whole tracks held out of the training split, one arm at a time.

A model is selected and calibrated on tracks it never trained on, as it will be used on
test tracks: frames of a training track look too much like each other (same grasp, light and
scene) to say anything about a new track. Per object, `per_object` of its training tracks on
the arm are held out, drawn by the seed; an object with fewer training tracks than that
keeps at least one for training.
"""

from __future__ import annotations

import numpy as np

from daor.data.store.tracks import TrackArrays


def validation_tracks(arrays: TrackArrays, arm: str | None, per_object: int,
                      seed: int) -> np.ndarray:
    """Sorted ids of the held-out tracks (empty when `per_object` is 0)."""
    if per_object <= 0:
        return np.zeros(0, dtype=np.int64)
    rng = np.random.default_rng([seed, 7919])
    chosen = arrays.track_split == "train"
    if arm is not None:
        chosen &= arrays.track_arm == arm
    held = []
    for label in range(len(arrays.class_names)):
        tracks = np.flatnonzero(chosen & (arrays.track_label == label))
        take = min(per_object, len(tracks) - 1)
        if take > 0:
            held.extend(rng.permutation(tracks)[:take].tolist())
    return np.sort(np.asarray(held, dtype=np.int64))
