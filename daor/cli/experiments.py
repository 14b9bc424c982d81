"""`daor reproduce` (the paper's grid) and `daor demo` (simulate, train, compare, report)."""

from __future__ import annotations

import argparse
from typing import Any

from daor.common.vocabulary import (
    ARMS,
    DAOR,
    POLICIES,
    POLICY_KEYS,
    RANDOM,
    VARIANT_NAMES,
    policy_key,
)
from daor.run.config import PRESETS

#: Training options that the grid sets itself, per run: not for --set.
GRID_FIELDS = ("data", "out", "encoding", "no_revisit", "arm", "seed")


def _add_grid_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seeds", type=int, default=1, help="models per cell (the paper used 10)")
    p.add_argument("--preset", choices=PRESETS, default="quick",
                   help="quick (the two-phase recipe) or paper (Algorithm 1)")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local: one run after another in this process; ray: Ray tasks")
    p.add_argument("--ray-address", default=None, help="a Ray cluster (default: a local Ray)")
    p.add_argument("--iterations", type=int, default=None,
                   help="override the paper preset's Algorithm 1 iterations (default: the "
                   "preset's, 4000)")
    p.add_argument("--batch-size", type=int, default=None,
                   help="override the paper preset's episodes per iteration (default: the "
                   "preset's, 128)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override any training option, e.g. --set gamma=0.8 (default: none)",
    )
    p.add_argument("--threads", type=int, default=0,
                   help="torch CPU threads per run (default: torch's own choice)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def register(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser("reproduce", help="the paper's experiments (Table 3)")
    p.add_argument("--data", required=True, help="track store")
    p.add_argument("--out", required=True, help="experiment directory")
    p.add_argument("--arms", nargs="+", default=list(ARMS), choices=ARMS,
                   help="the arms whose tracks to train and test on")
    p.add_argument("--variants", nargs="+", default=list(VARIANT_NAMES), choices=VARIANT_NAMES,
                   help="the models: NB (Naive Bayes), DR (Dirichlet), DN (Dirichlet, no "
                   "revisits)")
    p.add_argument("--policies", nargs="+", default=list(POLICY_KEYS), choices=POLICY_KEYS,
                   type=policy_key, metavar="POLICY",
                   help="the policies each model is evaluated with, by key or table label ("
                   + ", ".join(f"{k}/{POLICIES[k].label}" for k in POLICY_KEYS)
                   + "); daor and random always, the table's rows and paired differences "
                   "need them (bts plans a policy for every model, the costliest)")
    _add_grid_options(p)
    p.set_defaults(func=run_reproduce)

    d = commands.add_parser("demo", help="simulate a store, train, compare the policies, report")
    d.add_argument("--out", default="daor-demo", help="where everything goes (default daor-demo)")
    d.add_argument("--seed", type=int, default=0,
                   help="the store's seed and the first model's")
    d.add_argument("--arm", choices=ARMS, default=ARMS[0], help="the arm to train and test on")
    d.add_argument("--variants", nargs="+", default=["DN"], choices=VARIANT_NAMES,
                   help="models to train (default DN: the paper's best)")
    _add_grid_options(d)
    d.set_defaults(func=run_demo, seeds=3)


def parse_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """--iterations, --batch-size and --set KEY=VALUE as typed TrainConfig overrides."""
    from daor.cli.deprecated import deprecated_name
    from daor.common.options import parse_assignments
    from daor.run.config import RENAMED, TrainConfig

    out = parse_assignments(args.set, TrainConfig, "--set", forbidden=GRID_FIELDS,
                            renamed=RENAMED,
                            on_renamed=lambda old, new: deprecated_name(f"--set {old}",
                                                                        f"--set {new}"))
    if args.iterations is not None:
        out["iterations"] = args.iterations
    if args.batch_size is not None:
        out["batch_size"] = args.batch_size
    from daor.run.config import preset

    preset(args.preset, data="x", out="x", **out).validate()
    return out


def progress_factory(disable: bool):
    from daor.cli.train import training_bars

    def make(spec):
        return training_bars(f"train {spec.name}", disable)

    return make


def grid_policies(asked: list[str]) -> tuple[str, ...]:
    """The policies asked for, with daor and random, in the grid's order."""
    keep = {DAOR, RANDOM, *asked}
    return tuple(p for p in POLICY_KEYS if p in keep)


def run_reproduce(args: argparse.Namespace) -> int:
    from daor.experiments.reproduce import reproduce

    _, md = reproduce(
        args.data,
        args.out,
        seeds=args.seeds,
        arms=args.arms,
        preset_name=args.preset,
        executor=args.executor,
        ray_address=args.ray_address,
        overrides=parse_overrides(args),
        variants=tuple(args.variants),
        policies=grid_policies(args.policies),
        progress_factory=progress_factory(args.no_progress),
        threads=args.threads,
    )
    print(md)
    print(f"wrote {args.out}/table.md and {args.out}/results.csv")
    return 0


def run_demo(args: argparse.Namespace) -> int:
    from daor.cli.demo import demo

    demo(args.out, seed=args.seed, arm=args.arm, variants=tuple(args.variants),
         seeds=args.seeds, preset_name=args.preset, executor=args.executor,
         ray_address=args.ray_address, overrides=parse_overrides(args),
         progress_factory=progress_factory(args.no_progress), threads=args.threads,
         progress=not args.no_progress)
    return 0
