"""Occluders painted on recorded images: the image-plane twin of the simulator's occluder.

A turntable recording such as COIL-100 has nothing in any frame that hides the object, so one
view is nearly always enough and choosing the next view cannot matter (docs/datasets.md). This
paints, in a chosen fraction of frames, a flat grey disc at a random place over the image
centre, drawn afresh for every frame as `TrackScene.occluders` does in the simulator: a frame
may hide what the next one shows. One seed fixes every disc.
"""

from __future__ import annotations

import numpy as np

from daor.common.errors import InputError

DISC_RADIUS = 0.3
"""The disc's default radius, a fraction of the image side."""
DISC_SPREAD = 0.25
"""The disc's centre lies within this fraction of the image side of the image centre."""
DISC_SHADE = (0.25, 0.75)
"""Range of the disc's grey level (fraction of white), drawn per frame."""


def check_discs(chance: float, radius: float) -> None:
    """InputError unless `chance` is a probability and `radius` a fraction of the side."""
    if not 0.0 <= chance <= 1.0:
        raise InputError(f"`occlusion` must be a chance in [0, 1], got {chance}")
    if not 0.0 < radius <= 1.0:
        raise InputError(f"`occluder_radius` must be in (0, 1] of the image side, got {radius}")


def draw_discs(frames: int, chance: float, radius: float, seed: int) -> np.ndarray:
    """(frames, 5): per frame, whether it has a disc (0/1), its centre (y, x) and radius as
    fractions of the image side, and its grey level."""
    check_discs(chance, radius)
    rng = np.random.default_rng([seed, 2])
    present = rng.random(frames) < chance
    centre = 0.5 + rng.uniform(-DISC_SPREAD, DISC_SPREAD, (2, frames))
    shade = rng.uniform(*DISC_SHADE, frames)
    return np.stack([present, centre[0], centre[1], np.full(frames, radius), shade], axis=1)


def paint_discs(images: np.ndarray, discs: np.ndarray) -> np.ndarray:
    """A copy of (N, H, W, 3) uint8 `images` with each frame's disc painted on it."""
    n, h, w, _ = images.shape
    if len(discs) != n:
        raise ValueError(f"{len(discs)} discs for {n} images")
    present, cy, cx, radius, shade = (discs[:, i] for i in range(5))
    yy = (np.arange(h) + 0.5) / h
    xx = (np.arange(w) + 0.5) / w
    inside = ((yy[None, :, None] - cy[:, None, None]) ** 2
              + (xx[None, None, :] - cx[:, None, None]) ** 2) < radius[:, None, None] ** 2
    inside &= present.astype(bool)[:, None, None]
    grey = np.round(255 * shade).astype(np.uint8)
    out = images.copy()
    out[inside] = np.broadcast_to(grey[:, None, None, None], (n, h, w, 3))[inside]
    return out
