"""Import COIL-100 (Nene, Nayar and Murase 1996) into a track store; its single-view baseline.

Protocol (docs/datasets.md): each object's views ``obj<N>__<deg>.png`` are split by angle.
The views at ``train_offset + k * train_every`` degrees form the object's training track, all
the other views its test track. Both tracks are sorted by angle, with the turntable angle in
radians (0..355 degrees -> 0..6.196 rad, no wrap-around) as the joint angle, arm 'left' and
session 'turntable'. Objects with no training or no test view are skipped with a warning.
The default spacing of 60 degrees leaves a 1-nearest-neighbour on 32x32 pixels at 89.1 % on
single test views (10-degree spacing: 99.97 %; docs/results.md, COIL-100). One view is then
nearly enough for a CNN; `occlusion` paints a grey disc on a fraction of the frames
(`daor.data.importers.image_occluder`), the protocol under which views must be chosen.
"""

from __future__ import annotations

import os
import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

from daor.common.errors import InputError
from daor.common.vocabulary import ARMS
from daor.data.analyses.nearest_neighbour import nearest_neighbour_labels
from daor.data.importers.image_occluder import DISC_RADIUS, check_discs, draw_discs, paint_discs
from daor.data.store.images import load_images
from daor.data.store.tracks import TrackArrays

DEFAULT_TRAIN_EVERY = 60
SESSION = "turntable"
_VIEW = re.compile(r"^obj(\d+)__(\d+)\.png$", re.IGNORECASE)

Warn = Callable[[str], None]


@dataclass
class CoilFolder:
    """What a COIL-100 folder holds: views[object number][degrees] = path, and the rest."""

    folder: Path
    views: dict[int, dict[int, Path]] = field(default_factory=dict)
    ignored: list[str] = field(default_factory=list)

    @property
    def num_views(self) -> int:
        return sum(len(v) for v in self.views.values())


def _warn_default(message: str) -> None:
    warnings.warn(message, stacklevel=3)


def _list_folder(folder: Path) -> list[os.DirEntry]:
    if not folder.exists():
        raise InputError(f"{folder}: no such folder")
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder (expected the COIL-100 folder of PNG views)")
    try:
        with os.scandir(folder) as it:
            return sorted(it, key=lambda e: e.name)
    except OSError as err:
        raise InputError(f"{folder}: cannot list the folder ({err.strerror})") from None


def scan_coil100(folder: str | os.PathLike[str]) -> CoilFolder:
    """Find the views ``obj<N>__<deg>.png`` (0 <= deg < 360) in `folder`; list the rest as ignored.

    InputError if the folder is missing, holds no views, or holds two files for one view.
    """
    found = CoilFolder(Path(folder))
    for entry in _list_folder(found.folder):
        match = _VIEW.match(entry.name)
        if match is None or int(match[2]) >= 360 or not entry.is_file():
            found.ignored.append(entry.name)
            continue
        obj, deg = int(match[1]), int(match[2])
        views = found.views.setdefault(obj, {})
        if deg in views:
            raise InputError(
                f"{found.folder}: two files for object {obj} at {deg}°: "
                f"{views[deg].name} and {entry.name}"
            )
        views[deg] = Path(entry.path)
    if not found.views:
        raise InputError(
            f"{found.folder}: no COIL-100 views (files named obj<N>__<degrees>.png) in this "
            f"folder ({len(found.ignored)} other entries)"
        )
    return found


def is_train_view(degrees: np.ndarray, train_every: int, train_offset: int = 0) -> np.ndarray:
    """Boolean mask: which view angles (integer degrees) belong to the training track."""
    return (np.asarray(degrees) - train_offset) % train_every == 0


def _check_protocol(train_every: int, train_offset: int, image_size: int, arm: str) -> None:
    if not 1 <= train_every <= 360:
        raise InputError(f"`train_every_deg` must be 1..360 degrees, got {train_every}")
    if not 0 <= train_offset < 360:
        raise InputError(f"`train_offset_deg` must be 0..359 degrees, got {train_offset}")
    if image_size < 1:
        raise InputError(f"`image_size` must be at least 1, got {image_size}")
    if arm not in ARMS:
        raise InputError(f"`arm` must be one of {list(ARMS)}, got {arm!r}")


def _layout_tracks(
    found: CoilFolder, train_every: int, train_offset: int, warn: Warn,
    second_offset: int | None = None,
) -> list[tuple[int, list[np.ndarray], np.ndarray]]:
    """(object, training tracks' degrees, test degrees) per kept object, in object order.

    With `second_offset`, the views at second_offset + k * train_every form a second
    training track, which a model can hold out as its validation track.
    """
    layout = []
    for obj in sorted(found.views):
        degrees = np.array(sorted(found.views[obj]))
        train = is_train_view(degrees, train_every, train_offset)
        second = np.zeros_like(train)
        if second_offset is not None:
            second = is_train_view(degrees, train_every, second_offset) & ~train
        test = ~(train | second)
        if test.all() or not test.any():
            missing = "test" if not test.any() else "training"
            warn(f"obj{obj}: skipped: no {missing} view with --train-every {train_every} "
                 f"--train-offset {train_offset} ({len(degrees)} views)")
            continue
        tracks = [degrees[train]] + ([degrees[second]] if second.any() else [])
        layout.append((obj, tracks, degrees[test]))
    if not layout:
        raise InputError(
            f"{found.folder}: no object has both a training and a test view with "
            f"--train-every {train_every} --train-offset {train_offset}"
        )
    return layout


def import_coil100(
    folder: str | os.PathLike[str],
    train_every_deg: int = DEFAULT_TRAIN_EVERY,
    train_offset_deg: int = 0,
    image_size: int = 64,
    arm: str = "left",
    workers: int | None = None,
    warn: Warn | None = None,
    second_train_offset_deg: int | None = None,
    occlusion: float = 0.0,
    occluder_radius: float = DISC_RADIUS,
    seed: int = 0,
) -> TrackArrays:
    """Read a COIL-100 folder into store arrays: per object one train and one test track
    (two training tracks with `second_train_offset_deg`, see `_layout_tracks`).

    `occlusion` > 0 paints a grey disc of `occluder_radius` (fraction of the image side) on
    that fraction of all frames, train and test, placed by `seed`
    (`daor.data.importers.image_occluder`): the protocol under which choosing views matters
    on COIL-100 (docs/datasets.md).

    `warn` receives one line per ignored-files summary and per skipped object (default:
    `warnings.warn`). Raises InputError for a wrong or empty folder or an unreadable image.
    """
    warn = warn or _warn_default
    _check_protocol(train_every_deg, train_offset_deg, image_size, arm)
    if second_train_offset_deg is not None and not 0 <= second_train_offset_deg < 360:
        raise InputError(
            f"--second-train-offset must be 0..359 degrees, got {second_train_offset_deg}"
        )
    check_discs(occlusion, occluder_radius)
    found = scan_coil100(folder)
    if found.ignored:
        shown = ", ".join(found.ignored[:3]) + (", ..." if len(found.ignored) > 3 else "")
        warn(f"ignored {len(found.ignored)} entries that are not COIL-100 views ({shown})")
    layout = _layout_tracks(found, train_every_deg, train_offset_deg, warn, second_train_offset_deg)

    paths, frame_track, degrees, labels, splits = [], [], [], [], []
    for label, (obj, train_tracks, test_deg) in enumerate(layout):
        for split, degs in [*(("train", t) for t in train_tracks), ("test", test_deg)]:
            frame_track.append(np.full(len(degs), len(labels), dtype=np.int32))
            degrees.append(degs)
            paths.extend(found.views[obj][int(d)] for d in degs)
            labels.append(label)
            splits.append(split)
    images = load_images(paths, image_size, workers=workers)
    if occlusion > 0:
        images = paint_discs(images, draw_discs(len(images), occlusion, occluder_radius, seed))
    kept = {obj for obj, _, _ in layout}
    counts = [len(found.views[obj]) for obj, _, _ in layout]
    return TrackArrays(
        class_names=[f"obj{obj}" for obj, _, _ in layout],
        frame_track=np.concatenate(frame_track),
        frame_angle=np.deg2rad(np.concatenate(degrees).astype(np.float64)).astype(np.float32),
        track_label=np.array(labels, dtype=np.int32),
        track_arm=np.array([arm] * len(labels)),
        track_session=np.array([SESSION] * len(labels)),
        track_split=np.array(splits),
        images=images,
        source={
            "importer": "coil100",
            "folder": str(found.folder.resolve()),
            "train_every_deg": int(train_every_deg),
            "train_offset_deg": int(train_offset_deg),
            "second_train_offset_deg": second_train_offset_deg,
            "image_size": int(image_size),
            "occlusion": float(occlusion),
            "occluder_radius": float(occluder_radius),
            "occluder_seed": int(seed),
            "arm": arm,
            "session": SESSION,
            "views": len(paths),
            "views_per_object": {"min": min(counts), "max": max(counts)},
            "ignored_files": len(found.ignored),
            "skipped_objects": [f"obj{o}" for o in sorted(found.views) if o not in kept],
        },
    )


def downsample(images: np.ndarray, size: int) -> np.ndarray:
    """(N, H, W, 3) uint8 -> (N, size, size, 3) float32: block means where H, W divide."""
    n, h, w, _ = images.shape
    if h % size == 0 and w % size == 0:
        fy, fx = h // size, w // size
        total = np.zeros((n, size, size, 3), dtype=np.float32)
        for i in range(fy):
            for j in range(fx):
                total += images[:, i::fy, j::fx]
        return total / (fy * fx)
    out = np.empty((n, size, size, 3), dtype=np.float32)
    for i, img in enumerate(images):
        out[i] = np.asarray(Image.fromarray(img).resize((size, size), Image.Resampling.BILINEAR))
    return out


def single_view_nn_accuracy(arrays: TrackArrays, size: int = 32) -> float:
    """Accuracy of a 1-nearest-neighbour on `size` x `size` pixels: test frames vs train frames."""
    if arrays.images is None:
        raise InputError("single_view_nn_accuracy needs an image store")
    images = np.asarray(arrays.images)
    frame_label = arrays.track_label[arrays.frame_track]
    is_train = arrays.track_split[arrays.frame_track] == "train"
    if is_train.all() or not is_train.any():
        raise InputError("single_view_nn_accuracy needs both train and test frames")
    small = downsample(images, size)
    predicted = nearest_neighbour_labels(small[is_train], frame_label[is_train], small[~is_train])
    return float(np.mean(predicted == frame_label[~is_train]))

