"""The simulator's parameters (`SimConfig`), its presets (`tiny`, `small`, `paper`) and
their checks: what `daor data sim --preset` and its flags set. The simulator itself is
`daor/data/sim/simulate.py`."""


from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from daor.common.errors import InputError
from daor.data.sim.meshes import mesh_names
from daor.data.sim.scene import (
    MARK_COLOURS,
    MARK_SPOTS,
    Camera,
)


@dataclass(frozen=True)
class SimConfig:
    """Every parameter of the simulator; the presets are instances of it."""

    num_objects: int = 20
    num_families: int = 5  # groups of objects that differ only in their mark
    family_size: int = 4  # one plain member and family_size - 1 marked ones
    frames: int = 68  # mean frames per track
    frames_std: float = 5.0  # per-track spread of the frame count (GERMS: 157 ± 12)
    image_size: int = 64
    sweep_deg: float = 180.0
    day1_per_arm: int = 3
    day2_tracks: int = 4
    train_day1: int = 3  # per object
    train_day2: int = 2  # per object
    start_jitter_deg: float = 6.0
    day2_yaw_deg: float = 35.0  # natural grasps turn the object by up to this much...
    day2_tilt_deg: float = 15.0  # ...and tilt it by up to this much about each horizontal axis
    clutter_min: int = 2
    clutter_max: int = 4
    clutter_drift: float = 0.02  # world units per frame: the background moves a little
    camera_jitter: float = 0.04
    light_variation: float = 0.5  # scale of the per-track light's randomness (0: one light)
    wall_variation: float = 1.0  # scale of the per-track wall tint's randomness (0: one grey)
    camera_distance: float = 4.2
    camera_fov_deg: float = 42.0
    arm_tilt_deg: float = 25.0
    mark_facing_deg: float = 90.0  # the sweep angle at which the front faces the camera
    tv: bool = True  # a screen playing "video" behind the object
    tv_shot_frames: float = 6.0  # mean frames between the video's cuts
    wobble_deg: float = 5.0  # the object shifts in the grasp by up to this much each frame
    occlusion: float = 0.8  # chance that a frame has something in front of the object
    occlusion_frames: float = 1.0  # mean frames an occluder (or its absence) lasts (1: per frame)
    shadows: bool = False

    def camera(self) -> Camera:
        """The fixed geometry that the renderer needs."""
        return Camera(
            image_size=self.image_size, distance=self.camera_distance, fov_deg=self.camera_fov_deg,
            arm_tilt_deg=self.arm_tilt_deg, mark_facing_deg=self.mark_facing_deg,
            shadows=self.shadows,
        )

    @property
    def tracks_per_object(self) -> int:
        return 2 * self.day1_per_arm + self.day2_tracks


PRESETS: dict[str, SimConfig] = {
    "tiny": SimConfig(num_objects=6, num_families=2, family_size=3, frames=16, frames_std=2.0),
    "small": SimConfig(),
    "paper": SimConfig(num_objects=136, num_families=34, family_size=4, frames=150,
                       frames_std=15.0),
}


def validate_config(cfg: SimConfig) -> None:
    """Raise InputError naming the first parameter that cannot work."""
    checks = [
        (cfg.num_objects >= 1, "num_objects must be at least 1"),
        (cfg.family_size >= 2 or cfg.num_families == 0, "family_size must be at least 2"),
        (cfg.num_families >= 0, "num_families must be non-negative"),
        (cfg.num_families * cfg.family_size <= cfg.num_objects,
         f"{cfg.num_families} families of {cfg.family_size} need at least "
         f"{cfg.num_families * cfg.family_size} objects, got {cfg.num_objects}"),
        (cfg.family_size <= 1 + len(MARK_SPOTS) * (len(MARK_COLOURS) - 1),
         f"family_size must be at most {1 + len(MARK_SPOTS) * (len(MARK_COLOURS) - 1)}"),
        (cfg.num_objects <= len(mesh_names()), f"at most {len(mesh_names())} objects"),
        (cfg.frames >= 2, "frames must be at least 2"),
        (cfg.frames_std >= 0, "frames_std must be non-negative"),
        (8 <= cfg.image_size <= 1024, "image_size must be between 8 and 1024"),
        (0 < cfg.sweep_deg <= 360, "sweep_deg must be in (0, 360]"),
        (1 <= cfg.day1_per_arm <= 3, "day1_per_arm must be 1, 2 or 3"),
        (cfg.day2_tracks >= 0, "day2_tracks must be non-negative"),
        (0 <= cfg.train_day1 <= 2 * cfg.day1_per_arm, "train_day1 exceeds the day-1 tracks"),
        (0 <= cfg.train_day2 <= cfg.day2_tracks, "train_day2 exceeds the day-2 tracks"),
        (0 <= cfg.clutter_min <= cfg.clutter_max, "need 0 <= clutter_min <= clutter_max"),
        (0 <= cfg.occlusion <= 1, "occlusion must be in [0, 1]"),
        (cfg.occlusion_frames >= 1, "occlusion_frames must be at least 1"),
    ]
    for ok, message in checks:
        if not ok:
            raise InputError(f"sim config: {message}")


def config_from(preset: str, **overrides: Any) -> SimConfig:
    """A preset with some parameters replaced (None means keep the preset's value)."""
    if preset not in PRESETS:
        raise InputError(f"unknown preset {preset!r}, expected one of {sorted(PRESETS)}")
    names = {f.name for f in fields(SimConfig)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise InputError(f"unknown sim parameter {unknown[0]!r}")
    cfg = replace(PRESETS[preset], **{k: v for k, v in overrides.items() if v is not None})
    validate_config(cfg)
    return cfg
