"""Import GERMS as extracted frames: a folder ``DIR/manifest.csv`` (track, object, arm,
session[, split]) with, per track, ``DIR/<track>/frames.csv`` (file, joint) and the frame
images beside it. Without a split column the paper's split is drawn: per object 3 random day1
tracks and 2 random day2 tracks train, the rest test."""


from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath, PureWindowsPath

import numpy as np

from daor.common.errors import InputError
from daor.common.vocabulary import ARMS, SPLITS
from daor.data.importers.germs import (
    UNITS_PER_TURN,
    Warn,
    check_common,
    first_at_each_angle,
    units_to_radians,
    warn_default,
)
from daor.data.store.images import load_images
from daor.data.store.tracks import TrackArrays

PAPER_TRAIN_TRACKS = {"day1": 3, "day2": 2}
MANIFEST = "manifest.csv"
FRAMES = "frames.csv"
_MANIFEST_COLUMNS = ("track", "object", "arm", "session")


@dataclass
class ManifestRow:
    """One track of a frames folder, as the manifest gives it."""

    track: str
    object: str
    arm: str
    session: str
    split: str | None


def safe_join(root: Path, relative: str, what: str, base: str = "") -> Path:
    """`root / base / relative`, refusing absolute paths, '..' escapes (a lexical check) and
    symbolic links that lead outside `root` (checked on the resolved path)."""
    text = relative.strip()
    if not text:
        raise InputError(f"{what}: empty path")
    if "\0" in text:
        raise InputError(f"{what}: {text!r} holds a NUL byte, which no path can")
    if PurePosixPath(text).is_absolute() or PureWindowsPath(text).anchor:
        raise InputError(f"{what}: {text!r} is an absolute path; paths must be inside {root}")
    parts: list[str] = list(PurePosixPath(base).parts) if base else []
    for part in PurePosixPath(text.replace("\\", "/")).parts:
        if part == "..":
            if not parts:
                raise InputError(f"{what}: {text!r} reaches outside the dataset folder {root}")
            parts.pop()
        elif part != ".":
            parts.append(part)
    if not parts:
        raise InputError(f"{what}: {text!r} names the dataset folder itself")
    joined = root.joinpath(*parts)
    try:
        inside = joined.resolve().is_relative_to(root.resolve())
    except (OSError, RuntimeError):  # a symlink loop
        inside = False
    if not inside:
        raise InputError(
            f"{what}: {text!r} leads outside the dataset folder {root} (through a symbolic link)"
        )
    return joined


def read_csv_rows(path: Path, required: Sequence[str]) -> list[dict[str, str]]:
    """Rows of a CSV file with stripped keys and values; InputError if unreadable or incomplete."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            reader = csv.DictReader(f)
            header = [h.strip() for h in reader.fieldnames or []]
            repeated = sorted({h for h in header if header.count(h) > 1})
            if repeated:
                raise InputError(f"{path}: repeated column(s) {repeated}")
            missing = [c for c in required if c not in header]
            if missing:
                raise InputError(f"{path}: missing column(s) {missing} (has {header})")
            rows = [
                {k.strip(): (v or "").strip() for k, v in r.items() if isinstance(k, str)}
                for r in reader
            ]
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise InputError(f"{path}: not a readable CSV file ({err})") from None
    if not rows:
        raise InputError(f"{path}: no rows")
    return rows


def read_manifest(folder: Path) -> list[ManifestRow]:
    """The tracks of a frames folder; InputError on a bad arm, split, track path or duplicate."""
    if not folder.is_dir():
        raise InputError(f"{folder}: no such folder (expected a GERMS frames folder)")
    path = folder / MANIFEST
    rows = read_csv_rows(path, _MANIFEST_COLUMNS)
    has_split = "split" in rows[0]
    out, seen = [], set()
    for line, r in enumerate(rows, start=2):
        where = f"{path} line {line}"
        if not all(r.get(c) for c in _MANIFEST_COLUMNS):
            raise InputError(f"{where}: empty {[c for c in _MANIFEST_COLUMNS if not r.get(c)]}")
        arm = r["arm"].lower()
        split = r.get("split", "").lower() if has_split else None
        if arm not in ARMS:
            raise InputError(f"{where}: arm {r['arm']!r}, expected one of {list(ARMS)}")
        if has_split and split not in SPLITS:
            raise InputError(f"{where}: split {r.get('split')!r}, expected one of {list(SPLITS)}")
        track = str(safe_join(folder, r["track"], where).relative_to(folder).as_posix())
        if track in seen:
            raise InputError(f"{where}: track {track!r} listed twice")
        seen.add(track)
        out.append(ManifestRow(track, r["object"], arm, r["session"], split))
    return out


def paper_split(
    rows: Sequence[ManifestRow], seed: int, warn: Warn, per_session: dict[str, int] | None = None
) -> list[str]:
    """The paper's split: per object, k random tracks of each session train (day1 3, day2 2).

    An (object, session) with no more than k tracks trains on all but one of them (and warns).
    """
    per_session = PAPER_TRAIN_TRACKS if per_session is None else per_session
    other = sorted({r.session for r in rows} - set(per_session))
    if other:
        raise InputError(
            f"sessions {other} are not {sorted(per_session)}: name the sessions day1/day2 "
            "or give the manifest a split column"
        )
    rng = np.random.default_rng(seed)
    splits = ["test"] * len(rows)
    for obj in sorted({r.object for r in rows}):
        for session, k in per_session.items():
            idx = [i for i, r in enumerate(rows) if r.object == obj and r.session == session]
            take = min(k, max(len(idx) - 1, 0))
            if idx and take < k:
                warn(f"object {obj}: {len(idx)} {session} track(s); {take} train instead of {k}")
            for i in rng.permutation(idx)[:take] if take else []:
                splits[int(i)] = "train"
    return splits


def _read_track_frames(
    folder: Path, row: ManifestRow, units_per_turn: float
) -> tuple[list[Path], np.ndarray]:
    """Image paths and joint angles (radians) of one track, in frames.csv order."""
    track_dir = folder / row.track
    path = track_dir / FRAMES
    rows = read_csv_rows(path, ("file", "joint"))
    files, joints = [], []
    for line, r in enumerate(rows, start=2):
        where = f"{path} line {line}"
        files.append(safe_join(folder, r["file"], where, base=row.track))
        try:
            joints.append(float(r["joint"]))
        except ValueError:
            raise InputError(f"{where}: joint {r['joint']!r} is not a number") from None
        if not math.isfinite(joints[-1]):
            raise InputError(f"{where}: joint {r['joint']!r} is not finite")
    return files, units_to_radians(np.array(joints), units_per_turn).astype(np.float32)


def import_germs_frames(
    folder: str | os.PathLike[str],
    units_per_turn: float = UNITS_PER_TURN,
    seed: int = 0,
    image_size: int = 64,
    duplicates: str = "first",
    workers: int | None = None,
    warn: Warn | None = None,
) -> TrackArrays:
    """Read a GERMS frames folder (manifest.csv + per-track frames.csv) into store arrays.

    Tracks keep the manifest's order; frames keep frames.csv order. Class names are the
    sorted object names. The split is the manifest's, or `paper_split` by `seed`.
    """
    warn = warn or warn_default
    check_common(units_per_turn, duplicates)
    if image_size < 1:
        raise InputError(f"`image_size` must be at least 1, got {image_size}")
    root = Path(folder)
    rows = read_manifest(root)
    split_given = rows[0].split is not None
    splits = [r.split for r in rows] if split_given else paper_split(rows, seed, warn)
    paths, tracks, angles = [], [], []
    for t, row in enumerate(rows):
        files, angle = _read_track_frames(root, row, units_per_turn)
        paths.extend(files)
        tracks.append(np.full(len(files), t, dtype=np.int32))
        angles.append(angle)
    frame_track, frame_angle = np.concatenate(tracks), np.concatenate(angles)
    keep = first_at_each_angle(frame_track, frame_angle, duplicates, lambda t: repr(rows[t].track))
    dropped = int((~keep).sum())
    if dropped:
        hit = sorted({rows[t].track for t in frame_track[~keep]})
        warn(f"dropped {dropped} frame(s) at a joint position already seen in their track "
             f"({len(hit)} track(s), e.g. {hit[0]!r}); kept the first of each")
    images = load_images([p for p, k in zip(paths, keep, strict=True) if k], image_size, workers)
    class_names = sorted({r.object for r in rows})
    label = {name: i for i, name in enumerate(class_names)}
    return TrackArrays(
        class_names=class_names,
        frame_track=frame_track[keep],
        frame_angle=frame_angle[keep],
        track_label=np.array([label[r.object] for r in rows], dtype=np.int32),
        track_arm=np.array([r.arm for r in rows]),
        track_session=np.array([r.session for r in rows]),
        track_split=np.array(splits),
        images=images,
        source={
            "importer": "germs-frames",
            "folder": str(root.resolve()),
            "units_per_turn": units_per_turn,
            "split": "manifest" if split_given else "paper",
            "seed": None if split_given else int(seed),
            "image_size": int(image_size),
            "duplicates": duplicates,
            "dropped_duplicate_frames": dropped,
        },
    )
