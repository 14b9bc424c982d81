"""`daor data sim`, `daor data sheet` and `daor data views`."""

from __future__ import annotations

import argparse
import json
import time

from daor.cli.deprecated import DeprecatedFlag
from daor.common.vocabulary import ARMS


def _by_preset(name: str) -> str:
    """'(default: the preset's: tiny 6, small 20, paper 136)' for a SimConfig field."""
    from daor.data.sim.config import PRESETS

    values = ", ".join(f"{p} {getattr(c, name)}" for p, c in PRESETS.items())
    return f"(default: the preset's: {values})"


def register(commands: argparse._SubParsersAction) -> None:
    """Add this group's commands to `daor data`."""
    from daor.data.sim.config import PRESETS

    sim = commands.add_parser("sim", help="render a GERMS-like store with the built-in simulator")
    sim.add_argument("out", help="output store (.h5)")
    sim.add_argument("--preset", choices=sorted(PRESETS), default="small",
                     help="size of the store (default small)")
    sim.add_argument("--seed", type=int, default=0,
                     help="fixes every random choice of the store (default 0)")
    sim.add_argument("--objects", type=int,
                     help=f"number of objects (classes) {_by_preset('num_objects')}")
    sim.add_argument("--families", type=int,
                     help="confusable families (default: the preset's; fewer if --objects is "
                     "small)")
    sim.add_argument("--family-size", type=int,
                     help=f"members per family {_by_preset('family_size')}")
    sim.add_argument("--frames", type=int, help=f"mean frames per track {_by_preset('frames')}")
    sim.add_argument("--frames-std", type=float,
                     help=f"spread of frames per track {_by_preset('frames_std')}")
    sim.add_argument("--image-size", type=int, help="image side in pixels (default 64)")
    sim.add_argument("--day2-tracks", type=int, help="day-2 tracks per object (default 4)")
    sim.add_argument("--occlusion", type=float,
                     help="chance that a frame has something in front of the object "
                     f"{_by_preset('occlusion')}")
    sim.add_argument("--occlusion-frames", type=float,
                     help="mean frames an occluder, or its absence, lasts (default 1: drawn "
                          "afresh for every frame)")
    sim.add_argument("--workers", type=int, help="processes (default: one per CPU core)")
    sim.add_argument("--no-progress", action="store_true", help="no progress bar")
    sim.add_argument("--quiet", action=DeprecatedFlag, new="--no-progress", dest="no_progress",
                     nargs=0, default=False, help=argparse.SUPPRESS)
    sim.set_defaults(func=run_sim)

    sheet = commands.add_parser("sheet", help="draw a contact sheet of a few tracks (PNG)")
    sheet.add_argument("store")
    sheet.add_argument("--out", required=True, help="output image (.png)")
    sheet.add_argument("--tracks", type=int, default=6, help="rows (default 6)")
    sheet.add_argument("--frames", type=int, default=8, help="columns (default 8)")
    sheet.add_argument("--seed", type=int, default=0, help="which tracks (default 0)")
    sheet.set_defaults(func=run_sheet)

    views = commands.add_parser(
        "views", help="how informative each view is: nearest-neighbour accuracy per angle bin")
    views.add_argument("store")
    views.add_argument("--bins", type=int, default=12, help="angle bins over 180° (default 12)")
    views.add_argument("--arm", choices=ARMS, help="only this arm's tracks (default: both)")
    views.add_argument("--json", action="store_true", help="print JSON instead of a table")
    views.set_defaults(func=run_views)


def _sim_config(args: argparse.Namespace):
    from daor.data.sim.config import PRESETS, config_from

    families = args.families
    if families is None and args.objects is not None:
        base = PRESETS[args.preset]
        size = args.family_size or base.family_size
        families = min(base.num_families, args.objects // size)
    return config_from(
        args.preset, num_objects=args.objects, num_families=families,
        family_size=args.family_size, frames=args.frames, frames_std=args.frames_std,
        image_size=args.image_size, day2_tracks=args.day2_tracks, occlusion=args.occlusion,
        occlusion_frames=args.occlusion_frames,
    )


def run_sim(args: argparse.Namespace) -> int:
    from daor.common.checks import check_count
    from daor.common.output_paths import check_output_file
    from daor.data.sim.simulate import default_workers, simulate
    from daor.data.store.tracks import write_store

    check_output_file(args.out)
    cfg = _sim_config(args)
    workers = default_workers() if args.workers is None else args.workers
    check_count(workers, "workers", minimum=1)
    begin = time.perf_counter()
    arrays = simulate(cfg, seed=args.seed, workers=workers, progress=not args.no_progress,
                      preset=args.preset)
    path = write_store(args.out, arrays)
    seconds = time.perf_counter() - begin
    print(f"wrote {path}: {len(arrays.class_names)} classes, {arrays.num_tracks} tracks, "
          f"{arrays.num_frames} frames in {seconds:.1f} s ({workers} workers)")
    return 0


def run_sheet(args: argparse.Namespace) -> int:
    from daor.common.output_paths import check_output_file
    from daor.data.analyses.sheet import make_sheet

    check_output_file(args.out, "out")
    path = make_sheet(args.store, args.out, tracks=args.tracks, frames=args.frames, seed=args.seed)
    print(f"wrote {path}")
    return 0


def run_views(args: argparse.Namespace) -> int:
    from daor.data.analyses.informativeness import format_informativeness, view_informativeness
    from daor.env.actions import PAPER_ACTIONS
    from daor.env.transitions import transition_table

    def turns(frame_track, frame_angle):
        return transition_table(frame_track, frame_angle, PAPER_ACTIONS)

    result = view_informativeness(args.store, arm=args.arm, bins=args.bins, turns=turns)
    print(json.dumps(result, indent=2) if args.json else format_informativeness(result))
    return 0
