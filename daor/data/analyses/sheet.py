"""A contact sheet of an image store: a few tracks (rows) at evenly spaced angles (columns)."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from daor.common.atomic import atomic_path
from daor.common.errors import InputError
from daor.data.store.tracks import TrackStore, open_store


def pick_tracks(store: TrackStore, count: int, seed: int) -> np.ndarray:
    """`count` random tracks (by `seed`), of as many classes as possible, sorted by class."""
    a = store.arrays
    order = np.random.default_rng(seed).permutation(a.num_tracks)
    first = np.zeros(a.num_tracks, dtype=bool)
    first[order[np.unique(a.track_label[order], return_index=True)[1]]] = True
    chosen = np.concatenate([order[first[order]], order[~first[order]]])[:count]
    return chosen[np.lexsort((chosen, a.track_label[chosen]))]


def track_columns(store: TrackStore, track: int, count: int) -> np.ndarray:
    """Global frame indices of `count` frames evenly spaced along the track's rotation."""
    a = store.arrays
    frames = np.flatnonzero(a.frame_track == track)
    frames = frames[np.argsort(a.frame_angle[frames], kind="stable")]
    return frames[np.round(np.linspace(0, len(frames) - 1, count)).astype(np.int64)]


def make_sheet(store: str | os.PathLike[str] | TrackStore, out: str | os.PathLike[str],
               tracks: int = 6, frames: int = 8, seed: int = 0) -> Path:
    """Write the contact sheet PNG to `out` atomically; each cell names object and angle."""
    if tracks < 1 or frames < 1:
        raise InputError(f"`tracks` and `frames` must be at least 1, got {tracks} and {frames}")
    opened = not isinstance(store, TrackStore)
    store = open_store(store)
    try:
        if not store.is_image_store:
            raise InputError(f"{store.path}: a belief store holds no images to show")
        return _draw(store, Path(out), pick_tracks(store, tracks, seed), frames)
    finally:
        if opened:
            store.close()


def _draw(store: TrackStore, out: Path, rows: np.ndarray, cols: int) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    a = store.arrays
    fig, axes = plt.subplots(len(rows), cols, figsize=(1.25 * cols, 1.45 * len(rows)),
                             squeeze=False)
    for r, track in enumerate(rows):
        picked = track_columns(store, int(track), cols)
        images = store.images(picked)
        name = store.class_names[int(a.track_label[track])]
        for c in range(cols):
            ax = axes[r, c]
            ax.set_axis_off()
            ax.imshow(images[c], interpolation="nearest")
            ax.set_title(f"{name}\n{math.degrees(float(a.frame_angle[picked[c]])):.0f}°",
                         fontsize=6, pad=2)
        axes[r, 0].text(-0.08, 0.5, f"#{int(track)} {a.track_arm[track]}\n"
                        f"{a.track_session[track]} {a.track_split[track]}",
                        transform=axes[r, 0].transAxes, fontsize=6, ha="right", va="center")
    fig.tight_layout(pad=0.3)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)
    return out
