"""What a store holds, in the shape of the paper's Table 1 (tracks, frames per track)."""

from __future__ import annotations

from typing import Any

import numpy as np

from daor.common.vocabulary import ARMS, SPLITS
from daor.data.store.tracks import TrackStore


def _mean_std(values: np.ndarray) -> dict[str, float]:
    if values.size == 0:
        return {"mean": 0.0, "std": 0.0}
    return {"mean": float(values.mean()), "std": float(values.std())}


def summarize(store: TrackStore) -> dict[str, Any]:
    """A JSON-ready summary: counts per split and arm, per session, and overall."""
    a = store.arrays
    per_track = np.bincount(a.frame_track, minlength=a.num_tracks)
    groups = []
    for split in SPLITS:
        for arm in ARMS:
            sel = (a.track_split == split) & (a.track_arm == arm)
            groups.append(
                {
                    "split": split,
                    "arm": arm,
                    "tracks": int(sel.sum()),
                    "frames": int(per_track[sel].sum()),
                    "frames_per_track": _mean_std(per_track[sel]),
                }
            )
    sessions = []
    for session in sorted(set(a.track_session.tolist())):
        sel = a.track_session == session
        sessions.append(
            {
                "session": session,
                "tracks": int(sel.sum()),
                "frames": int(per_track[sel].sum()),
                "frames_per_track": _mean_std(per_track[sel]),
            }
        )
    return {
        "path": str(store.path),
        "classes": store.num_classes,
        "class_names": list(store.class_names),
        "frames": a.num_frames,
        "tracks": a.num_tracks,
        "image_shape": list(store.image_shape) if store.is_image_store else None,
        "belief_dim": None if store.is_image_store else int(a.beliefs.shape[1]),
        "splits": {
            s: {arm: g["tracks"] for g in groups if g["split"] == s for arm in [g["arm"]]}
            for s in SPLITS
        },
        "frames_per_track": _mean_std(per_track),
        "groups": groups,
        "sessions": sessions,
        "angle_range_deg": [
            float(np.degrees(a.frame_angle.min())),
            float(np.degrees(a.frame_angle.max())),
        ],
        "source": a.source,
    }


def format_summary(summary: dict[str, Any]) -> str:
    """The summary as a plain-text table for the terminal."""
    shape = summary["image_shape"]
    kind = (
        f"images {shape[0]}x{shape[1]}x{shape[2]}"
        if shape
        else f"beliefs ({summary['belief_dim']})"
    )
    lines = [
        f"{summary['path']}: {summary['classes']} classes, {summary['tracks']} tracks, "
        f"{summary['frames']} frames, {kind}",
        "",
        f"{'split':<6} {'arm':<6} {'tracks':>7} {'frames/track':>16} {'frames':>9}",
    ]
    for g in summary["groups"]:
        fpt = g["frames_per_track"]
        lines.append(
            f"{g['split']:<6} {g['arm']:<6} {g['tracks']:>7} "
            f"{fpt['mean']:>9.1f} ± {fpt['std']:<5.1f} {g['frames']:>9}"
        )
    lines += ["", f"{'session':<13} {'tracks':>7} {'frames/track':>16} {'frames':>9}"]
    for s in summary["sessions"]:
        fpt = s["frames_per_track"]
        lines.append(
            f"{s['session']:<13} {s['tracks']:>7} {fpt['mean']:>9.1f} ± {fpt['std']:<5.1f} "
            f"{s['frames']:>9}"
        )
    fpt = summary["frames_per_track"]
    lo, hi = summary["angle_range_deg"]
    lines += [
        "",
        f"frames per track {fpt['mean']:.1f} ± {fpt['std']:.1f}; angles {lo:.1f}° to {hi:.1f}°",
    ]
    return "\n".join(lines)
