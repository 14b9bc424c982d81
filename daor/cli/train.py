"""`daor train`: one model by its recipe (the two-phase recipe by default, preset `quick`;
Algorithm 1 with `--preset paper`). Every field of TrainConfig is an option; a run's
progress is a bar for each of its phases."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from daor.cli.deprecated import DeprecatedFlag
from daor.common.options import add_flags, given_values
from daor.run.config import GROUP_TITLES, PRESETS, TrainConfig, preset

_REQUIRED = ("data", "out")
#: What the training bar shows, label → metric key, where the step's metrics have the key.
TRAIN_BAR = {"loss": "losses/total", "cl": "losses/cl", "acc": "train/accuracy",
             "eps": "schedule/epsilon", "rl": "head/rl"}


def register(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser(
        "train",
        help="train one model (the two-phase recipe, preset quick; --preset paper: Algorithm 1)",
        description="Train the DAOR network on the training tracks of one arm. Options left "
        "out take the preset's value. Options of the recipe the run does not follow are "
        "refused.",
    )
    p.add_argument("--preset", choices=PRESETS, default="quick",
                   help="quick (the two-phase recipe) or paper (Algorithm 1, Section 5.1)")
    add_flags(p, TrainConfig, required=_REQUIRED, group_titles=GROUP_TITLES,
              defaults={name: preset(name) for name in PRESETS})
    p.add_argument("--moves", action=DeprecatedFlag, new="--horizon", dest="horizon", type=int,
                   help=argparse.SUPPRESS)
    p.add_argument("--resume", action="store_true", help="carry on an interrupted run in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_train)


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The preset named by --preset, with every option given on the command line applied."""
    return preset(args.preset, **given_values(args, TrainConfig))


class _LazyBar:
    """A tqdm bar on stderr that appears at the first update, so that an error found before
    any work (a bad store, an impossible option) stays the only line on stderr. It shows the
    metrics `show` names (label → key) that an update's metrics hold."""

    def __init__(self, total: int, desc: str, disable: bool, show: dict[str, str]) -> None:
        self.total, self.desc, self.disable, self.show = total, desc, disable, show
        self._bar = None

    def update(self, done: int, total: int, metrics: dict[str, float]) -> None:
        if self.disable:
            return
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(
                total=self.total, desc=self.desc, unit="it", file=sys.stderr, dynamic_ncols=True
            )
        bar = self._bar
        bar.n, bar.total = done, total
        shown = {label: f"{metrics[key]:.3g}" for label, key in self.show.items() if key in metrics}
        bar.set_postfix(shown, refresh=False)
        bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def progress_bar(total: int, desc: str, disable: bool = False,
                 show: dict[str, str] | None = None):
    """(bar, update): a tqdm bar on stderr that shows the latest of the metrics `show` names
    (label → key; default: training's). It is drawn at the first `update(done, total,
    metrics)`; `bar.close()` ends it."""
    bar = _LazyBar(total, desc, disable, TRAIN_BAR if show is None else show)
    return bar, bar.update


class _PhaseBars:
    """A training run's bars: one per phase, named after it, with the phase's own total; a
    phase's bar is closed at its last step (so what the run says next starts a line of its
    own), or when the next phase begins."""

    def __init__(self, desc: str, disable: bool) -> None:
        self.desc, self.disable = desc, disable
        self._phase: str | None = None
        self._bar: _LazyBar | None = None

    def update(self, phase: str, done: int, total: int, metrics: dict[str, float]) -> None:
        if phase != self._phase or self._bar is None:
            self.close()
            self._phase = phase
            self._bar = _LazyBar(total, f"{self.desc} {phase}", self.disable, TRAIN_BAR)
        self._bar.update(done, total, metrics)
        if done >= total:
            self.close()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def training_bars(desc: str, disable: bool = False):
    """(bars, update): a bar on stderr for each phase of a training run, for `train`'s
    `progress(phase, done, total, metrics)`; `bars.close()` ends the last."""
    bars = _PhaseBars(desc, disable)
    return bars, bars.update


def check_resume(config: TrainConfig) -> None:
    """`--resume` needs a run to carry on: a folder that `daor train` started (config.json).

    A started run with no checkpoint yet (interrupted before the first) starts over.
    """
    from daor.common.errors import RunError
    from daor.run.directory import CHECKPOINT_NAME, CONFIG_NAME

    run_dir = Path(config.out)
    if not run_dir.exists():
        raise RunError(
            f"{run_dir}: no such run directory to resume (leave out --resume to start a new run)"
        )
    if not run_dir.is_dir():
        raise RunError(f"{run_dir}: not a directory")
    if not (run_dir / CONFIG_NAME).exists():
        what = "a checkpoint but no" if (run_dir / CHECKPOINT_NAME).exists() else "no"
        raise RunError(f"{run_dir}: holds {what} {CONFIG_NAME}: no run to resume")


@contextmanager
def _notes_on_stderr(name: str = "daor.train") -> Iterator[None]:
    """The training's notes (what the value phase fitted) on stderr while one model trains;
    `daor reproduce` and the demo keep them in each run's summary.json instead."""
    logger = logging.getLogger(name)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    level = logger.level
    logger.setLevel(logging.INFO)
    logger.addHandler(handler)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)


def run_train(args: argparse.Namespace) -> int:
    from daor.train.run import train

    config = config_from_args(args)  # `train` validates it first thing
    if args.resume:
        check_resume(config)
    bar, update = training_bars(f"train {config.encoding}", args.no_progress)
    try:
        with _notes_on_stderr():
            run = train(config, resume=args.resume, progress=update)
    finally:
        bar.close()
    print(f"trained {run}")
    return 0
