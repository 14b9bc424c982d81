"""A store's fingerprint: what a run records of the store it was trained on, so that a
command reading the run refuses another store in one line that names what differs.

It holds the class names, the shape of an observation, the numbers of frames and tracks,
and a SHA-256 digest of the store's layout (every frame's track and angle, every track's
label, arm, session and split) and of the observations of 64 frames spread over the store.
The digest costs a fraction of a second on any store, and a store regenerated with other
classes, sizes, tracks, angles or pixels gets another one.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

import numpy as np

from daor.data.store.tracks import TrackStore

SAMPLED_FRAMES = 64


def store_fingerprint(store: TrackStore) -> dict[str, Any]:
    """The fingerprint of `store` (JSON-ready)."""
    a = store.arrays
    digest = hashlib.sha256()
    for array in (a.frame_track, a.frame_angle, a.track_label):
        digest.update(np.ascontiguousarray(array).tobytes())
    for strings in (a.track_arm, a.track_session, a.track_split, a.class_names):
        digest.update(json.dumps([str(x) for x in strings]).encode())
    sampled = np.unique(np.linspace(0, a.num_frames - 1, SAMPLED_FRAMES).round().astype(np.int64))
    observations = store.observations(sampled)
    digest.update(np.ascontiguousarray(observations).tobytes())
    return {"classes": list(a.class_names), "observation_shape": list(observations.shape[1:]),
            "frames": a.num_frames, "tracks": a.num_tracks, "digest": digest.hexdigest()}


def fingerprint_difference(recorded: dict[str, Any], store: TrackStore) -> str | None:
    """What differs between `store` and the `recorded` fingerprint (None: nothing). A record
    may hold only some of the keys (classes and shape); only those are compared."""
    now = store_fingerprint(store)
    if "classes" in recorded and recorded["classes"] != now["classes"]:
        return (f"its {len(now['classes'])} classes are not the run's {len(recorded['classes'])}"
                if len(now["classes"]) != len(recorded["classes"])
                else "its class names are not the run's")
    for key, what in (("observation_shape", "observations of shape"), ("frames", "frames"),
                      ("tracks", "tracks")):
        if key in recorded and list(np.atleast_1d(recorded[key])) != list(np.atleast_1d(now[key])):
            return f"{what} {now[key]}, the run's store had {recorded[key]}"
    if "digest" in recorded and recorded["digest"] != now["digest"]:
        return "its content is not that of the run's store (another digest)"
    return None
