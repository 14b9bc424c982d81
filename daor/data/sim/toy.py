"""A tiny synthetic track store, made in milliseconds, for tests and first steps.

Each object is a textured cylinder seen from the side: its texture (a few smooth colour blobs,
one per object) scrolls across the image as the gripper turns, so the view depends on the
angle. A second, shared texture is laid over half of each cylinder's surface so that some views
of different objects look alike, and active viewing helps.
"""

from __future__ import annotations

import numpy as np

from daor.common.vocabulary import ARMS
from daor.data.store.tracks import TrackArrays


def _texture(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """A smooth random RGB texture of the cylinder's unrolled surface, float in [0, 1]."""
    x = np.linspace(0.0, 2.0 * np.pi, width, endpoint=False)
    y = np.linspace(0.0, 1.0, height)
    tex = np.zeros((height, width, 3))
    for _ in range(4):
        cx, cy = rng.uniform(0, 2 * np.pi), rng.uniform(0.2, 0.8)
        colour = rng.uniform(0.1, 1.0, size=3)
        d2 = (np.angle(np.exp(1j * (x[None, :] - cx))) / 0.6) ** 2 + ((y[:, None] - cy) / 0.2) ** 2
        tex += np.exp(-d2)[..., None] * colour
    return np.clip(tex, 0.0, 1.0)


def make_toy(
    seed: int = 0,
    num_objects: int = 4,
    tracks_per_arm_split: int = 2,
    frames_per_track: int = 24,
    image_size: int = 64,
) -> TrackArrays:
    """Build the toy store's arrays: `num_objects` objects, both arms, both splits.

    Each (object, arm, split) gets `tracks_per_arm_split` tracks ('day1' then 'day2'), each a
    sweep of 180 degrees in `frames_per_track` frames with a random start angle and noise.
    """
    rng = np.random.default_rng(seed)
    size = image_size
    surface_w = 4 * size
    shared = _texture(rng, surface_w, size)
    textures = [_texture(rng, surface_w, size) for _ in range(num_objects)]
    half = (np.arange(surface_w) < surface_w // 2).astype(float)[None, :, None]
    textures = [half * t + (1 - half) * shared for t in textures]

    labels, arms, sessions, splits, frame_track, angles, images = [], [], [], [], [], [], []
    cols = np.arange(size)
    for obj in range(num_objects):
        for arm in ARMS:
            for split in ("train", "test"):
                for k in range(tracks_per_arm_split):
                    track = len(labels)
                    labels.append(obj)
                    arms.append(arm)
                    sessions.append("day1" if k % 2 == 0 else "day2")
                    splits.append(split)
                    start = rng.uniform(-np.pi, 0.0)
                    theta = start + np.linspace(0.0, np.pi, frames_per_track)
                    shift = (theta / (2 * np.pi) * surface_w).astype(int)
                    idx = (cols[None, :] + shift[:, None]) % surface_w  # (F, W) surface columns
                    view = textures[obj][:, idx].transpose(1, 0, 2, 3)  # (F, H, W, 3)
                    noise = rng.normal(0.0, 0.05, size=view.shape)
                    images.append(np.clip((view + noise) * 255, 0, 255).astype(np.uint8))
                    frame_track.append(np.full(frames_per_track, track, dtype=np.int32))
                    angles.append(theta.astype(np.float32))
    return TrackArrays(
        class_names=[f"toy{obj}" for obj in range(num_objects)],
        frame_track=np.concatenate(frame_track),
        frame_angle=np.concatenate(angles),
        track_label=np.array(labels, dtype=np.int32),
        track_arm=np.array(arms),
        track_session=np.array(sessions),
        track_split=np.array(splits),
        images=np.concatenate(images),
        source={
            "generator": "daor.data.sim.toy",
            "seed": seed,
            "num_objects": num_objects,
            "tracks_per_arm_split": tracks_per_arm_split,
            "frames_per_track": frames_per_track,
            "image_size": image_size,
        },
    )
