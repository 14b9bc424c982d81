"""Users' own recordings: a folder of images with one CSV, and ROS 1 / ROS 2 (sqlite3, MCAP)
bags written here with `rosbags`. Known tracks, angles, labels and pixels come back; bad
inputs get one line, exit 2, and no store."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from test_bad_input import assert_bad_input

from daor.cli import main
from daor.data.store.images import camera_image
from daor.data.store.tracks import TrackStore

rosbags = pytest.importorskip("rosbags", reason="the ros extra (rosbags) is not installed")


# ---------------------------------------------------------------- camera frames


def test_camera_frames_become_the_network_input() -> None:
    rgb = np.zeros((2, 3, 3), np.uint8)
    rgb[..., 0] = 200  # red
    assert (camera_image(rgb.tobytes(), 2, 3, "rgb8", 4)[..., 0] == 200).all()
    bgr = camera_image(rgb.tobytes(), 2, 3, "bgr8", 4)  # the same bytes read as BGR: blue
    assert (bgr[..., 2] == 200).all() and (bgr[..., 0] == 0).all()
    mono = camera_image(bytes([50] * 6), 2, 3, "mono8", 4)
    assert mono.shape == (4, 4, 3) and (mono == 50).all()
    padded = camera_image(bytes([9, 9, 9, 0, 9, 9, 9, 0]), 2, 3, "mono8", 3, step=4)  # row padding
    assert (padded == 9).all()
    with pytest.raises(Exception, match="not supported"):
        camera_image(b"", 1, 1, "yuv422", 4)
    with pytest.raises(Exception, match="needs 6 bytes"):
        camera_image(bytes(5), 2, 3, "mono8", 4)


# ---------------------------------------------------------------- a folder and a CSV


def write_folder(root: Path, rows: list[dict] | None = None) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    if rows is None:
        rows = []
        for obj, label in enumerate(("cup", "ball")):
            for split in ("train", "test"):
                for k in range(3):
                    name = f"{label}-{split}-{k}.png"
                    Image.fromarray(np.full((10, 8, 3), 40 * obj + 10 * k, np.uint8)).save(
                        root / name)
                    rows.append({"path": name, "label": label, "track": f"{label}-{split}",
                                 "arm": "left", "session": "s1", "split": split,
                                 "angle": 0.5 * (2 - k)})
    with open(root / "frames.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return root


def test_folder_import_gives_the_tracks_of_its_csv(tmp_path: Path) -> None:
    folder = write_folder(tmp_path / "captures")
    assert main(["data", "folder", str(folder), str(tmp_path / "own.h5"), "--image-size",
                 "16", "--workers", "1"]) == 0
    with TrackStore(tmp_path / "own.h5", in_memory=True) as store:
        a = store.arrays
        assert store.class_names == ["ball", "cup"]  # sorted labels
        assert a.track_label.tolist() == [1, 1, 0, 0] and a.track_split.tolist() == [
            "train", "test", "train", "test"]
        assert a.frame_angle[a.frame_track == 0].tolist() == [1.0, 0.5, 0.0]
        images = store.images()
        assert images.shape == (12, 16, 16, 3)
        assert images[2].min() == images[2].max() == 20  # cup, train, k = 2, resized


@pytest.mark.parametrize(("edit", "words"), [
    (lambda rows: [r.pop("angle") for r in rows], ("missing column", "angle")),
    (lambda rows: rows[1].update(label="ball"), ("line 3", "track 'cup-train'", "label")),
    (lambda rows: rows[0].update(path="../outside.png"), ("outside",)),
    (lambda rows: rows[0].update(arm="middle"), ("line 2", "arm 'middle'")),
    (lambda rows: rows[0].update(angle="north"), ("line 2", "angle 'north'")),
    (lambda rows: rows[0].update(path="missing.png"), ("missing.png", "no such image")),
])
def test_a_bad_folder_is_one_line_and_no_store(edit, words, tmp_path: Path, capsys) -> None:
    folder = write_folder(tmp_path / "captures")
    with open(folder / "frames.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    edit(rows)
    write_folder(folder, rows)
    assert_bad_input(["data", "folder", str(folder), str(tmp_path / "own.h5"), "--workers",
                      "1"], words, capsys, tmp_path)


# ---------------------------------------------------------------- ROS bags


def _types(ros1: bool):
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_KILTED)


def write_bag(path: Path, kind: str, frames: int = 4, encoding: str = "rgb8",
              joints: tuple[str, ...] = ("wrist", "elbow"), skew_ns: int = 1_000_000,
              gap_after: int | None = None, image_topic: str = "/camera/image_raw",
              base: int = 5) -> Path:
    """A bag of `frames` images (frame k: all pixels 20·k + `base`) and joint states (the
    wrist at 0.1·k rad), the states `skew_ns` before each image; `gap_after`: a 10 s pause
    there."""
    ros1 = kind == "ros1"
    ts = _types(ros1)
    image_t, joint_t = ts.types["sensor_msgs/msg/Image"], ts.types["sensor_msgs/msg/JointState"]
    header_t, time_t = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    channels = 1 if encoding == "mono8" else 3

    def header(ns: int, seq: int):
        stamp = time_t(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        return header_t(seq=seq, stamp=stamp, frame_id="cam") if ros1 else \
            header_t(stamp=stamp, frame_id="cam")

    def serialize(msg, msgtype):
        return ts.serialize_ros1(msg, msgtype) if ros1 else ts.serialize_cdr(msg, msgtype)

    if ros1:
        from rosbags.rosbag1 import Writer
        writer = Writer(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=9, storage_plugin=plugin)
    with writer as w:
        cam = w.add_connection(image_topic, image_t.__msgtype__, typestore=ts)
        js = w.add_connection("/joint_states", joint_t.__msgtype__, typestore=ts)
        t = 1_000_000_000
        for k in range(frames):
            if gap_after is not None and k == gap_after:
                t += 10_000_000_000
            t += 200_000_000
            state = joint_t(header=header(t - skew_ns, k), name=list(joints),
                            position=np.array([0.1 * k] + [9.0] * (len(joints) - 1)),
                            velocity=np.array([], np.float64), effort=np.array([], np.float64))
            w.write(js, t - skew_ns, serialize(state, joint_t.__msgtype__))
            data = np.full(6 * 5 * channels, (20 * k + base) % 256, np.uint8)
            image = image_t(header=header(t, k), height=6, width=5, encoding=encoding,
                            is_bigendian=0, step=5 * channels, data=data)
            w.write(cam, t, serialize(image, image_t.__msgtype__))
    return path


BAG_NAMES = {"ros1": "cup.bag", "sqlite3": "cup_sqlite", "mcap": "cup_mcap"}


@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap"])
def test_bags_import_to_the_expected_tracks(kind: str, tmp_path: Path) -> None:
    write_bag(tmp_path / BAG_NAMES[kind], kind)
    write_bag(tmp_path / f"ball_{kind}", "sqlite3", frames=3, encoding="mono8")
    out = tmp_path / "bags.h5"
    assert main(["data", "rosbag", str(tmp_path / BAG_NAMES[kind]), str(tmp_path / f"ball_{kind}"),
                 str(out), "--joint", "wrist", "--label", "cup", "--label", "ball",
                 "--image-size", "8"]) == 0
    with TrackStore(out, in_memory=True) as store:
        a = store.arrays
        assert store.class_names == ["ball", "cup"] and a.track_label.tolist() == [1, 0]
        np.testing.assert_allclose(a.frame_angle[a.frame_track == 0], [0.0, 0.1, 0.2, 0.3],
                                   atol=1e-6)
        images = store.images()
        assert [int(images[i].mean()) for i in range(4)] == [5, 25, 45, 65]  # paired right
        assert a.track_session.tolist() == [Path(BAG_NAMES[kind]).stem, f"ball_{kind}"]


def test_gaps_split_a_bag_and_far_states_are_dropped(tmp_path: Path, capsys) -> None:
    bag = write_bag(tmp_path / "b", "sqlite3", frames=6, gap_after=3)
    labels = tmp_path / "labels.csv"
    labels.write_text("bag,label,arm,session,split\nb,cup,right,day1,test\n")
    assert main(["data", "rosbag", str(bag), str(tmp_path / "s.h5"), "--joint", "wrist",
                 "--labels", str(labels), "--gap", "2", "--image-size", "8"]) == 0
    with TrackStore(tmp_path / "s.h5", in_memory=True) as store:
        a = store.arrays
        assert np.bincount(a.frame_track).tolist() == [3, 3]
        assert set(a.track_arm) == {"right"} and set(a.track_split) == {"test"}
    skewed = write_bag(tmp_path / "far", "sqlite3", frames=3, skew_ns=100_000_000)
    capsys.readouterr()
    assert main(["data", "rosbag", str(skewed), str(tmp_path / "t.h5"), "--joint", "wrist",
                 "--label", "cup", "--tolerance", "0.5", "--image-size", "8"]) == 0
    assert main(["data", "rosbag", str(skewed), str(tmp_path / "u.h5"), "--joint", "wrist",
                 "--label", "cup", "--tolerance", "0.01", "--image-size", "8"]) == 2
    assert "no image has a joint state within 0.01 s" in capsys.readouterr().err


@pytest.mark.parametrize(("make", "more", "words"), [
    (lambda d: write_bag(d / "b", "sqlite3", image_topic="/other"), [],
     ("no topic /camera/image_raw", "/other")),
    (lambda d: write_bag(d / "b", "mcap"), ["--joint", "ankle"], ("no joint 'ankle'", "wrist")),
    (lambda d: write_bag(d / "b.bag", "ros1"), [], ("2 joints", "--joint")),
    (lambda d: write_bag(d / "b", "sqlite3", encoding="yuv422"), ["--joint", "wrist"],
     ("'yuv422' not supported",)),
    (lambda d: _truncated(write_bag(d / "b.bag", "ros1")), ["--joint", "wrist"],
     ("not a readable ROS bag",)),
    (lambda d: _text(d / "b.bag"), ["--joint", "wrist"], ("not a readable ROS bag",)),
])
def test_a_bad_bag_is_one_line_and_no_store(make, more, words, tmp_path: Path, capsys) -> None:
    bag = make(tmp_path)
    assert_bad_input(["data", "rosbag", str(bag), str(tmp_path / "s.h5"), "--label", "cup",
                      *more], words, capsys, tmp_path)


def _text(path: Path) -> Path:
    path.write_text("not a bag")
    return path


def _truncated(path: Path) -> Path:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def test_labels_must_match_the_bags(tmp_path: Path, capsys) -> None:
    bag = write_bag(tmp_path / "b", "sqlite3")
    assert_bad_input(["data", "rosbag", str(bag), str(tmp_path / "s.h5"), "--joint", "wrist",
                      "--label", "cup", "--label", "ball"], ("1 bags but 2 labels",), capsys,
                     tmp_path)
    assert_bad_input(["data", "rosbag", str(bag), str(tmp_path / "s.h5"), "--joint", "wrist"],
                     ("--label",), capsys, tmp_path)


def _rewrite_csv(folder: Path, text: str) -> None:
    (folder / "frames.csv").write_text(text, encoding="utf-8")


def _csv_text(folder: Path) -> str:
    return (folder / "frames.csv").read_text(encoding="utf-8")


@pytest.mark.parametrize(("edit", "words"), [
    (lambda f: _rewrite_csv(f, _csv_text(f).splitlines()[0] + "\n"), ("no rows",)),
    (lambda f: _rewrite_csv(f, _csv_text(f).replace("angle", "track", 1)),
     ("repeated column", "track")),
    (lambda f: _rewrite_csv(f, _csv_text(f).replace(",0.0\n", ",nan\n", 1)),
     ("angle 'nan' is not finite",)),
    (lambda f: _rewrite_csv(f, _csv_text(f).replace(",0.0\n", ",-inf\n", 1)),
     ("angle '-inf' is not finite",)),
    (lambda f: (f / "cup-train-0.png").write_bytes(b"\x89PNG\r\n\x1a\n not really"),
     ("cup-train-0.png", "not a readable image")),
    (lambda f: (f / "frames.csv").write_bytes(b"\xff\xfe\x00broken"), ("not a readable CSV",)),
])
def test_more_bad_folders_are_one_line_and_no_store(edit, words, tmp_path: Path,
                                                    capsys) -> None:
    folder = write_folder(tmp_path / "captures")
    edit(folder)
    assert_bad_input(["data", "folder", str(folder), str(tmp_path / "own.h5"), "--workers",
                      "1"], words, capsys, tmp_path)


def test_labels_round_trip_and_a_bom_and_mixed_sizes_are_read(tmp_path: Path) -> None:
    """Labels with commas, quotes and non-ASCII come back as written; a CSV with a BOM is
    read; the images of one track may differ in size (each is resized)."""
    folder = write_folder(tmp_path / "captures")
    with open(folder / "frames.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    odd = 'tasse "à café", bleue'
    for r in rows:
        if r["label"] == "cup":
            r["label"] = odd
    Image.fromarray(np.full((30, 41, 3), 7, np.uint8)).save(folder / "cup-train-1.png")
    write_folder(folder, rows)
    (folder / "frames.csv").write_bytes(b"\xef\xbb\xbf" + (folder / "frames.csv").read_bytes())
    assert main(["data", "folder", str(folder), str(tmp_path / "own.h5"), "--image-size", "16",
                 "--workers", "1"]) == 0
    with TrackStore(tmp_path / "own.h5", in_memory=True) as store:
        assert store.class_names == ["ball", odd]
        assert store.images().shape == (12, 16, 16, 3)


def _empty_bag(path: Path) -> Path:
    from rosbags.rosbag2 import Writer

    with Writer(path, version=9):
        pass
    return path


def _string_on_the_image_topic(path: Path) -> Path:
    from rosbags.rosbag2 import Writer

    ts = _types(False)
    string_t, joint_t = ts.types["std_msgs/msg/String"], ts.types["sensor_msgs/msg/JointState"]
    with Writer(path, version=9) as w:
        cam = w.add_connection("/camera/image_raw", string_t.__msgtype__, typestore=ts)
        w.add_connection("/joint_states", joint_t.__msgtype__, typestore=ts)
        w.write(cam, 1, ts.serialize_cdr(string_t(data="not an image"), string_t.__msgtype__))
    return path


def _bag_with_state(path: Path, names: tuple[str, ...], position: list[float]) -> Path:
    """`write_bag`'s bag with one more joint state, of `names` and `position`."""
    from rosbags.rosbag2 import Writer

    ts = _types(False)
    image_t, joint_t = ts.types["sensor_msgs/msg/Image"], ts.types["sensor_msgs/msg/JointState"]
    header_t, time_t = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    with Writer(path, version=9) as w:
        cam = w.add_connection("/camera/image_raw", image_t.__msgtype__, typestore=ts)
        js = w.add_connection("/joint_states", joint_t.__msgtype__, typestore=ts)
        for k, (n, pos) in enumerate([(("wrist",), [0.0]), (names, position)]):
            t = (k + 1) * 10**9
            header = header_t(stamp=time_t(sec=t // 10**9, nanosec=0), frame_id="cam")
            state = joint_t(header=header, name=list(n), position=np.array(pos, np.float64),
                            velocity=np.array([], np.float64), effort=np.array([], np.float64))
            w.write(js, t, ts.serialize_cdr(state, joint_t.__msgtype__))
            image = image_t(header=header, height=2, width=2, encoding="mono8", is_bigendian=0,
                            step=2, data=np.full(4, 9, np.uint8))
            w.write(cam, t, ts.serialize_cdr(image, image_t.__msgtype__))
    return path


@pytest.mark.parametrize(("make", "words"), [
    (lambda d: _empty_bag(d / "b"), ("no topic /camera/image_raw", "it has none")),
    (lambda d: _string_on_the_image_topic(d / "b"),
     ("topic /camera/image_raw carries std_msgs/msg/String", "not sensor_msgs/msg/Image")),
    (lambda d: write_bag(d / "b", "sqlite3", frames=0), ("no images on /camera/image_raw",)),
    (lambda d: _bag_with_state(d / "b", ("wrist", "elbow"), [0.5]),
     ("joint state at 2.000 s has 2 names and 1 positions",)),
    (lambda d: _bag_with_state(d / "b", ("wrist",), [float("nan")]),
     ("joint state at 2.000 s puts the wrist at nan",)),
])
def test_more_bad_bags_are_one_line_and_no_store(make, words, tmp_path: Path, capsys) -> None:
    bag = make(tmp_path)
    assert_bad_input(["data", "rosbag", str(bag), str(tmp_path / "s.h5"), "--label", "cup",
                      "--joint", "wrist"], words, capsys, tmp_path)


def test_images_without_joint_states_and_duplicate_stamps(tmp_path: Path, capsys) -> None:
    """A bag of images alone is refused; images that share a stamp (so a joint angle) are
    one view, the others dropped with a warning; a labels CSV naming a bag not given is
    warned of, and one naming a bag twice refused."""
    from rosbags.rosbag2 import Writer

    ts = _types(False)
    image_t = ts.types["sensor_msgs/msg/Image"]
    with Writer(tmp_path / "alone", version=9) as w:
        w.add_connection("/camera/image_raw", image_t.__msgtype__, typestore=ts)
    assert_bad_input(["data", "rosbag", str(tmp_path / "alone"), str(tmp_path / "s.h5"),
                      "--label", "cup"], ("no topic /joint_states",), capsys, tmp_path)

    bag = write_bag(tmp_path / "b", "sqlite3", frames=3, skew_ns=0)
    twice = write_bag(tmp_path / "twice", "sqlite3", frames=3, skew_ns=0)
    labels = tmp_path / "labels.csv"
    labels.write_text("bag,label\nb,cup\ntwice,ball\nother,cup\n")
    assert main(["data", "rosbag", str(bag), str(twice), str(tmp_path / "ok.h5"), "--joint",
                 "wrist", "--labels", str(labels), "--image-size", "4"]) == 0
    assert "names bag(s) not given here, ignored: other" in capsys.readouterr().err
    with Writer(tmp_path / "dup", version=9) as w:  # two images at 1 s, one at 2 s
        joint_t = ts.types["sensor_msgs/msg/JointState"]
        header_t, time_t = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
        cam = w.add_connection("/camera/image_raw", image_t.__msgtype__, typestore=ts)
        js = w.add_connection("/joint_states", joint_t.__msgtype__, typestore=ts)
        for k, sec in enumerate((1, 1, 2)):
            header = header_t(stamp=time_t(sec=sec, nanosec=0), frame_id="cam")
            if k != 1:
                state = joint_t(header=header, name=["wrist"], position=np.array([0.1 * sec]),
                                velocity=np.array([], np.float64),
                                effort=np.array([], np.float64))
                w.write(js, sec * 10**9 + k, ts.serialize_cdr(state, joint_t.__msgtype__))
            image = image_t(header=header, height=2, width=2, encoding="mono8", is_bigendian=0,
                            step=2, data=np.full(4, 10 * k, np.uint8))
            w.write(cam, sec * 10**9 + k, ts.serialize_cdr(image, image_t.__msgtype__))
    assert main(["data", "rosbag", str(tmp_path / "dup"), str(tmp_path / "dup.h5"),
                 "--label", "cup", "--image-size", "2"]) == 0
    assert "dropped 1 image(s) at a joint angle already seen" in capsys.readouterr().err
    with TrackStore(tmp_path / "dup.h5", in_memory=True) as store:
        assert store.arrays.num_frames == 2
        assert [int(i.mean()) for i in store.images()] == [0, 20]  # the first of the two
    labels.write_text("bag,label\nb,cup\nb,ball\n")
    assert_bad_input(["data", "rosbag", str(bag), str(tmp_path / "s.h5"), "--joint", "wrist",
                      "--labels", str(labels)], ("line 3", "second row for bag 'b'"), capsys,
                     tmp_path)
