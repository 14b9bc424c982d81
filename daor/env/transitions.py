"""Where each action leads: the table next_frame[frame, action], computed once per store.

From a frame of track T at angle θ, offset δ leads to the frame of T whose angle is nearest
to clip(θ + δ, min angle of T, max angle of T); ties go to the lower frame index; there is
no wrap-around. Computing the whole table up front makes a step of the environment one
gather, whatever the batch size.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def transition_table(
    frame_track: np.ndarray, frame_angle: np.ndarray, offsets: Sequence[float]
) -> np.ndarray:
    """Return next_frame (N, H) int64: the frame reached from each frame by each offset.

    Frames may be stored in any order and tracks need not be contiguous. Works in float64.
    """
    track = np.asarray(frame_track, dtype=np.int64)
    angle = np.asarray(frame_angle, dtype=np.float64)
    delta = np.asarray(offsets, dtype=np.float64).reshape(-1)
    n = track.shape[0]
    order = np.lexsort((angle, track))  # each track becomes a run sorted by angle
    s_track, s_angle = track[order], angle[order]
    first = np.searchsorted(s_track, track, side="left")[:, None]  # (N, 1) run bounds
    last = np.searchsorted(s_track, track, side="right")[:, None] - 1
    target = np.clip(angle[:, None] + delta[None, :], s_angle[first], s_angle[last])  # (N, H)
    # One searchsorted over all runs: shift each track's angles into a band of its own. The
    # float shift may misplace the insertion point by one, so four neighbours are compared.
    band = float(np.ptp(s_angle)) + 1.0
    key = (s_track - s_track[0]) * band + (s_angle - s_angle.min())
    pos = np.searchsorted(key, (track[:, None] - s_track[0]) * band + (target - s_angle.min()))
    cand = np.clip(pos[..., None] + np.arange(-2, 2), first[..., None], last[..., None])
    dist = np.abs(s_angle[cand] - target[..., None])  # (N, H, 4)
    frame = order[cand]
    # Nearest wins; among equally near candidates the lowest frame index wins.
    score = np.where(dist == dist.min(axis=-1, keepdims=True), frame, n)
    return score.min(axis=-1)


def frames_of_tracks(frame_track: np.ndarray, tracks: np.ndarray) -> np.ndarray:
    """Global indices of the frames belonging to any of `tracks`, ascending."""
    return np.flatnonzero(np.isin(frame_track, tracks))
