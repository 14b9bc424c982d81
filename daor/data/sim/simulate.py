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

import multiprocessing
import os
import sys
from collections.abc import Iterator
from dataclasses import asdict
from typing import Any

import numpy as np

from daor.data.sim.config import SimConfig, validate_config
from daor.data.sim.meshes import require_pybullet
from daor.data.sim.renderer import Renderer
from daor.data.sim.scene import (
    PALETTE,
    Camera,
    ObjectSpec,
    TrackScene,
)
from daor.data.sim.tracks import DAY1_GRASPS, TrackDraw, draw_tracks, make_objects
from daor.data.store.tracks import TrackArrays

GENERATOR = "daor.data.sim.simulate"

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
    require_pybullet()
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
