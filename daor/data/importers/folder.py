"""Import a folder of images described by one CSV: the way most users' own captures start.

``DIR/frames.csv`` has one row per image, with the columns ``path`` (relative to DIR),
``label`` (the object's name), ``track`` (any name; one grasp turned through its range),
``arm`` (left|right), ``session`` (any name), ``split`` (train|test) and ``angle`` (the joint
angle in radians). Rows of one track must agree on its label, arm, session and split. Tracks
keep the order of their first row, frames the order of the rows; class names are the sorted
labels. Paths stay inside DIR (as for GERMS, `safe_join`), and every image becomes the
network's input by `daor.data.store.images.network_input`.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from daor.common.errors import InputError
from daor.common.vocabulary import ARMS, SPLITS
from daor.data.importers.germs import Warn, first_at_each_angle, warn_default
from daor.data.importers.germs_frames import read_csv_rows, safe_join
from daor.data.store.images import load_images
from daor.data.store.tracks import TrackArrays

FOLDER_CSV = "frames.csv"
FOLDER_COLUMNS = ("path", "label", "track", "arm", "session", "split", "angle")
_PER_TRACK = ("label", "arm", "session", "split")


def import_folder(folder: str | os.PathLike[str], image_size: int = 64,
                  duplicates: str = "first", workers: int | None = None,
                  warn: Warn | None = None, csv_name: str = FOLDER_CSV) -> TrackArrays:
    """Read DIR/`csv_name` and its images into store arrays."""
    warn = warn or warn_default
    root = Path(folder)
    if not root.is_dir():
        raise InputError(f"{root}: no such folder")
    path = root / csv_name
    rows = read_csv_rows(path, FOLDER_COLUMNS)
    tracks: dict[str, dict[str, str]] = {}
    paths, frame_track, angles = [], [], []
    for line, r in enumerate(rows, start=2):
        where = f"{path} line {line}"
        empty = [c for c in FOLDER_COLUMNS if not r.get(c)]
        if empty:
            raise InputError(f"{where}: empty {empty}")
        if r["arm"] not in ARMS:
            raise InputError(f"{where}: arm {r['arm']!r}, expected one of {list(ARMS)}")
        if r["split"] not in SPLITS:
            raise InputError(f"{where}: split {r['split']!r}, expected one of {list(SPLITS)}")
        try:
            angle = float(r["angle"])
        except ValueError:
            raise InputError(f"{where}: angle {r['angle']!r} is not a number") from None
        if not math.isfinite(angle):
            raise InputError(f"{where}: angle {r['angle']!r} is not finite")
        known = tracks.setdefault(r["track"], {k: r[k] for k in _PER_TRACK})
        clash = [k for k in _PER_TRACK if known[k] != r[k]]
        if clash:
            raise InputError(f"{where}: track {r['track']!r} has {clash[0]} {r[clash[0]]!r} "
                             f"here and {known[clash[0]]!r} above")
        paths.append(safe_join(root, r["path"], where))
        frame_track.append(list(tracks).index(r["track"]))
        angles.append(angle)
    names = list(tracks)
    frame_track_a = np.asarray(frame_track, dtype=np.int32)
    angle_a = np.asarray(angles, dtype=np.float32)
    keep = first_at_each_angle(frame_track_a, angle_a, duplicates, lambda t: repr(names[t]))
    dropped = int((~keep).sum())
    if dropped:
        warn(f"dropped {dropped} frame(s) at an angle already seen in their track; kept the "
             "first of each")
    images = load_images([p for p, k in zip(paths, keep, strict=True) if k], image_size, workers)
    class_names = sorted({t["label"] for t in tracks.values()})
    label = {name: i for i, name in enumerate(class_names)}
    meta = list(tracks.values())
    return TrackArrays(
        class_names=class_names,
        frame_track=frame_track_a[keep],
        frame_angle=angle_a[keep],
        track_label=np.array([label[t["label"]] for t in meta], dtype=np.int32),
        track_arm=np.array([t["arm"] for t in meta]),
        track_session=np.array([t["session"] for t in meta]),
        track_split=np.array([t["split"] for t in meta]),
        images=images,
        source={"importer": "folder", "folder": str(root.resolve()), "csv": csv_name,
                "image_size": int(image_size), "duplicates": duplicates,
                "dropped_duplicate_frames": dropped, "track_names": names},
    )
