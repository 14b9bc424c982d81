"""The track store: round trip, atomic writes, and every validation error."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from daor.cli import main
from daor.common.errors import StoreError
from daor.data.sim.toy import make_toy
from daor.data.store.summary import summarize
from daor.data.store.tracks import TrackArrays, TrackStore, validate_arrays, write_store


def small() -> TrackArrays:
    return make_toy(seed=3, num_objects=2, tracks_per_arm_split=1, frames_per_track=5, image_size=8)


def test_round_trip(tmp_path: Path) -> None:
    a = small()
    write_store(tmp_path / "s.h5", a)
    with TrackStore(tmp_path / "s.h5") as s:
        b = s.arrays
        assert b.class_names == a.class_names
        for name in (
            "frame_track",
            "frame_angle",
            "track_label",
            "track_arm",
            "track_session",
            "track_split",
        ):
            np.testing.assert_array_equal(getattr(b, name), getattr(a, name))
        np.testing.assert_array_equal(s.images(), a.images)
        np.testing.assert_array_equal(s.images(np.array([3, 0, 3])), a.images[[3, 0, 3]])
        assert b.source == a.source
    with TrackStore(tmp_path / "s.h5", in_memory=True) as s:
        assert s.in_memory
        np.testing.assert_array_equal(s.images(), a.images)


def test_file_is_readable_with_h5py_alone(tmp_path: Path) -> None:
    write_store(tmp_path / "s.h5", small())
    with h5py.File(tmp_path / "s.h5") as f:
        assert f.attrs["format"] == "daor-tracks" and f.attrs["version"] == 1
        assert f["frames/track"].dtype == np.int32 and f["frames/angle"].dtype == np.float32
        assert f["frames/image"].shape == (40, 8, 8, 3)
        assert json.loads(f.attrs["source"])["generator"] == "daor.data.sim.toy"
        assert set(f["tracks/split"].asstr()[()]) == {"train", "test"}


def test_belief_store_round_trip(tmp_path: Path) -> None:
    a = small()
    a.images = None
    a.beliefs = np.full((a.num_frames, 2), 0.5, dtype=np.float32)
    write_store(tmp_path / "b.h5", a)
    with TrackStore(tmp_path / "b.h5") as s:
        assert not s.is_image_store and s.image_shape is None
        np.testing.assert_array_equal(s.observations(), a.beliefs)
        assert summarize(s)["belief_dim"] == 2


def test_store_written_by_hand_with_fixed_length_strings(tmp_path: Path) -> None:
    """Another tool's writer (bytes strings, no chunking) is accepted."""
    path = tmp_path / "hand.h5"
    with h5py.File(path, "w") as f:
        f.attrs["format"], f.attrs["version"] = "daor-tracks", 1
        f.attrs["class_names"] = np.array([b"a", b"b"])
        f.attrs["source"] = "{}"
        f["frames/track"] = np.array([0, 0, 1], dtype=np.int32)
        f["frames/angle"] = np.array([0.1, 0.0, 0.0], dtype=np.float32)
        f["frames/image"] = np.zeros((3, 4, 4, 3), dtype=np.uint8)
        f["tracks/label"] = np.array([0, 1], dtype=np.int32)
        f["tracks/arm"] = np.array([b"left", b"right"])
        f["tracks/session"] = np.array([b"day1", b"day2"])
        f["tracks/split"] = np.array([b"train", b"test"])
    with TrackStore(path) as s:
        assert s.class_names == ["a", "b"]
        assert list(s.arrays.track_arm) == ["left", "right"]


def _mutations() -> list[tuple[str, object, str]]:
    """(field to change, new value, words the error must contain)."""
    return [
        ("frame_track", np.array([0, 0, 0, 0, 0, 1, 1, 1, 1, 1] * 4, dtype=np.int64), "int32"),
        ("frame_angle", None, "float32"),
        ("frame_angle_nan", None, "not finite"),
        ("frame_angle_dup", None, "same angle"),
        ("frame_track_empty", None, "has no frames"),
        ("frame_track_range", None, "outside"),
        ("track_label", np.array([0, 0, 0, 0, 1, 1, 1, 5], dtype=np.int32), "label 5"),
        ("track_arm", np.array(["left"] * 7 + ["middle"]), "'middle'"),
        ("track_split", np.array(["train"] * 7 + ["val"]), "'val'"),
        ("images_dtype", None, "/frames/image: dtype"),
        ("images_shape", None, "/frames/image: shape"),
        ("both", None, "exactly one"),
        ("class_names", ["a", "a"], "unique"),
        ("track_session", np.array(["d"] * 3), "/tracks/session"),
    ]


@pytest.mark.parametrize(("field", "value", "words"), _mutations())
def test_each_validation_error_names_the_field(field: str, value: object, words: str) -> None:
    a = copy.deepcopy(small())
    if field == "frame_angle":
        a.frame_angle = a.frame_angle.astype(np.float64)
    elif field == "frame_angle_nan":
        a.frame_angle[7] = np.nan
    elif field == "frame_angle_dup":
        a.frame_angle[1] = a.frame_angle[0]
    elif field == "frame_track_empty":
        a.frame_track[a.frame_track == 2] = 1
    elif field == "frame_track_range":
        a.frame_track[0] = 99
    elif field == "images_dtype":
        a.images = a.images.astype(np.float32)
    elif field == "images_shape":
        a.images = a.images[..., :1]
    elif field == "both":
        a.beliefs = np.ones((a.num_frames, 2), dtype=np.float32)
    else:
        setattr(a, field, value)
    with pytest.raises(StoreError, match=words.replace("(", r"\(")):
        validate_arrays(a)


def test_invalid_arrays_write_nothing(tmp_path: Path) -> None:
    a = small()
    a.track_split[0] = "val"
    with pytest.raises(StoreError):
        write_store(tmp_path / "s.h5", a)
    assert list(tmp_path.iterdir()) == []


def test_interrupted_write_leaves_no_valid_store(tmp_path: Path, monkeypatch) -> None:
    """A crash during the write leaves neither the final name nor a stray temp file."""
    a = small()
    real = h5py.Group.create_dataset

    def crash(self, name, *args, **kwargs):
        if name == "label":
            raise KeyboardInterrupt
        return real(self, name, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", crash)
    with pytest.raises(KeyboardInterrupt):
        write_store(tmp_path / "s.h5", a)
    assert list(tmp_path.iterdir()) == []


def test_truncated_and_foreign_files_are_clear_errors(tmp_path: Path) -> None:
    write_store(tmp_path / "s.h5", small())
    data = (tmp_path / "s.h5").read_bytes()
    (tmp_path / "cut.h5").write_bytes(data[: len(data) // 2])
    with pytest.raises(StoreError, match=r"cut\.h5"):
        TrackStore(tmp_path / "cut.h5").load()
    (tmp_path / "text.h5").write_text("hello")
    with pytest.raises(StoreError, match="not a readable HDF5"):
        TrackStore(tmp_path / "text.h5")
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f.attrs["format"] = "something-else"
    with pytest.raises(StoreError, match="format"):
        TrackStore(tmp_path / "other.h5")
    with h5py.File(tmp_path / "v2.h5", "w") as f:
        f.attrs["format"], f.attrs["version"] = "daor-tracks", 2
    with pytest.raises(StoreError, match="version"):
        TrackStore(tmp_path / "v2.h5")
    with pytest.raises(StoreError, match="no such file"):
        TrackStore(tmp_path / "missing.h5")


def test_cli_toy_and_info(tmp_path: Path, capsys) -> None:
    assert main(["data", "toy", str(tmp_path / "t.h5"), "--seed", "1"]) == 0
    capsys.readouterr()
    assert main(["data", "info", str(tmp_path / "t.h5"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["classes"] == 4 and info["frames"] == 768 and info["tracks"] == 32
    assert info["image_shape"] == [64, 64, 3] and info["belief_dim"] is None
    assert info["splits"] == {"train": {"left": 8, "right": 8}, "test": {"left": 8, "right": 8}}
    assert info["frames_per_track"] == {"mean": 24.0, "std": 0.0}
    assert main(["data", "info", str(tmp_path / "t.h5")]) == 0
    assert "24.0 ± 0.0" in capsys.readouterr().out


def test_cli_bad_store_exits_2(tmp_path: Path, capsys) -> None:
    assert main(["data", "info", str(tmp_path / "none.h5")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such file" in err


def test_toy_is_deterministic() -> None:
    a, b = make_toy(seed=5), make_toy(seed=5)
    np.testing.assert_array_equal(a.images, b.images)
    assert not np.array_equal(a.images, make_toy(seed=6).images)


def test_frames_read_from_the_file_equal_those_in_memory(toy_path: Path) -> None:
    """Any frames in any order, repeats included, read from the file (one slice per run of
    consecutive frames) equal the same frames of the loaded store."""
    rng = np.random.default_rng(0)
    with TrackStore(toy_path) as on_disk, TrackStore(toy_path, in_memory=True) as loaded:
        n = loaded.arrays.num_frames
        for frames in (np.arange(n), rng.permutation(n)[: n // 3], np.array([5, 5, 4, 0, n - 1]),
                       np.concatenate([np.arange(10, 30), np.arange(40, 41)])):
            assert np.array_equal(on_disk.images(frames), loaded.images(frames))
