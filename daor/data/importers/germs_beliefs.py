"""Import GERMS as per-frame beliefs: the pickles of the authors' deep Q-learning baseline
(``train-left.pickle`` ...), each a tuple (x, p, y, t, obj2label) of per-frame beliefs, joint
positions, labels and track ids. Unpickling runs code, so it needs ``trust_pickle``."""


from __future__ import annotations

import os
import pickle
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from daor.common.errors import InputError
from daor.data.importers import germs
from daor.data.store.tracks import TrackArrays

BELIEF_SESSION = "unknown"
_PICKLE_NAME = re.compile(r"(train|test)[-_](left|right)", re.IGNORECASE)


@dataclass
class BeliefFile:
    """One validated baseline pickle: frame arrays, the class names, split and arm."""

    name: str
    split: str
    arm: str
    beliefs: np.ndarray  # (N, C) float64, rows sum to 1
    position: np.ndarray  # (N,) float64, servo units
    label: np.ndarray  # (N,) int64
    track_id: np.ndarray  # (N,) the file's own track ids
    class_names: list[str]


def pickle_split_arm(path: Path) -> tuple[str, str]:
    """('train' | 'test', 'left' | 'right') from a name like ``train-left.pickle``."""
    match = _PICKLE_NAME.search(path.name)
    if match is None:
        raise InputError(
            f"{path}: cannot tell split and arm from the file name "
            "(expected e.g. train-left.pickle, test-right.pickle)"
        )
    return match[1].lower(), match[2].lower()


def _unpickle(path: Path) -> object:
    try:
        with open(path, "rb") as f:
            return pickle.load(f, encoding="latin1")  # latin1: reads Python 2 pickles too
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except Exception as err:  # unpickling raises anything the pickle's code raises
        raise InputError(f"{path}: cannot unpickle ({type(err).__name__}: {err})") from None


def _class_names(path: Path, obj2label: object) -> list[str]:
    if not isinstance(obj2label, dict) or not obj2label:
        raise InputError(f"{path}: obj2label is not a non-empty dict of object name -> label")
    try:
        labels = sorted(int(v) for v in obj2label.values())
    except (TypeError, ValueError):
        raise InputError(f"{path}: obj2label has a label that is not an integer") from None
    if labels != list(range(len(labels))):
        raise InputError(f"{path}: obj2label labels are not 0..{len(labels) - 1}, each once")
    by_label = {int(v): str(k) for k, v in obj2label.items()}
    return [by_label[i] for i in range(len(labels))]


def _normalised_beliefs(path: Path, x: object, num_classes: int) -> np.ndarray:
    try:
        beliefs = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{path}: x is not a numeric array") from None
    if beliefs.ndim != 2 or beliefs.shape[1] != num_classes:
        raise InputError(f"{path}: x has shape {beliefs.shape}, expected (N, {num_classes})")
    bad = ~np.isfinite(beliefs).all(axis=1) | (beliefs < 0).any(axis=1)
    if bad.any():
        raise InputError(f"{path}: x row {int(np.flatnonzero(bad)[0])} is not finite and >= 0")
    total = beliefs.sum(axis=1, keepdims=True)
    if (total <= 0).any():
        raise InputError(f"{path}: x row {int(np.flatnonzero(total[:, 0] <= 0)[0])} sums to 0")
    return beliefs / total


def _as_labels(path: Path, y: np.ndarray) -> np.ndarray:
    """Labels as int64; InputError if some are not whole numbers."""
    if y.dtype.kind in "iu":
        return y.astype(np.int64)
    try:
        values = y.astype(np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{path}: y (labels) are not integers") from None
    if not (np.isfinite(values).all() and (values == np.round(values)).all()):
        raise InputError(f"{path}: y (labels) are not integers")
    return values.astype(np.int64)


def read_belief_pickle(path: str | os.PathLike[str], trust_pickle: bool = False) -> BeliefFile:
    """Load and validate one (x, p, y, t, obj2label) pickle; only with `trust_pickle`."""
    path = Path(path)
    if not trust_pickle:
        raise InputError(
            f"{path}: refusing to unpickle: loading a pickle can run arbitrary code; "
            "pass --trust-pickle only for files from a source you trust"
        )
    split, arm = pickle_split_arm(path)
    data = _unpickle(path)
    if not isinstance(data, (tuple, list)) or len(data) != 5:
        raise InputError(f"{path}: expected a tuple (x, p, y, t, obj2label)")
    x, p, y, t, obj2label = data
    names = _class_names(path, obj2label)
    beliefs = _normalised_beliefs(path, x, len(names))
    n = len(beliefs)
    try:
        position = np.asarray(p, dtype=np.float64).reshape(-1)
        label = np.asarray(y).reshape(-1)
        track_id = np.asarray(t).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{path}: p, y or t is not a flat array") from None
    for field_name, arr in (("p", position), ("y", label), ("t", track_id)):
        if len(arr) != n:
            raise InputError(f"{path}: {field_name} has {len(arr)} entries, x has {n} rows")
    if not np.isfinite(position).all():
        raise InputError(f"{path}: p (joint positions) is not finite everywhere")
    label = _as_labels(path, label)
    if n and (label.min() < 0 or label.max() >= len(names)):
        raise InputError(f"{path}: y has labels outside 0..{len(names) - 1}")
    return BeliefFile(path.name, split, arm, beliefs, position, label, track_id, names)


def _file_tracks(f: BeliefFile) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The file's track ids (ascending), per frame the index into them, each track's label."""
    ids, local = np.unique(f.track_id, return_inverse=True)
    labels = np.full(len(ids), -1, dtype=np.int64)
    labels[local] = f.label
    mixed = labels[local] != f.label
    if mixed.any():
        raise InputError(
            f"{f.name}: track {ids[local[np.flatnonzero(mixed)[0]]]!r} has frames of two labels"
        )
    return ids, local.reshape(-1), labels


def import_germs_beliefs(
    files: Sequence[str | os.PathLike[str]],
    trust_pickle: bool = False,
    units_per_turn: float = germs.UNITS_PER_TURN,
    duplicates: str = "first",
    warn: germs.Warn | None = None,
) -> TrackArrays:
    """Turn baseline pickles into a belief store's arrays (session 'unknown').

    Tracks are numbered file by file (in the order given), each file's ids ascending, so an id
    used in two files becomes two tracks. All files must share one obj2label.
    """
    warn = warn or germs.warn_default
    germs.check_common(units_per_turn, duplicates)
    if not files:
        raise InputError("no pickle files given")
    loaded = [read_belief_pickle(p, trust_pickle=trust_pickle) for p in files]
    names = loaded[0].class_names
    for f in loaded[1:]:
        if f.class_names != names:
            raise InputError(f"{f.name}: obj2label differs from that of {loaded[0].name}")
    tracks, labels, arms, splits, owner = [], [], [], [], []
    for f in loaded:
        ids, local, track_labels = _file_tracks(f)
        tracks.append(local + len(labels))
        labels.extend(track_labels.tolist())
        arms.extend([f.arm] * len(track_labels))
        splits.extend([f.split] * len(track_labels))
        owner.extend([f"{f.name} track id {k!r}" for k in ids.tolist()])
    frame_track = np.concatenate(tracks).astype(np.int32)
    angle = germs.units_to_radians(np.concatenate([f.position for f in loaded]), units_per_turn)
    angle = angle.astype(np.float32)
    beliefs = np.concatenate([f.beliefs for f in loaded])
    keep = germs.first_at_each_angle(frame_track, angle, duplicates, lambda t: owner[t])
    dropped = int((~keep).sum())
    if dropped:
        warn(f"dropped {dropped} frame(s) at a joint position already seen in their track; "
             "kept the first of each")
    order = np.flatnonzero(keep)[np.argsort(frame_track[keep], kind="stable")]
    return TrackArrays(
        class_names=names,
        frame_track=frame_track[order],
        frame_angle=angle[order],
        track_label=np.array(labels, dtype=np.int32),
        track_arm=np.array(arms),
        track_session=np.array([BELIEF_SESSION] * len(labels)),
        track_split=np.array(splits),
        beliefs=beliefs[order].astype(np.float32),
        source={
            "importer": "germs-beliefs",
            "files": [str(Path(p).resolve()) for p in files],
            "units_per_turn": units_per_turn,
            "duplicates": duplicates,
            "dropped_duplicate_frames": dropped,
            "tracks_per_file": [int(np.unique(f.track_id).size) for f in loaded],
        },
    )
