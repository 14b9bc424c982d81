"""The track store: one HDF5 file of rotation tracks, format ``daor-tracks`` version 1.

Layout (see docs/store-and-environment.md)::

    /                 attrs: format="daor-tracks", version=1, class_names (C strings), source (JSON)
    /frames/track     (N,) int32    index into the tracks
    /frames/angle     (N,) float32  gripper joint angle, radians
    /frames/image     (N,H,W,3) uint8     -- or --   /frames/belief (N,C) float32
    /tracks/label     (T,) int32    index into class_names
    /tracks/arm       (T,) str      'left' | 'right'
    /tracks/session   (T,) str      free text, e.g. 'day1' | 'day2'
    /tracks/split     (T,) str      'train' | 'test'

Anyone can write such a file with h5py alone; `validate_arrays` says exactly what is wrong.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from daor.common.atomic import atomic_path, check_space
from daor.common.errors import StoreError
from daor.common.vocabulary import ARMS, SPLITS

FORMAT = "daor-tracks"
VERSION = 1
_TRACK_FIELDS = ("label", "arm", "session", "split")


@dataclass
class TrackArrays:
    """The whole content of a store as NumPy arrays (exactly one of `images`, `beliefs`)."""

    class_names: list[str]
    frame_track: np.ndarray
    frame_angle: np.ndarray
    track_label: np.ndarray
    track_arm: np.ndarray
    track_session: np.ndarray
    track_split: np.ndarray
    images: np.ndarray | h5py.Dataset | None = None
    beliefs: np.ndarray | None = None
    source: dict[str, Any] = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.frame_track.shape[0])

    @property
    def num_tracks(self) -> int:
        return int(self.track_label.shape[0])


def _fail(field_name: str, problem: str) -> StoreError:
    return StoreError(f"{field_name}: {problem}")


def _check_dtype(name: str, array: np.ndarray, dtype: type) -> None:
    if array.dtype != np.dtype(dtype):
        raise _fail(name, f"dtype {array.dtype}, expected {np.dtype(dtype)}")


def _check_strings(name: str, values: np.ndarray, allowed: tuple[str, ...] | None) -> None:
    if values.ndim != 1:
        raise _fail(name, f"shape {values.shape}, expected (T,)")
    if allowed is not None:
        bad = sorted({str(v) for v in values if str(v) not in allowed})
        if bad:
            raise _fail(name, f"unknown value {bad[0]!r}, expected one of {list(allowed)}")


def validate_arrays(a: TrackArrays) -> None:
    """Raise StoreError naming the first field that breaks the format; return None if valid."""
    if len(a.class_names) == 0:
        raise _fail("class_names", "empty")
    if len(set(a.class_names)) != len(a.class_names):
        raise _fail("class_names", "names are not unique")
    num_classes = len(a.class_names)

    for name, arr, dtype in (
        ("/frames/track", a.frame_track, np.int32),
        ("/frames/angle", a.frame_angle, np.float32),
        ("/tracks/label", a.track_label, np.int32),
    ):
        _check_dtype(name, arr, dtype)
        if arr.ndim != 1:
            raise _fail(name, f"shape {arr.shape}, expected one dimension")
    n, t = a.frame_track.shape[0], a.track_label.shape[0]
    if n == 0:
        raise _fail("/frames/track", "no frames")
    if t == 0:
        raise _fail("/tracks/label", "no tracks")
    if a.frame_angle.shape[0] != n:
        raise _fail("/frames/angle", f"length {a.frame_angle.shape[0]}, expected {n} (frames)")
    for fname in ("arm", "session", "split"):
        arr = getattr(a, f"track_{fname}")
        if arr.shape != (t,):
            raise _fail(f"/tracks/{fname}", f"shape {arr.shape}, expected ({t},)")
    _check_strings("/tracks/arm", a.track_arm, ARMS)
    _check_strings("/tracks/split", a.track_split, SPLITS)
    _check_strings("/tracks/session", a.track_session, None)

    if (a.images is None) == (a.beliefs is None):
        raise _fail("/frames", "needs exactly one of 'image' and 'belief'")
    if a.images is not None:
        _check_dtype("/frames/image", a.images, np.uint8)
        if a.images.ndim != 4 or a.images.shape[0] != n or a.images.shape[3] != 3:
            raise _fail("/frames/image", f"shape {a.images.shape}, expected ({n}, H, W, 3)")
        if a.images.shape[1] < 1 or a.images.shape[2] < 1:
            raise _fail("/frames/image", f"shape {a.images.shape} has an empty image size")
    else:
        _check_dtype("/frames/belief", a.beliefs, np.float32)
        if a.beliefs.shape != (n, num_classes):
            raise _fail("/frames/belief", f"shape {a.beliefs.shape}, expected ({n}, {num_classes})")
        if not np.isfinite(a.beliefs).all() or (a.beliefs < 0).any():
            raise _fail("/frames/belief", "values must be finite and non-negative")
        if (a.beliefs.sum(axis=1) <= 0).any():
            raise _fail("/frames/belief", "a row sums to zero")

    if (a.track_label < 0).any() or (a.track_label >= num_classes).any():
        bad = int(a.track_label[(a.track_label < 0) | (a.track_label >= num_classes)][0])
        raise _fail("/tracks/label", f"label {bad} outside the {num_classes} class names")
    if (a.frame_track < 0).any() or (a.frame_track >= t).any():
        bad = int(a.frame_track[(a.frame_track < 0) | (a.frame_track >= t)][0])
        raise _fail("/frames/track", f"track index {bad} outside 0..{t - 1}")
    if not np.isfinite(a.frame_angle).all():
        frame = int(np.flatnonzero(~np.isfinite(a.frame_angle))[0])
        raise _fail("/frames/angle", f"not finite at frame {frame}")
    counts = np.bincount(a.frame_track, minlength=t)
    if (counts == 0).any():
        raise _fail("/frames/track", f"track {int(np.flatnonzero(counts == 0)[0])} has no frames")
    order = np.lexsort((a.frame_angle, a.frame_track))
    same = (np.diff(a.frame_track[order]) == 0) & (np.diff(a.frame_angle[order]) == 0)
    if same.any():
        track = int(a.frame_track[order][np.flatnonzero(same)[0]])
        raise _fail("/frames/angle", f"track {track} has two frames at the same angle")
    try:
        json.dumps(a.source)
    except (TypeError, ValueError) as err:
        raise _fail("source", f"not JSON-serialisable ({err})") from None


#: Frames per HDF5 chunk of a store's images.
IMAGE_CHUNK = 256


def write_store(path: str | os.PathLike[str], arrays: TrackArrays) -> Path:
    """Validate `arrays` and write them to `path` atomically; return the path.

    The file appears under its name only when complete: an interrupted write leaves at most a
    hidden ``.NAME.*.tmp`` file beside it, never a file that opens as a valid store.
    """
    validate_arrays(arrays)
    final = Path(path)
    check_space(final, _stored_bytes(arrays))
    strings = h5py.string_dtype("utf-8")
    with atomic_path(final) as tmp, h5py.File(tmp, "w") as f:
        f.attrs.create("class_names", np.array(arrays.class_names, dtype=object), dtype=strings)
        f.attrs["source"] = json.dumps(arrays.source, sort_keys=True)
        frames = f.create_group("frames")
        frames.create_dataset("track", data=arrays.frame_track)
        frames.create_dataset("angle", data=arrays.frame_angle)
        if arrays.images is not None:
            h, w = arrays.images.shape[1:3]
            frames.create_dataset(
                "image", data=arrays.images, chunks=(min(IMAGE_CHUNK, arrays.num_frames), h, w, 3)
            )
        else:
            frames.create_dataset("belief", data=arrays.beliefs)
        tracks = f.create_group("tracks")
        tracks.create_dataset("label", data=arrays.track_label)
        for name in ("arm", "session", "split"):
            values = np.array([str(v) for v in getattr(arrays, f"track_{name}")], dtype=object)
            tracks.create_dataset(name, data=values, dtype=strings)
        # The format mark goes last, after everything else is on disk: a file cut short at any
        # point (even the hidden temporary one, opened by name) lacks it and never validates.
        f.flush()
        f.attrs["version"] = VERSION
        f.attrs["format"] = FORMAT
    return final


def _stored_bytes(arrays: TrackArrays) -> int:
    """About how many bytes `write_store` puts on disk for `arrays` (uncompressed, plus
    strings and HDF5's own structures)."""
    if arrays.images is not None:  # whole chunks of IMAGE_CHUNK frames, the last one too
        chunk = max(1, min(IMAGE_CHUNK, arrays.num_frames))
        frame = arrays.images[0].nbytes if arrays.num_frames else 0
        image_bytes = -(-arrays.num_frames // chunk) * chunk * frame
    else:
        image_bytes = arrays.beliefs.nbytes
    strings = sum(len(str(v)) + 16 for name in ("arm", "session", "split")
                  for v in getattr(arrays, f"track_{name}"))
    return (image_bytes + arrays.frame_track.nbytes + arrays.frame_angle.nbytes
            + arrays.track_label.nbytes + strings + 64 * len(arrays.class_names) + 2**16)


def _read_strings(value: Any) -> np.ndarray:
    """Decode an HDF5 string array (variable-length or fixed bytes) to a NumPy str array."""
    arr = np.asarray(value)
    if arr.dtype.kind in ("S", "O"):
        arr = np.array([v.decode("utf-8") if isinstance(v, bytes) else str(v) for v in arr.ravel()])
    return arr.astype(str).reshape(np.asarray(value).shape)


def _require(f: h5py.File, name: str) -> h5py.Dataset:
    if name not in f or not isinstance(f[name], h5py.Dataset):
        raise _fail(f"/{name}", "missing")
    return f[name]


#: What h5py raises on a damaged file, by where the damage lies: OSError for most of it,
#: RuntimeError for overwritten metadata (a group's symbol table, a B-tree node), KeyError,
#: ValueError and TypeError for fields that read as the wrong thing.
READ_ERRORS = (OSError, RuntimeError, KeyError, ValueError, TypeError)


class TrackStore:
    """A validated, read-only track store.

    Frame and track metadata are always in RAM; images or beliefs stay on disk unless
    ``in_memory=True`` (then the file is closed after loading). Use as a context manager or
    call `close()`.
    """

    def __init__(self, path: str | os.PathLike[str], in_memory: bool = False) -> None:
        self.path = Path(path)
        self._file: h5py.File | None = None
        if not self.path.exists():
            raise StoreError(f"{self.path}: no such file")
        if self.path.is_dir():
            raise StoreError(f"{self.path}: is a directory, expected a track store (.h5)")
        try:
            self._file = h5py.File(self.path, "r")
        except PermissionError:
            raise StoreError(f"{self.path}: not readable (permission denied)") from None
        except (OSError, RuntimeError) as err:
            raise StoreError(f"{self.path}: not a readable HDF5 file ({err})") from None
        try:
            self.arrays = self._read(self._file)
            validate_arrays(self.arrays)
        except StoreError as err:
            self.close()
            raise StoreError(f"{self.path}: {err}") from None
        except READ_ERRORS as err:
            self.close()
            raise StoreError(f"{self.path}: damaged or truncated store ({err})") from None
        if in_memory:
            self.load()

    @staticmethod
    def _read(f: h5py.File) -> TrackArrays:
        fmt = f.attrs.get("format")
        fmt = fmt.decode() if isinstance(fmt, bytes) else fmt
        if fmt != FORMAT:
            raise _fail("format", f"{fmt!r}, expected {FORMAT!r}")
        version = f.attrs.get("version")
        if version is None or int(version) != VERSION:
            raise _fail("version", f"{version!r}, this daor reads version {VERSION}")
        if "class_names" not in f.attrs:
            raise _fail("class_names", "missing")
        try:
            source = json.loads(f.attrs.get("source", "{}"))
        except (TypeError, ValueError):
            raise _fail("source", "not a JSON string") from None
        has_image, has_belief = "frames/image" in f, "frames/belief" in f
        if has_image == has_belief:
            raise _fail("/frames", "needs exactly one of 'image' and 'belief'")
        data = f["frames/image"] if has_image else f["frames/belief"]
        tracks = {name: _require(f, f"tracks/{name}")[()] for name in _TRACK_FIELDS}
        arrays = TrackArrays(
            class_names=[str(c) for c in _read_strings(f.attrs["class_names"]).ravel()],
            frame_track=np.asarray(_require(f, "frames/track")[()]),
            frame_angle=np.asarray(_require(f, "frames/angle")[()]),
            track_label=np.asarray(tracks["label"]),
            track_arm=_read_strings(tracks["arm"]),
            track_session=_read_strings(tracks["session"]),
            track_split=_read_strings(tracks["split"]),
            source=source if isinstance(source, dict) else {"source": source},
        )
        if has_image:
            arrays.images = data  # an h5py.Dataset: validated by dtype and shape, read on demand
        else:
            arrays.beliefs = np.asarray(data[()])
        return arrays

    def load(self) -> TrackStore:
        """Read the images into RAM and close the file; returns self."""
        if self._file is not None and self.is_image_store:
            try:
                self.arrays.images = np.asarray(self.arrays.images[()])
            except READ_ERRORS as err:
                raise StoreError(f"{self.path}: damaged or truncated store ({err})") from None
        self.close()
        return self

    @property
    def in_memory(self) -> bool:
        return self._file is None

    @property
    def is_image_store(self) -> bool:
        return self.arrays.beliefs is None

    @property
    def class_names(self) -> list[str]:
        return self.arrays.class_names

    @property
    def num_classes(self) -> int:
        return len(self.arrays.class_names)

    @property
    def image_shape(self) -> tuple[int, int, int] | None:
        return tuple(self.arrays.images.shape[1:]) if self.is_image_store else None

    def images(self, frames: np.ndarray | None = None) -> np.ndarray:
        """uint8 images of `frames` (global indices, any order), or all of them."""
        if not self.is_image_store:
            raise StoreError(f"{self.path}: a belief store holds no images")
        if self._file is None:
            return self.arrays.images if frames is None else self.arrays.images[frames]
        data = self.arrays.images
        try:
            if frames is None:
                return np.asarray(data[()])
            frames = np.asarray(frames, dtype=np.int64)
            unique, inverse = np.unique(frames, return_inverse=True)
            return _read_runs(data, unique)[inverse]
        except READ_ERRORS as err:
            raise StoreError(f"{self.path}: damaged or truncated store ({err})") from None

    def observations(self, frames: np.ndarray | None = None) -> np.ndarray:
        """What the agent sees at `frames`: images (uint8) or beliefs (float32)."""
        if self.is_image_store:
            return self.images(frames)
        return self.arrays.beliefs if frames is None else self.arrays.beliefs[frames]

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> TrackStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        kind = f"images {self.image_shape}" if self.is_image_store else "beliefs"
        a = self.arrays
        return (
            f"TrackStore({str(self.path)!r}, {a.num_tracks} tracks, {a.num_frames} frames, {kind})"
        )


def _read_runs(data: Any, frames: np.ndarray) -> np.ndarray:
    """`data[frames]` for sorted unique `frames`, read as one slice per run of consecutive
    frames: a split's frames are whole tracks, and h5py's point selection of tens of
    thousands of indices is far slower than a few hundred slices."""
    if frames.size == 0:
        return np.asarray(data[frames])
    breaks = np.flatnonzero(np.diff(frames) != 1) + 1
    starts = np.concatenate([[0], breaks])
    ends = np.concatenate([breaks, [frames.size]])
    out = np.empty((frames.size, *data.shape[1:]), dtype=data.dtype)
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        data.read_direct(out, np.s_[int(frames[a]) : int(frames[b - 1]) + 1], np.s_[a:b])
    return out


def open_store(store: str | os.PathLike[str] | TrackStore, in_memory: bool = False) -> TrackStore:
    """Return `store` itself if already open, else open the path."""
    if isinstance(store, TrackStore):
        return store.load() if in_memory else store
    return TrackStore(store, in_memory=in_memory)
