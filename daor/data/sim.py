"""The built-in GERMS-like simulator: `daor data sim`.

Real meshes (pybullet_data) held by a two-finger gripper and turned through 180 degrees
about the wrist axis, rendered at 64x64 by pybullet's deterministic tiny renderer. The
protocol follows the paper's Section 3: each object is recorded from both arms; on "day1"
in 6 fixed grasp poses (3 per arm, the same for every object), on "day2" in at least 4
random natural grasps; per object, 3 random day-1 and 2 random day-2 tracks are for training
and the rest for testing. Background clutter and lighting change from track to track.

Active recognition matters by construction: all objects share a 4-colour palette, and
"families" of objects share one mesh and colour and differ only in where a small disc (the
mark) sits on their side: the front, 90 degrees left or 90 degrees right, or nowhere. The
camera sees each spot over a different part of the rotation, so one view rules out some
members and only several views tell them all apart. A screen behind the object plays a
"video" that changes from frame to frame, as the TV behind GERMS's robot did.
See docs/simulator.md.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import sys
from collections.abc import Iterator
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

from daor.data.meshes import mesh_names
from daor.data.quaternions import grasp_quaternion
from daor.data.renderer import Renderer
from daor.data.sim_scene import (
    MARK_COLOURS,
    MARK_SPOTS,
    PALETTE,
    Camera,
    Clutter,
    Mark,
    ObjectSpec,
    TrackScene,
)
from daor.data.store import TrackArrays
from daor.errors import InputError
from daor.vocabulary import ARMS

GENERATOR = "daor.data.sim"

DAY1_GRASPS: dict[str, tuple[tuple[float, float, float], ...]] = {
    "left": ((0.0, 0.0, 0.0), (-20.0, 12.0, 0.0), (20.0, 0.0, -12.0)),
    "right": ((0.0, 0.0, 0.0), (20.0, -12.0, 0.0), (-20.0, 0.0, 12.0)),
}
"""The 6 fixed day-1 grasps, 3 per arm: (yaw, tilt about x, tilt about y) in degrees."""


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


# ---------------------------------------------------------------- the objects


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


# ---------------------------------------------------------------- rendering in parallel

_WORKER: Renderer | None = None


def _init_worker(camera: Camera) -> None:
    global _WORKER
    _WORKER = Renderer(camera)


def _render_job(job: tuple[int, ObjectSpec, TrackScene]) -> tuple[int, np.ndarray]:
    index, obj, scene = job
    assert _WORKER is not None
    images, _ = _WORKER.render_track(obj, scene)
    return index, images


def _results(cfg: SimConfig, jobs: list, workers: int) -> Iterator[tuple[int, np.ndarray]]:
    """Rendered tracks as they finish: in this process, or in a pool of spawned processes."""
    workers = max(1, min(workers, len(jobs)))
    if workers == 1:
        renderer = Renderer(cfg.camera())
        try:
            for index, obj, scene in jobs:
                yield index, renderer.render_track(obj, scene)[0]
        finally:
            renderer.close()
        return
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(workers, initializer=_init_worker, initargs=(cfg.camera(),)) as pool:
        yield from pool.imap_unordered(_render_job, jobs, chunksize=1)


def _render_all(cfg: SimConfig, objects: list[ObjectSpec], drawn: list[TrackDraw],
                workers: int, progress: bool) -> np.ndarray:
    """Images of all frames, in store order; the same pixels whatever `workers` is.

    One array is allocated up front and filled as tracks arrive (in any order).
    """
    from tqdm import tqdm

    jobs = [(i, objects[t.label], t.scene) for i, t in enumerate(drawn)]
    lengths = np.array([t.scene.frames for t in drawn])
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    size = cfg.image_size
    out = np.empty((int(lengths.sum()), size, size, 3), dtype=np.uint8)
    with tqdm(total=len(out), unit="frame", file=sys.stderr, disable=not progress,
              desc="daor data sim") as bar:
        for index, images in _results(cfg, jobs, workers):
            out[starts[index]: starts[index] + len(images)] = images
            bar.update(len(images))
    return out


def default_workers() -> int:
    """One worker per available CPU core."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def _source(cfg: SimConfig, preset: str | None, seed: int,
            objects: list[ObjectSpec]) -> dict[str, Any]:
    return {
        "generator": GENERATOR,
        "preset": preset,
        "seed": seed,
        "config": asdict(cfg),
        "day1_grasps_deg": {arm: [list(g) for g in gs] for arm, gs in DAY1_GRASPS.items()},
        "palette": {name: list(rgb) for name, rgb in PALETTE.items()},
        "objects": [
            {"name": o.name, "mesh": o.mesh, "colour": o.colour,
             "mark": None if o.mark is None else {"colour": o.mark.colour, "spot": o.mark.spot}}
            for o in objects
        ],
        "meshes": {o.name: o.mesh for o in objects},
        "mesh_licence": "pybullet_data meshes, zlib licence",
    }


def simulate(cfg: SimConfig, seed: int = 0, workers: int = 1, progress: bool = False,
             preset: str | None = None) -> TrackArrays:
    """Render the whole store in memory; the same (cfg, seed) gives the same bytes.

    `workers` processes each hold one pybullet DIRECT client and render whole tracks. Nothing
    is written here: the caller writes the arrays with `write_store` (atomically) at the end.
    """
    validate_config(cfg)
    objects = make_objects(cfg)
    drawn = draw_tracks(cfg, seed)
    images = _render_all(cfg, objects, drawn, workers, progress)
    return TrackArrays(
        class_names=[o.name for o in objects],
        frame_track=np.concatenate(
            [np.full(t.scene.frames, i, dtype=np.int32) for i, t in enumerate(drawn)]),
        frame_angle=np.concatenate([t.scene.angles() for t in drawn]),
        track_label=np.array([t.label for t in drawn], dtype=np.int32),
        track_arm=np.array([t.scene.arm for t in drawn]),
        track_session=np.array([t.session for t in drawn]),
        track_split=np.array([t.split for t in drawn]),
        images=images,
        source=_source(cfg, preset, seed, objects),
    )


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
