"""`daor data toy` and `daor data info`."""

from __future__ import annotations

import argparse
import json

from daor.data.sim.toy import make_toy
from daor.data.store.summary import format_summary, summarize
from daor.data.store.tracks import TrackStore, write_store


def register(commands: argparse._SubParsersAction) -> None:
    toy = commands.add_parser(
        "toy", help="write a tiny synthetic store (for tests and first steps)"
    )
    toy.add_argument("out", help="output store (.h5)")
    toy.add_argument("--seed", type=int, default=0,
                     help="fixes every random choice of the store (default 0)")
    toy.add_argument("--objects", type=int, default=4, help="number of objects (default 4)")
    toy.add_argument("--frames", type=int, default=24, help="frames per track (default 24)")
    toy.add_argument("--image-size", type=int, default=64, help="image side in pixels")
    toy.set_defaults(func=run_toy)

    info = commands.add_parser("info", help="summarise a store (like the paper's Table 1)")
    info.add_argument("store")
    info.add_argument("--json", action="store_true", help="print JSON instead of a table")
    info.set_defaults(func=run_info)


def run_toy(args: argparse.Namespace) -> int:
    from daor.common.output_paths import check_output_file

    check_output_file(args.out)
    from daor.common.checks import check_count

    for name in ("objects", "frames", "image_size"):
        check_count(getattr(args, name), name, minimum=1)
    path = write_store(
        args.out,
        make_toy(
            seed=args.seed,
            num_objects=args.objects,
            frames_per_track=args.frames,
            image_size=args.image_size,
        ),
    )
    print(f"wrote {path}")
    return 0


def run_info(args: argparse.Namespace) -> int:
    with TrackStore(args.store) as store:
        summary = summarize(store)
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    return 0
