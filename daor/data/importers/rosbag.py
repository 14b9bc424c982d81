"""Import tracks from ROS bags: ROS 1 (.bag) and ROS 2 (sqlite3 or MCAP), read by `rosbags`.

A bag holds a camera topic (`sensor_msgs/Image`: rgb8, bgr8 or mono8, any size) and a joint
state topic (`sensor_msgs/JointState`). Each image is paired with the joint state nearest in
time (header stamps; the bag's receive time where a stamp is zero) of the named joint; one
further than `tolerance` seconds away is dropped and counted. A bag is one track, or, with
`gap`, several: a new track starts wherever two kept images are more than `gap` seconds
apart. Every image becomes the network's input by `daor.data.store.images.camera_image`. Each bag
gets a label, arm, session and split (`BagLabel`; a CSV maps bag names to them). Nothing is
written until every bag has been read: a bad bag is one error naming it.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from daor.common.errors import InputError
from daor.common.vocabulary import ARMS, SPLITS
from daor.data.importers.germs import Warn, first_at_each_angle, warn_default
from daor.data.importers.germs_frames import read_csv_rows
from daor.data.store.images import camera_image
from daor.data.store.tracks import TrackArrays

IMAGE_TOPIC, JOINT_TOPIC = "/camera/image_raw", "/joint_states"
IMAGE_TYPE, JOINT_TYPE = "sensor_msgs/msg/Image", "sensor_msgs/msg/JointState"


@dataclass(frozen=True)
class BagLabel:
    """What a bag's tracks are: the object's name, the arm, the session and the split."""

    label: str
    arm: str = ARMS[0]
    session: str = ""
    split: str = "train"

    def check(self, where: str) -> None:
        if not self.label:
            raise InputError(f"{where}: empty label")
        if self.arm not in ARMS:
            raise InputError(f"{where}: arm {self.arm!r}, expected one of {list(ARMS)}")
        if self.split not in SPLITS:
            raise InputError(f"{where}: split {self.split!r}, expected one of {list(SPLITS)}")


def read_bag_labels(path: str | os.PathLike[str]) -> dict[str, BagLabel]:
    """bag name (file or folder name) → its BagLabel, from a CSV with the columns bag, label
    and optionally arm, session, split."""
    out = {}
    for line, r in enumerate(read_csv_rows(Path(path), ("bag", "label")), start=2):
        entry = BagLabel(r["label"], r.get("arm") or ARMS[0], r.get("session", ""),
                         r.get("split") or "train")
        entry.check(f"{path} line {line}")
        name = Path(r["bag"]).name
        if name in out:
            raise InputError(f"{path} line {line}: a second row for bag {name!r}")
        out[name] = entry
    return out


def _stamp(msg, received: int) -> int:
    """The message's header stamp in nanoseconds, or the bag's receive time where it is 0."""
    stamp = msg.header.stamp
    ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    return ns if ns else int(received)


def joint_index(names: list[str], joint: str | None) -> int:
    """Where the wrist is in a joint state's names: `joint`, or the only joint named
    (`joint` None or empty); InputError naming the joints otherwise."""
    if not joint:
        if len(names) != 1:
            raise InputError(f"the joint states name {len(names)} joints "
                             f"({', '.join(names) or 'none'}); choose one with `joint`")
        return 0
    if joint not in names:
        raise InputError(f"no joint {joint!r} in the joint states "
                         f"(they name {', '.join(names) or 'none'})")
    return names.index(joint)


def read_bag(bag: Path, image_topic: str, joint_topic: str, joint: str | None,
             image_size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(image times ns, images (N, S, S, 3), joint times ns, joint angles) of one bag."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    images, image_times, joint_times, angles = [], [], [], []
    try:
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
            topics = {c.topic for c in reader.connections}
            for topic in (image_topic, joint_topic):
                if topic not in topics:
                    raise InputError(f"{bag}: no topic {topic} (it has "
                                     f"{', '.join(sorted(topics)) or 'none'})")
            wanted = [c for c in reader.connections if c.topic in (image_topic, joint_topic)]
            for c in wanted:
                expected = IMAGE_TYPE if c.topic == image_topic else JOINT_TYPE
                if c.msgtype != expected:
                    raise InputError(f"{bag}: topic {c.topic} carries {c.msgtype}, not "
                                     f"{expected}")
            for connection, received, raw in reader.messages(connections=wanted):
                msg = reader.deserialize(raw, connection.msgtype)
                if connection.topic == joint_topic:  # each state names its own joints
                    try:
                        index = joint_index(list(msg.name), joint)
                    except InputError as err:
                        raise InputError(f"{bag}: {err}") from None
                    stamp = _stamp(msg, received)
                    if len(msg.position) != len(msg.name):
                        raise InputError(f"{bag}: the joint state at {stamp / 1e9:.3f} s has "
                                         f"{len(msg.name)} names and {len(msg.position)} "
                                         "positions")
                    angle = float(msg.position[index])
                    if not math.isfinite(angle):
                        raise InputError(f"{bag}: the joint state at {stamp / 1e9:.3f} s puts "
                                         f"the wrist at {angle}")
                    joint_times.append(stamp)
                    angles.append(angle)
                else:
                    image_times.append(_stamp(msg, received))
                    try:
                        images.append(camera_image(msg.data, int(msg.height), int(msg.width),
                                                   str(msg.encoding), image_size,
                                                   int(msg.step)))
                    except InputError as err:
                        raise InputError(f"{bag}: {err}") from None
    except InputError:
        raise
    except Exception as err:  # rosbags raises many kinds on a damaged or foreign file
        raise InputError(f"{bag}: not a readable ROS bag ({type(err).__name__}: {err})") from None
    if not images:
        raise InputError(f"{bag}: no images on {image_topic}")
    if not angles:
        raise InputError(f"{bag}: no joint states on {joint_topic}")
    return (np.asarray(image_times, np.int64), np.stack(images),
            np.asarray(joint_times, np.int64), np.asarray(angles, np.float64))


def pair_nearest(image_times: np.ndarray, joint_times: np.ndarray, angles: np.ndarray,
                 tolerance_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """(kept images mask, their joint angles): each image's nearest joint state in time, kept
    where it lies within `tolerance_ns`."""
    order = np.argsort(joint_times, kind="stable")
    times, values = joint_times[order], angles[order]
    after = np.clip(np.searchsorted(times, image_times), 0, len(times) - 1)
    before = np.clip(after - 1, 0, len(times) - 1)
    nearer = np.where(np.abs(times[before] - image_times) <= np.abs(times[after] - image_times),
                      before, after)
    keep = np.abs(times[nearer] - image_times) <= tolerance_ns
    return keep, values[nearer][keep]


def import_rosbags(
    bags: list[str | os.PathLike[str]],
    labels: list[BagLabel],
    image_topic: str = IMAGE_TOPIC,
    joint_topic: str = JOINT_TOPIC,
    joint: str | None = None,
    image_size: int = 64,
    tolerance: float = 0.05,
    gap: float | None = None,
    warn: Warn | None = None,
) -> TrackArrays:
    """Store arrays of the tracks in `bags`, `labels[i]` for bag i."""
    warn = warn or warn_default
    if len(labels) != len(bags):
        raise InputError(f"{len(bags)} bags but {len(labels)} labels: give one per bag")
    if not tolerance >= 0:
        raise InputError(f"`tolerance` must be at least 0 seconds, got {tolerance}")
    if gap is not None and not gap > 0:
        raise InputError(f"`gap` must be positive seconds, got {gap}")
    track_meta: list[tuple[BagLabel, str]] = []
    images, frame_track, frame_angle = [], [], []
    dropped = 0
    for bag, label in zip(bags, labels, strict=True):
        path = Path(bag)
        label.check(str(path))
        times, pixels, joint_times, angles = read_bag(path, image_topic, joint_topic, joint,
                                                      image_size)
        keep, paired = pair_nearest(times, joint_times, angles, int(tolerance * 1e9))
        dropped += int((~keep).sum())
        if not keep.any():
            raise InputError(f"{path}: no image has a joint state within {tolerance} s")
        times, pixels = times[keep], pixels[keep]
        order = np.argsort(times, kind="stable")
        times, pixels, paired = times[order], pixels[order], paired[order]
        cuts = np.zeros(len(times), dtype=np.int64)
        if gap is not None:
            cuts[1:] = np.cumsum(np.diff(times) > gap * 1e9)
        for part in range(int(cuts[-1]) + 1):
            chosen = cuts == part
            track = len(track_meta)
            name = path.name if cuts[-1] == 0 else f"{path.name}#{part}"
            track_meta.append((label, name))
            images.append(pixels[chosen])
            frame_track.append(np.full(int(chosen.sum()), track, dtype=np.int32))
            frame_angle.append(paired[chosen].astype(np.float32))
    if dropped:
        warn(f"dropped {dropped} image(s) with no joint state within {tolerance} s")
    frame_track_a, frame_angle_a = np.concatenate(frame_track), np.concatenate(frame_angle)
    keep = first_at_each_angle(frame_track_a, frame_angle_a, "first",
                               lambda t: repr(track_meta[t][1]))
    repeated = int((~keep).sum())
    if repeated:
        warn(f"dropped {repeated} image(s) at a joint angle already seen in their track")
    class_names = sorted({m.label for m, _ in track_meta})
    index = {n: i for i, n in enumerate(class_names)}
    return TrackArrays(
        class_names=class_names,
        frame_track=frame_track_a[keep],
        frame_angle=frame_angle_a[keep],
        track_label=np.array([index[m.label] for m, _ in track_meta], dtype=np.int32),
        track_arm=np.array([m.arm for m, _ in track_meta]),
        track_session=np.array([m.session or Path(n).stem.split("#")[0] for m, n in track_meta]),
        track_split=np.array([m.split for m, _ in track_meta]),
        images=np.concatenate(images)[keep],
        source={"importer": "rosbag", "bags": [str(Path(b).resolve()) for b in bags],
                "image_topic": image_topic, "joint_topic": joint_topic, "joint": joint,
                "image_size": int(image_size), "tolerance_s": tolerance, "gap_s": gap,
                "dropped_unpaired_images": dropped, "dropped_repeated_angles": repeated,
                "track_names": [n for _, n in track_meta]},
    )
