"""GERMS importers: frames folders (manifest + frames.csv) and the baseline's belief pickles."""

from __future__ import annotations

import math
import os
import pickle
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from daor.cli import main
from daor.common.errors import InputError
from daor.data.importers.germs import first_at_each_angle, units_to_radians
from daor.data.importers.germs_beliefs import import_germs_beliefs, read_belief_pickle
from daor.data.importers.germs_frames import import_germs_frames, safe_join
from daor.data.store.tracks import TrackStore, write_store

# ---------------------------------------------------------------- helpers


def _write_track(root: Path, track: str, joints: list[float], value: int = 0) -> None:
    folder = root / track
    folder.mkdir(parents=True, exist_ok=True)
    lines = ["file,joint"]
    for i, joint in enumerate(joints):
        name = f"f{i:03d}.png"
        Image.fromarray(np.full((6, 10, 3), (value + i) % 256, dtype=np.uint8)).save(folder / name)
        lines.append(f"{name},{joint}")
    (folder / "frames.csv").write_text("\n".join(lines) + "\n")


def _write_germs(root: Path, objects: int = 3, day1: int = 6, day2: int = 4,
                 split: bool = False) -> Path:
    """A frames folder: per object `day1` + `day2` tracks of 3 frames each."""
    header = "track,object,arm,session" + (",split" if split else "")
    rows = [header]
    for obj in range(objects):
        for session, count in (("day1", day1), ("day2", day2)):
            for k in range(count):
                track = f"{session}/germ{obj}_{k}"
                arm = "left" if k % 2 == 0 else "right"
                extra = "," + ("train" if k == 0 else "test") if split else ""
                rows.append(f"{track},germ{obj},{arm},{session}{extra}")
                _write_track(root, track, [-512, 0, 512], value=10 * obj)
    (root / "manifest.csv").write_text("\n".join(rows) + "\n")
    return root


def _quiet(message: str) -> None:
    pass


# ---------------------------------------------------------------- units, paths, dedup


def test_servo_units_to_radians() -> None:
    assert units_to_radians(512) == pytest.approx(math.pi / 4)
    assert units_to_radians(32) == pytest.approx(math.pi / 64)
    assert units_to_radians(-4096) == pytest.approx(-2 * math.pi)
    assert units_to_radians(256, units_per_turn=1024) == pytest.approx(math.pi / 2)


def test_safe_join_refuses_escapes(tmp_path: Path) -> None:
    assert safe_join(tmp_path, "a/./b/../c.png", "x") == tmp_path / "a" / "c.png"
    assert safe_join(tmp_path, "../t2/f.png", "x", base="t1") == tmp_path / "t2" / "f.png"
    for bad, match in (("/etc/passwd", "absolute"), ("C:\\x.png", "absolute"),
                       ("../outside", "outside"), ("a/../../b", "outside"), ("", "empty")):
        with pytest.raises(InputError, match=match):
            safe_join(tmp_path, bad, "manifest line 2")
    with pytest.raises(InputError, match="outside"):
        safe_join(tmp_path, "../../x.png", "frames.csv", base="t1")


def test_first_at_each_angle() -> None:
    track = np.array([0, 0, 0, 1, 1])
    angle = np.array([0.5, 0.1, 0.5, 0.5, 0.2], dtype=np.float32)
    assert first_at_each_angle(track, angle, "first", str).tolist() == [1, 1, 0, 1, 1]
    with pytest.raises(InputError, match="track T0: two frames"):
        first_at_each_angle(track, angle, "error", lambda t: f"T{t}")


# ---------------------------------------------------------------- frames folders


def test_paper_split_counts_per_object_and_seed(tmp_path: Path) -> None:
    root = _write_germs(tmp_path / "g")
    arrays = import_germs_frames(root, image_size=4, seed=1)
    assert arrays.class_names == ["germ0", "germ1", "germ2"]
    assert arrays.num_tracks == 30 and arrays.num_frames == 90
    train = Counter(zip(arrays.track_label[arrays.track_split == "train"].tolist(),
                        arrays.track_session[arrays.track_split == "train"].tolist(), strict=True))
    assert train == {(o, "day1"): 3 for o in range(3)} | {(o, "day2"): 2 for o in range(3)}
    again = import_germs_frames(root, image_size=4, seed=1)
    other = import_germs_frames(root, image_size=4, seed=2)
    assert again.track_split.tolist() == arrays.track_split.tolist()
    assert other.track_split.tolist() != arrays.track_split.tolist()
    np.testing.assert_allclose(arrays.frame_angle[:3], [-math.pi / 4, 0, math.pi / 4], rtol=1e-6)
    assert arrays.images.shape == (90, 4, 4, 3)
    assert arrays.source["split"] == "paper" and arrays.source["seed"] == 1
    write_store(tmp_path / "g.h5", arrays)


def test_small_sessions_keep_a_test_track(tmp_path: Path) -> None:
    warnings: list[str] = []
    arrays = import_germs_frames(_write_germs(tmp_path / "g", objects=1, day1=2, day2=1),
                                 image_size=4, warn=warnings.append)
    assert arrays.track_split.tolist().count("train") == 1  # 1 of 2 day1, 0 of 1 day2
    assert len(warnings) == 2


def test_split_column_and_units_parameter(tmp_path: Path) -> None:
    root = _write_germs(tmp_path / "g", objects=2, day1=2, day2=2, split=True)
    arrays = import_germs_frames(root, image_size=4, units_per_turn=1024)
    assert arrays.track_split.tolist() == ["train", "test"] * 4
    assert arrays.source["split"] == "manifest"
    np.testing.assert_allclose(arrays.frame_angle[:3], [-math.pi, 0, math.pi], rtol=1e-6)


def test_duplicate_joint_positions(tmp_path: Path) -> None:
    root = _write_germs(tmp_path / "g", objects=1, day1=2, day2=0, split=True)
    _write_track(root, "day1/germ0_1", [0, 100, 100, 200], value=50)
    warnings: list[str] = []
    arrays = import_germs_frames(root, image_size=4, warn=warnings.append)
    assert np.bincount(arrays.frame_track).tolist() == [3, 3]
    assert arrays.images[arrays.frame_track == 1][:, 0, 0, 0].tolist() == [50, 51, 53]
    assert arrays.source["dropped_duplicate_frames"] == 1
    assert "dropped 1 frame" in warnings[0]
    with pytest.raises(InputError, match="track 'day1/germ0_1': two frames"):
        import_germs_frames(root, image_size=4, duplicates="error")


def test_manifest_paths_must_stay_inside(tmp_path: Path) -> None:
    root = _write_germs(tmp_path / "g", objects=1, day1=1, day2=0, split=True)
    header = "track,object,arm,session,split"
    for track in ("../elsewhere", "/abs/track"):
        (root / "manifest.csv").write_text(f"{header}\n{track},g,left,d,train\n")
        with pytest.raises(InputError, match=r"absolute|outside"):
            import_germs_frames(root)
    (root / "manifest.csv").write_text(f"{header}\nday1/germ0_0,g,left,d,train\n")
    (root / "day1/germ0_0/frames.csv").write_text("file,joint\n../../../secret.png,0\n")
    with pytest.raises(InputError, match=r"frames\.csv line 2.*outside"):
        import_germs_frames(root)


def test_bad_manifests(tmp_path: Path) -> None:
    root = _write_germs(tmp_path / "g", objects=1, day1=2, day2=0)
    manifest = root / "manifest.csv"
    cases = {
        "track,object,arm\nx,g,left\n": "missing column",
        "track,object,arm,session\n": "no rows",
        "track,object,arm,session\nday1/germ0_0,g,middle,day1\n": "arm 'middle'",
        "track,object,arm,session\nday1/germ0_0,g,left,monday\n": "name the sessions day1/day2",
        "track,object,arm,session,split\nday1/germ0_0,g,left,day1,val\n": "split 'val'",
        "track,object,arm,session\nday1/germ0_0,g,left,day1\nday1/germ0_0,g,left,day1\n":
            "listed twice",
        "track,object,arm,session\nday1/nothing,g,left,day1\n": "frames.csv: no such file",
    }
    for text, match in cases.items():
        manifest.write_text(text)
        with pytest.raises(InputError, match=match):
            import_germs_frames(root, warn=_quiet)
    manifest.write_text("track,object,arm,session\nday1/germ0_0,g,left,day1\n")
    (root / "day1/germ0_0/frames.csv").write_text("file,joint\nf000.png,abc\n")
    with pytest.raises(InputError, match="joint 'abc' is not a number"):
        import_germs_frames(root, warn=_quiet)
    (root / "day1/germ0_0/frames.csv").write_text("file,joint\nmissing.png,0\n")
    with pytest.raises(InputError, match=r"missing\.png: no such image file"):
        import_germs_frames(root, warn=_quiet)
    with pytest.raises(InputError, match="no such folder"):
        import_germs_frames(tmp_path / "nowhere")


def test_cli_germs_frames(tmp_path: Path, capsys) -> None:
    root = _write_germs(tmp_path / "g", objects=2)
    out = tmp_path / "g.h5"
    assert main(["data", "germs-frames", str(root), str(out), "--image-size", "8",
                 "--seed", "3"]) == 0
    with TrackStore(out) as store:
        assert store.image_shape == (8, 8, 3) and store.arrays.num_tracks == 20
    (root / "manifest.csv").write_text("track,object,arm,session\n../x,g,left,day1\n")
    assert main(["data", "germs-frames", str(root), str(tmp_path / "bad.h5")]) == 2
    assert "outside" in capsys.readouterr().err
    assert not (tmp_path / "bad.h5").exists()


# ---------------------------------------------------------------- belief pickles

OBJ2LABEL = {"germA": 0, "germB": 1, "germC": 2}


def _pickle(path: Path, x, p, y, t, obj2label=OBJ2LABEL) -> Path:
    with open(path, "wb") as f:
        pickle.dump((np.asarray(x), np.asarray(p), np.asarray(y), np.asarray(t), obj2label), f)
    return path


def _two_pickles(tmp_path: Path) -> list[Path]:
    rng = np.random.default_rng(0)
    train = _pickle(tmp_path / "train-left.pickle", rng.uniform(0.1, 5, (5, 3)),
                    [0, 512, 1024, 0, 32], [0, 0, 0, 2, 2], [7, 7, 7, 9, 9])
    test = _pickle(tmp_path / "test-right.pickle", rng.uniform(0.1, 5, (4, 3)),
                   [-512, 0, 100, 200], [1, 1, 2, 2], [7, 7, 8, 8])
    return [train, test]


class _Boom:
    """Unpickling this makes a folder: proof of whether a pickle was loaded."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


def test_beliefs_import(tmp_path: Path) -> None:
    arrays = import_germs_beliefs(_two_pickles(tmp_path), trust_pickle=True)
    assert arrays.class_names == ["germA", "germB", "germC"]
    assert arrays.beliefs.shape == (9, 3) and arrays.beliefs.dtype == np.float32
    np.testing.assert_allclose(arrays.beliefs.sum(axis=1), 1.0, rtol=1e-6)
    assert arrays.num_tracks == 4  # id 7 in both files: two tracks
    assert arrays.track_label.tolist() == [0, 2, 1, 2]
    assert arrays.track_split.tolist() == ["train", "train", "test", "test"]
    assert arrays.track_arm.tolist() == ["left", "left", "right", "right"]
    assert np.bincount(arrays.frame_track).tolist() == [3, 2, 2, 2]
    np.testing.assert_allclose(arrays.frame_angle[:3], [0, math.pi / 4, math.pi / 2], atol=1e-6)
    with TrackStore(write_store(tmp_path / "b.h5", arrays)) as store:
        assert not store.is_image_store and store.num_classes == 3


def test_beliefs_duplicates_and_normalisation(tmp_path: Path) -> None:
    x = np.array([[1.0, 1.0, 2.0], [3.0, 0.0, 1.0], [0.0, 5.0, 0.0]])
    path = _pickle(tmp_path / "train-right.pickle", x, [10, 10, 20], [1, 1, 1], [0, 0, 0])
    warnings: list[str] = []
    arrays = import_germs_beliefs([path], trust_pickle=True, warn=warnings.append)
    np.testing.assert_allclose(arrays.beliefs, [[0.25, 0.25, 0.5], [0, 1, 0]], atol=1e-7)
    assert arrays.source["dropped_duplicate_frames"] == 1 and "dropped 1" in warnings[0]
    with pytest.raises(InputError, match=r"train-right\.pickle track id 0"):
        import_germs_beliefs([path], trust_pickle=True, duplicates="error")


def test_pickle_refused_without_the_flag(tmp_path: Path, capsys) -> None:
    marker = tmp_path / "was-unpickled"
    path = tmp_path / "train-left.pickle"
    path.write_bytes(pickle.dumps(_Boom(str(marker))))
    with pytest.raises(InputError, match="arbitrary code"):
        import_germs_beliefs([path])
    out = tmp_path / "b.h5"
    assert main(["data", "germs-beliefs", str(path), str(out)]) == 2
    assert "--trust-pickle" in capsys.readouterr().err
    assert not marker.exists() and not out.exists()
    with pytest.raises(InputError, match="expected a tuple"):
        read_belief_pickle(path, trust_pickle=True)
    assert marker.exists()  # trusted: it did run


def test_bad_belief_pickles(tmp_path: Path) -> None:
    good_x = np.ones((2, 3))
    cases = [
        ("train-left.pickle", (-good_x, [0, 1], [0, 0], [0, 0]), "finite and >= 0"),
        ("train-left.pickle", (good_x * np.nan, [0, 1], [0, 0], [0, 0]), "finite"),
        ("train-left.pickle", (good_x * 0, [0, 1], [0, 0], [0, 0]), "sums to 0"),
        ("train-left.pickle", (np.ones((2, 4)), [0, 1], [0, 0], [0, 0]), r"expected \(N, 3\)"),
        ("train-left.pickle", (good_x, [0, 1], [0, 1], [0, 0]), "two labels"),
        ("train-left.pickle", (good_x, [0, 1], [0, 5], [0, 1]), "outside 0..2"),
        ("train-left.pickle", (good_x, [0], [0, 0], [0, 0]), "p has 1 entries"),
        ("beliefs.pickle", (good_x, [0, 1], [0, 0], [0, 0]), "cannot tell split and arm"),
    ]
    for name, (x, p, y, t), match in cases:
        path = _pickle(tmp_path / name, x, p, y, t)
        with pytest.raises(InputError, match=match):
            import_germs_beliefs([path], trust_pickle=True)
        path.unlink()
    a = _pickle(tmp_path / "train-left.pickle", good_x, [0, 1], [0, 0], [0, 0])
    renamed = {"x": 0, "y": 1, "z": 2}
    b = _pickle(tmp_path / "test-left.pickle", good_x, [0, 1], [0, 0], [0, 0], renamed)
    with pytest.raises(InputError, match="obj2label"):
        import_germs_beliefs([a, b], trust_pickle=True)
    (tmp_path / "test-right.pickle").write_bytes(b"garbage")
    with pytest.raises(InputError, match="cannot unpickle"):
        import_germs_beliefs([tmp_path / "test-right.pickle"], trust_pickle=True)


def test_cli_germs_beliefs(tmp_path: Path, capsys) -> None:
    files = [str(p) for p in _two_pickles(tmp_path)]
    out = tmp_path / "beliefs.h5"
    assert main(["data", "germs-beliefs", *files, str(out), "--trust-pickle"]) == 0
    assert "3 classes, 4 tracks (2 train, 2 test), 9 frames" in capsys.readouterr().out
    want = import_germs_beliefs(files, trust_pickle=True)  # the store holds what the API gives
    with TrackStore(out, in_memory=True) as store:
        got = store.arrays
        assert got.class_names == want.class_names
        for name in ("frame_track", "frame_angle", "track_label", "track_arm", "track_split",
                     "beliefs"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name), name)
    assert main(["data", "info", str(out)]) == 0
