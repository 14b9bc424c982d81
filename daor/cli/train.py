"""`daor train`: one model by Algorithm 1. Every field of TrainConfig is an option."""

from __future__ import annotations

import argparse
import dataclasses
import sys

from daor.train.config import TrainConfig, preset

_REQUIRED = ("data", "out")
_SHORT_HELP = {"data": "--data", "out": "--out"}


def register(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser(
        "train",
        help="train one model (Algorithm 1)",
        description="Train the DAOR network on the training tracks of one arm. Options left "
        "out take the preset's value.",
    )
    for f in dataclasses.fields(TrainConfig):
        flag = "--" + f.name.replace("_", "-")
        help_text = f.metadata.get("help", "")
        if f.type in ("bool", bool):
            p.add_argument(flag, action="store_true", default=None, help=help_text)
        elif f.name == "lr_milestones":
            p.add_argument(flag, type=int, nargs="*", default=None, help=help_text)
        else:
            kind = {"int": int, "float": float, "str": str}[str(f.type)]
            choices = {"encoding": ("nb", "dirichlet"), "arm": ("left", "right"),
                       "preset": ("quick", "paper"), "optimizer": ("sgd", "adam")}.get(f.name)
            p.add_argument(flag, type=kind, default=None, choices=choices,
                           required=f.name in _REQUIRED, help=help_text)
    p.add_argument("--resume", action="store_true", help="carry on an interrupted run in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_train)


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The preset named by --preset, with every option given on the command line applied."""
    overrides = {}
    for f in dataclasses.fields(TrainConfig):
        value = getattr(args, f.name)
        if value is not None and f.name != "preset":
            overrides[f.name] = tuple(value) if f.name == "lr_milestones" else value
    return preset(args.preset or "quick", **overrides)


def progress_bar(total: int, desc: str, disable: bool = False):
    """A tqdm bar on stderr that shows the latest losses and accuracy."""
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit="it", file=sys.stderr, disable=disable,
               dynamic_ncols=True)

    def update(done: int, total: int, metrics: dict[str, float]) -> None:
        bar.n = done
        bar.set_postfix(loss=f"{metrics['losses/total']:.3f}", acc=f"{metrics['train/accuracy']:.2f}",
                        eps=f"{metrics['schedule/epsilon']:.1f}", refresh=False)
        bar.refresh()

    return bar, update


def run_train(args: argparse.Namespace) -> int:
    from daor.train.algorithm import train

    config = config_from_args(args)
    config.validate()
    bar, update = progress_bar(config.iterations, f"train {config.encoding}", args.no_progress)
    try:
        run = train(config, resume=args.resume, progress=update)
    finally:
        bar.close()
    print(f"trained {run}")
    return 0
