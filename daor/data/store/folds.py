"""Folds of the training frames, for beliefs from trunks that never saw them (out-of-fold).

A trunk's beliefs on its own training tracks are nearly always right, unlike its beliefs on
a new track; whatever learns from beliefs (action values, a tree search) should see the
second kind. So the training frames of an arm are dealt into K folds, and the trunk trained
on the other K − 1 folds scores each fold (`daor/train/out_of_fold.py`).

Per object: where it has at least K training tracks, whole tracks are dealt round-robin into
the folds in an order drawn by the seed, so a fold's beliefs come from tracks (grasp, light,
scene) the trunk never saw. Where it has fewer (one turntable track, typically), each of its
tracks is cut into K arcs of the turn instead: the frames sorted by angle, arc j holding the
j-th K-th of them. The frames next to an arc's ends are near copies of frames the trunk saw,
so arcs give held-out beliefs that are somewhat easier than those of new tracks.
"""

from __future__ import annotations

import numpy as np

from daor.common.errors import InputError
from daor.data.store.tracks import TrackArrays

#: Marks a frame that is in no fold (another split or arm, or a left-out track).
NO_FOLD = -1


def frame_folds(arrays: TrackArrays, arm: str | None, folds: int, seed: int,
                exclude_tracks: np.ndarray | None = None) -> np.ndarray:
    """(frames,) the fold 0 … `folds` − 1 of each training frame of `arm`, `NO_FOLD`
    elsewhere (other splits and arms, and `exclude_tracks`)."""
    if folds < 2:
        raise InputError(f"out-of-fold beliefs need at least 2 folds, got {folds}")
    rng = np.random.default_rng([seed, 104729])
    chosen = arrays.track_split == "train"
    if arm is not None:
        chosen &= arrays.track_arm == arm
    if exclude_tracks is not None:
        chosen[np.asarray(exclude_tracks, dtype=np.int64)] = False
    out = np.full(arrays.num_frames, NO_FOLD, dtype=np.int64)
    for label in range(len(arrays.class_names)):
        tracks = np.flatnonzero(chosen & (arrays.track_label == label))
        if tracks.size >= folds:
            for i, track in enumerate(rng.permutation(tracks)):
                out[arrays.frame_track == track] = i % folds
        else:
            for track in tracks:
                frames, arc = _arcs(arrays, track, folds)
                out[frames] = arc
    return out


def _arcs(arrays: TrackArrays, track: int, folds: int) -> tuple[np.ndarray, np.ndarray]:
    """(frames of `track`, the arc of each): the track's frames in angle order cut into
    `folds` runs of (nearly) equal length."""
    frames = np.flatnonzero(arrays.frame_track == track)
    by_angle = frames[np.argsort(arrays.frame_angle[frames], kind="stable")]
    return by_angle, np.arange(by_angle.size) * folds // by_angle.size


def fold_kinds(arrays: TrackArrays, fold: np.ndarray, folds: int) -> dict[str, int]:
    """How many objects were split by tracks and how many by arcs (for the run's summary)."""
    kinds = {"objects_by_tracks": 0, "objects_by_arcs": 0}
    in_fold = fold != NO_FOLD
    for label in range(len(arrays.class_names)):
        tracks = np.unique(arrays.frame_track[in_fold & (
            arrays.track_label[arrays.frame_track] == label)])
        if tracks.size:
            kinds["objects_by_tracks" if tracks.size >= folds else "objects_by_arcs"] += 1
    return kinds
