"""`daor data coil100`, `germs-frames`, `folder` and `germs-beliefs`: the importers."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from daor.common.checks import check_count
from daor.common.output_paths import check_output_file
from daor.common.vocabulary import ARMS
from daor.data.store.tracks import TrackArrays, write_store


def _warn(message: str) -> None:
    sys.stderr.write(f"daor: warning: {message}\n")


def _add_common(p: argparse.ArgumentParser, images: bool) -> None:
    p.add_argument("out", metavar="OUT", help="output store (.h5)")
    if images:
        p.add_argument("--image-size", type=int, default=64, help="square image side (default 64)")
        p.add_argument("--workers", type=int, default=None,
                       help="processes loading images (default: CPUs, at most 8)")


def _add_germs_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--units-per-turn", type=float, default=4096.0,
                   help="servo units per full turn of the joint (default 4096)")
    p.add_argument("--duplicates", choices=("first", "error"), default="first",
                   help="frames of a track at the same joint position: keep the first "
                        "(default) or stop with an error naming the track")


def register(commands: argparse._SubParsersAction) -> None:
    """Add this group's commands to `daor data`."""
    coil = commands.add_parser("coil100", help="import COIL-100 (100 turntable objects)")
    coil.add_argument("dir", metavar="DIR", help="folder of obj<N>__<deg>.png views")
    _add_common(coil, images=True)
    coil.add_argument("--train-every", type=int, default=60, metavar="DEG",
                      help="training views every DEG degrees, the rest test (default 60)")
    coil.add_argument("--train-offset", type=int, default=0, metavar="DEG",
                      help="angle of the first training view (default 0)")
    coil.add_argument("--second-train-offset", type=int, default=None, metavar="DEG",
                      help="views at DEG + k * --train-every form a second training track, "
                           "which training can hold out for validation (default: none)")
    coil.add_argument("--arm", choices=ARMS, default=ARMS[0],
                      help="arm recorded for every track (default left)")
    coil.add_argument("--occlusion", type=float, default=0.0, metavar="P",
                      help="chance that a frame gets a grey disc over the object, drawn afresh "
                           "per frame (default 0: the images as recorded)")
    coil.add_argument("--occluder-radius", type=float, default=0.3, metavar="R",
                      help="the disc's radius as a fraction of the image side (default 0.3)")
    coil.add_argument("--seed", type=int, default=0, help="places the discs (default 0)")
    coil.set_defaults(func=run_coil100, flag_names={"train_every_deg": "--train-every",
                                                   "train_offset_deg": "--train-offset"})

    frames = commands.add_parser("germs-frames", help="import GERMS frames extracted from videos")
    frames.add_argument("dir", metavar="DIR", help="folder with manifest.csv and the track folders")
    _add_common(frames, images=True)
    _add_germs_common(frames)
    frames.add_argument("--seed", type=int, default=0,
                        help="seed of the paper's split when the manifest has no split column")
    frames.set_defaults(func=run_germs_frames)

    folder = commands.add_parser(
        "folder", help="import a folder of images described by one CSV (your own captures)")
    folder.add_argument("dir", metavar="DIR",
                        help="folder with frames.csv (path, label, track, arm, session, split, "
                             "angle in radians) and the images")
    _add_common(folder, images=True)
    folder.add_argument("--csv", default="frames.csv", help="the CSV's name in DIR")
    folder.add_argument("--duplicates", choices=("first", "error"), default="first",
                        help="frames of a track at the same angle: keep the first (default) "
                             "or stop with an error naming the track")
    folder.set_defaults(func=run_folder)

    bag = commands.add_parser("rosbag", help="import tracks from ROS 1 and ROS 2 bags "
                              "(sqlite3, MCAP); needs the ros extra's rosbags")
    bag.add_argument("bags", nargs="+", metavar="BAG", help="a .bag file or a ROS 2 bag folder")
    _add_common(bag, images=True)
    bag.add_argument("--image-topic", default="/camera/image_raw",
                     help="sensor_msgs/Image topic (default /camera/image_raw)")
    bag.add_argument("--joint-topic", default="/joint_states",
                     help="sensor_msgs/JointState topic (default /joint_states)")
    bag.add_argument("--joint", default=None,
                     help="the wrist joint's name (default: the only joint the states name)")
    bag.add_argument("--label", action="append", default=None,
                     help="the object in a bag, once per bag in order (default: none; "
                     "--labels instead)")
    bag.add_argument("--labels", default=None, metavar="CSV",
                     help="bag, label[, arm, session, split] per row, instead of --label "
                     "(default: none)")
    bag.add_argument("--arm", choices=ARMS, default=ARMS[0], help="arm, with --label")
    bag.add_argument("--session", default="", help="session, with --label (default: bag name)")
    bag.add_argument("--split", choices=("train", "test"), default="train",
                     help="split, with --label (default train)")
    bag.add_argument("--tolerance", type=float, default=0.05, metavar="SECONDS",
                     help="largest time from an image to its joint state (default 0.05)")
    bag.add_argument("--gap", type=float, default=None, metavar="SECONDS",
                     help="start a new track where images are further apart than this "
                     "(default: one track per bag)")
    bag.set_defaults(func=run_rosbag)

    beliefs = commands.add_parser(
        "germs-beliefs", help="import the GERMS baseline's per-frame belief pickles"
    )
    beliefs.add_argument("files", nargs="+", metavar="FILE",
                         help="pickles named like train-left.pickle, test-right.pickle")
    _add_common(beliefs, images=False)
    _add_germs_common(beliefs)
    beliefs.add_argument("--trust-pickle", action="store_true",
                         help="allow unpickling (it can run code): only for files you trust")
    beliefs.set_defaults(func=run_germs_beliefs)


def _report(path: Path, arrays: TrackArrays, seconds: float, extra: str = "") -> None:
    splits = {s: int((arrays.track_split == s).sum()) for s in ("train", "test")}
    print(
        f"wrote {path}: {len(arrays.class_names)} classes, {arrays.num_tracks} tracks "
        f"({splits['train']} train, {splits['test']} test), {arrays.num_frames} frames "
        f"in {seconds:.1f} s{extra}"
    )


def run_coil100(args: argparse.Namespace) -> int:
    from daor.data.importers.coil100 import import_coil100, single_view_nn_accuracy

    check_output_file(args.out)
    start = time.perf_counter()
    arrays = import_coil100(args.dir, train_every_deg=args.train_every,
                            train_offset_deg=args.train_offset, image_size=args.image_size,
                            arm=args.arm, workers=args.workers, warn=_warn,
                            second_train_offset_deg=args.second_train_offset,
                            occlusion=args.occlusion, occluder_radius=args.occluder_radius,
                            seed=args.seed)
    seconds = time.perf_counter() - start
    nn = single_view_nn_accuracy(arrays, size=min(32, args.image_size))
    arrays.source["single_view_nn_accuracy"] = round(nn, 4)
    path = write_store(args.out, arrays)
    _report(path, arrays, seconds, f"; single-view 1-NN accuracy {100 * nn:.1f} %")
    return 0


def run_germs_frames(args: argparse.Namespace) -> int:
    from daor.data.importers.germs_frames import import_germs_frames

    check_output_file(args.out)
    start = time.perf_counter()
    arrays = import_germs_frames(args.dir, units_per_turn=args.units_per_turn, seed=args.seed,
                                 image_size=args.image_size, duplicates=args.duplicates,
                                 workers=args.workers, warn=_warn)
    _report(write_store(args.out, arrays), arrays, time.perf_counter() - start)
    return 0


def run_folder(args: argparse.Namespace) -> int:
    from daor.data.importers.folder import import_folder

    check_output_file(args.out)
    check_count(args.image_size, "image_size", minimum=1)
    start = time.perf_counter()
    arrays = import_folder(args.dir, image_size=args.image_size, duplicates=args.duplicates,
                           workers=args.workers, warn=_warn, csv_name=args.csv)
    _report(write_store(args.out, arrays), arrays, time.perf_counter() - start)
    return 0


def run_rosbag(args: argparse.Namespace) -> int:
    from daor.common.errors import InputError

    try:
        import rosbags  # noqa: F401

        from daor.data.importers.rosbag import BagLabel, import_rosbags, read_bag_labels
    except ModuleNotFoundError:
        raise InputError("`daor data rosbag` needs rosbags: pip install \"daor[ros]\"") from None
    check_output_file(args.out)
    check_count(args.image_size, "image_size", minimum=1)
    if (args.label is None) == (args.labels is None):
        raise InputError("give either --label (once per bag) or --labels CSV")
    if args.labels is not None:
        table = read_bag_labels(args.labels)
        missing = [b for b in args.bags if Path(b).name not in table]
        if missing:
            raise InputError(f"{args.labels}: no row for bag {Path(missing[0]).name!r}")
        labels = [table[Path(b).name] for b in args.bags]
        unknown = sorted(set(table) - {Path(b).name for b in args.bags})
        if unknown:
            _warn(f"{args.labels} names bag(s) not given here, ignored: {', '.join(unknown)}")
    else:
        labels = [BagLabel(name, args.arm, args.session, args.split) for name in args.label]
    start = time.perf_counter()
    arrays = import_rosbags(args.bags, labels, args.image_topic, args.joint_topic, args.joint,
                            args.image_size, args.tolerance, args.gap, warn=_warn)
    _report(write_store(args.out, arrays), arrays, time.perf_counter() - start)
    return 0


def run_germs_beliefs(args: argparse.Namespace) -> int:
    from daor.data.importers.germs_beliefs import import_germs_beliefs

    check_output_file(args.out)
    start = time.perf_counter()
    arrays = import_germs_beliefs(args.files, trust_pickle=args.trust_pickle,
                                  units_per_turn=args.units_per_turn,
                                  duplicates=args.duplicates, warn=_warn)
    _report(write_store(args.out, arrays), arrays, time.perf_counter() - start)
    return 0
