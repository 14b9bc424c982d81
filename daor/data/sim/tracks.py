"""What the simulator renders, drawn before any pixel: the objects (meshes, colours, the
families' marks) and every track's protocol and scene (arm, session, split, grasp, clutter,
light, screen, occluders), after the paper's Section 3 (docs/simulator.md)."""


from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from daor.common.errors import InputError
from daor.common.vocabulary import ARMS
from daor.data.sim.config import SimConfig
from daor.data.sim.meshes import mesh_names
from daor.data.sim.quaternions import grasp_quaternion
from daor.data.sim.scene import (
    MARK_COLOURS,
    MARK_SPOTS,
    PALETTE,
    Clutter,
    Mark,
    ObjectSpec,
    TrackScene,
)

DAY1_GRASPS: dict[str, tuple[tuple[float, float, float], ...]] = {
    "left": ((0.0, 0.0, 0.0), (-20.0, 12.0, 0.0), (20.0, 0.0, -12.0)),
    "right": ((0.0, 0.0, 0.0), (20.0, -12.0, 0.0), (-20.0, 0.0, 12.0)),
}
"""The 6 fixed day-1 grasps, 3 per arm: (yaw, tilt about x, tilt about y) in degrees."""


def _mark_variants(body: str) -> list[Mark]:
    """The marks a family of body colour `body` can use, in order.

    The first three members' marks each have their own colour and their own spot (front,
    left, right), so a view that shows a mark names the member, and a view that shows a spot
    bare rules one out; larger families repeat colours at the other spots.
    """
    colours = [c for c in MARK_COLOURS if c != body]
    spots = list(MARK_SPOTS)
    first = [Mark(c, spot) for c, spot in zip(colours, spots, strict=False)]
    rest = [Mark(c, spot) for c in colours for spot in spots if Mark(c, spot) not in first]
    return first + rest


def _family_member_name(mesh: str, mark: Mark | None) -> str:
    if mark is None:
        return f"{mesh}-plain"
    return f"{mesh}-mark-{mark.colour}-{mark.spot}"


def make_objects(cfg: SimConfig) -> list[ObjectSpec]:
    """The classes: families first (one mesh each), then single objects; fixed by `cfg`.

    Colours cycle through the shared palette, so several objects share each colour.
    """
    meshes = iter(mesh_names())
    colours = list(PALETTE)
    objects = []
    for f in range(cfg.num_families):
        mesh, body = next(meshes), colours[f % len(colours)]
        for mark in [None, *_mark_variants(body)][: cfg.family_size]:
            objects.append(ObjectSpec(_family_member_name(mesh, mark), mesh, body, mark))
    for j in range(cfg.num_objects - len(objects)):
        mesh = next(meshes)
        objects.append(ObjectSpec(mesh, mesh, colours[(j + cfg.num_families) % len(colours)]))
    return objects


# ---------------------------------------------------------------- the protocol


@dataclass(frozen=True)
class TrackDraw:
    """One track to render: its metadata and its scene."""

    label: int
    session: str
    split: str
    scene: TrackScene


def _uniform3(rng: np.random.Generator, lo: float, hi: float) -> tuple[float, float, float]:
    return tuple(float(x) for x in rng.uniform(lo, hi, 3))


def _around(rng: np.random.Generator, centre: tuple[float, ...], spread: tuple[float, ...],
            scale: float) -> tuple[float, ...]:
    """Uniform in centre ± scale * spread, per coordinate."""
    u = rng.uniform(-1.0, 1.0, len(centre))
    return tuple(float(c + scale * s * x) for c, s, x in zip(centre, spread, u, strict=True))


def _wall(rng: np.random.Generator, variation: float) -> tuple[float, float, float]:
    """A grey back wall (0.5 ± 0.15) with a slight tint (± 0.06 per channel), both scaled."""
    grey = 0.5 + variation * 0.15 * float(rng.uniform(-1.0, 1.0))
    r, g, b = (grey + variation * 0.06 * float(x) for x in rng.uniform(-1.0, 1.0, 3))
    return (r, g, b)


def _clutter(cfg: SimConfig, rng: np.random.Generator) -> tuple[Clutter, ...]:
    items = []
    for _ in range(int(rng.integers(cfg.clutter_min, cfg.clutter_max + 1))):
        drift = rng.uniform(-cfg.clutter_drift, cfg.clutter_drift, 3) * np.array([1.0, 0.0, 1.0])
        items.append(Clutter(
            shape=str(rng.choice(["box", "sphere", "cylinder"])),
            size=_uniform3(rng, 0.25, 0.9),
            rgb=_uniform3(rng, 0.05, 0.95),
            position=(float(rng.uniform(-5, 5)), float(rng.uniform(2.5, 6.5)),
                      float(rng.uniform(-3.5, 3.5))),
            velocity=tuple(float(v) for v in drift),
        ))
    return tuple(items)


def _scene(cfg: SimConfig, rng: np.random.Generator, arm: str,
           grasp: tuple[float, ...]) -> TrackScene:
    """The random conditions of one track: length, start, camera, light, background."""
    frames = max(2, round(float(rng.normal(cfg.frames, cfg.frames_std))))
    jitter = math.radians(cfg.start_jitter_deg)
    return TrackScene(
        arm=arm,
        grasp=grasp,
        start_angle=float(-math.pi / 2 + rng.uniform(-jitter, jitter)),
        sweep=math.radians(cfg.sweep_deg),
        frames=frames,
        camera_offset=_uniform3(rng, -cfg.camera_jitter, cfg.camera_jitter),
        light_direction=_around(rng, (0.0, -0.75, 0.7), (1.0, 0.45, 0.5), cfg.light_variation),
        light_rgb=_around(rng, (0.875,) * 3, (0.125,) * 3, cfg.light_variation),
        light_coeffs=_around(rng, (0.5, 0.525, 0.15), (0.15, 0.175, 0.15), cfg.light_variation),
        wall_rgb=_wall(rng, cfg.wall_variation),
        clutter=_clutter(cfg, rng),
        tv_seed=int(rng.integers(2**31)) if cfg.tv else None,
        tv_shot_frames=cfg.tv_shot_frames,
        wobble_deg=cfg.wobble_deg,
        wobble_seed=int(rng.integers(2**31)),
        occlusion=cfg.occlusion,
        occlusion_frames=cfg.occlusion_frames,
    )


def _day2_grasp(cfg: SimConfig, rng: np.random.Generator) -> tuple[float, ...]:
    yaw = rng.uniform(-cfg.day2_yaw_deg, cfg.day2_yaw_deg)
    tilt_x, tilt_y = rng.uniform(-cfg.day2_tilt_deg, cfg.day2_tilt_deg, 2)
    return grasp_quaternion(float(yaw), float(tilt_x), float(tilt_y))


def random_scene(cfg: SimConfig, rng: np.random.Generator, arm: str, session: str,
                 frames: int | None = None) -> TrackScene:
    """The conditions of one new track as `daor data sim` draws them, for a live episode: a
    day-1 grasp is one of the arm's fixed ones, a day-2 grasp a natural random one; `frames`
    (default: drawn as for a track) sizes the per-frame wobble, video and drift."""
    if session == "day1":
        grasp = grasp_quaternion(*DAY1_GRASPS[arm][int(rng.integers(cfg.day1_per_arm))])
    elif session == "day2":
        grasp = _day2_grasp(cfg, rng)
    else:
        raise InputError(f"unknown session {session!r}, expected 'day1' or 'day2'")
    scene = _scene(cfg, rng, arm, grasp)
    return scene if frames is None else replace(scene, frames=int(frames))


def _split(rng: np.random.Generator, arms: list[str], n_train: int) -> list[str]:
    """`n_train` random tracks of one session train, spread over the arms as evenly as they
    go: models are trained one arm at a time, so each arm keeps training tracks of every
    object (3 of 6 day-1 tracks: 2 of one arm and 1 of the other; 2 of 4 day-2: 1 each)."""
    by_arm = [rng.permutation([i for i, a in enumerate(arms) if a == arm]).tolist()
              for arm in ARMS]
    first = int(rng.integers(len(ARMS)))
    order = [lst[k] for k in range(len(arms)) for j in range(len(ARMS))
             for lst in [by_arm[(first + j) % len(ARMS)]] if k < len(lst)]
    train = set(order[:n_train])
    return ["train" if i in train else "test" for i in range(len(arms))]


def draw_tracks(cfg: SimConfig, seed: int) -> list[TrackDraw]:
    """All tracks in store order (object by object; day1 left, day1 right, then day2)."""
    drawn = []
    for label in range(cfg.num_objects):
        rng = np.random.default_rng([seed, label])
        day1 = [(arm, grasp_quaternion(*g)) for arm in ARMS
                for g in DAY1_GRASPS[arm][: cfg.day1_per_arm]]
        arms2 = [ARMS[k % 2] for k in range(cfg.day2_tracks)]
        day2 = [(str(arm), _day2_grasp(cfg, rng)) for arm in rng.permutation(arms2)]
        splits = (_split(rng, [a for a, _ in day1], cfg.train_day1)
                  + _split(rng, [a for a, _ in day2], cfg.train_day2))
        sessions = ["day1"] * len(day1) + ["day2"] * len(day2)
        for k, ((arm, grasp), session, split) in enumerate(
            zip(day1 + day2, sessions, splits, strict=True)
        ):
            scene = _scene(cfg, np.random.default_rng([seed, label, k]), arm, grasp)
            drawn.append(TrackDraw(label, session, split, scene))
    return drawn
