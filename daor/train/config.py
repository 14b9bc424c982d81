"""Training configuration: every hyperparameter, and the `quick` and `paper` presets.

The paper (Section 5.1, Algorithm 1) fixes: 5 moves per interaction sequence, batches of
128, 4000 iterations, learning rate 0.1 halved after iterations 400, 800, 1200 and 1500,
ε-greedy with ε falling step-wise from 0.9 to 0.1, and the ±1 correct-label reward. What it
leaves unsaid is chosen here and listed, with reasons, in docs/paper-mapping.md.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Any

from daor.env.actions import PAPER_ACTIONS
from daor.errors import InputError
from daor.options import from_values
from daor.vocabulary import ARMS, DIRICHLET_ENCODING, ENCODINGS

PRESETS = ("quick", "paper")
OPTIMIZERS = ("sgd", "adam")
ALPHA_FITS = ("online", "validation", "none")
HEAD_SPLITS = ("train", "validation", "both")
CL_FRAMES = ("visited", "drawn")
HEAD_TARGETS = ("none", "target", "double")
HEAD_INITS = ("algorithm1", "fresh")


@dataclass
class TrainConfig:
    """One training run. Field docs are the CLI's help texts."""

    data: str = field(default="", metadata={"help": "track store (.h5)"})
    out: str = field(default="", metadata={"help": "run directory"})
    encoding: str = field(
        default=DIRICHLET_ENCODING,
        metadata={"help": "state encoding: nb|dirichlet", "choices": ENCODINGS},
    )
    no_revisit: bool = field(default=False, metadata={"help": "take only actions to unseen frames"})
    arm: str = field(
        default=ARMS[0], metadata={"help": "arm whose tracks to train on", "choices": ARMS}
    )
    preset: str = field(default="quick", metadata={"help": "quick|paper", "choices": PRESETS})
    seed: int = field(default=0, metadata={"help": "fixes every random choice"})
    device: str = field(default="cpu", metadata={"help": "cpu|cuda"})
    iterations: int = field(default=110, metadata={"help": "training iterations"})
    batch_size: int = field(default=32, metadata={"help": "episodes per iteration"})
    moves: int = field(default=5, metadata={"help": "moves per interaction sequence"})
    gamma: float = field(default=0.9, metadata={"help": "discount factor"})
    optimizer: str = field(default="adam", metadata={"help": "sgd|adam", "choices": OPTIMIZERS})
    lr: float = field(default=1e-3, metadata={"help": "learning rate of the network"})
    momentum: float = field(default=0.9, metadata={"help": "SGD momentum"})
    weight_decay: float = field(default=0.0, metadata={"help": "L2 weight decay"})
    lr_milestones: tuple[int, ...] = field(
        default=(79, 98), metadata={"help": "iterations after which lr is multiplied"}
    )
    lr_decay: float = field(default=0.5, metadata={"help": "lr factor at each milestone"})
    alpha_lr: float = field(default=0.02, metadata={"help": "learning rate of the Dirichlet α"})
    epsilon_start: float = field(default=0.9, metadata={"help": "ε at the first iteration"})
    epsilon_end: float = field(default=0.1, metadata={"help": "ε at the last stage"})
    epsilon_stages: int = field(default=9, metadata={"help": "steps of the ε schedule"})
    actions: tuple[float, ...] = field(
        default=PAPER_ACTIONS, metadata={"help": "rotations in radians (default: the paper's 10)"}
    )
    trunk_rl: bool = field(
        default=False,
        metadata={"help": "let C_RL's gradient reach the visual trunk, as in Algorithm 1 "
                          "(off: the trunk learns from C_CL alone, the head from C_RL)"},
    )
    cl_frames: str = field(
        default="drawn",
        metadata={"help": "frames C_CL trains the trunk on: those the episodes visit, as in "
                          "Algorithm 1 (visited), or as many drawn at random from the training "
                          "frames at every move (drawn; needs trunk_rl off)",
                  "choices": CL_FRAMES},
    )
    grad_clip: float = field(default=10.0, metadata={"help": "max gradient norm (0: none)"})
    dropout: float = field(
        default=0.0, metadata={"help": "dropout of ReLU1 and ReLU2 (the paper: 0.5)"}
    )
    checkpoint_every: int = field(default=20, metadata={"help": "iterations between checkpoints"})
    threads: int = field(default=0, metadata={"help": "CPU threads (0: torch's default)"})
    validation_tracks: int = field(
        default=1, metadata={"help": "tracks per object held out of training for validation"}
    )
    augment: bool = field(default=True, metadata={"help": "shift and relight training images"})
    calibrate: bool = field(
        default=True, metadata={"help": "fit a belief temperature on the validation tracks"}
    )
    alpha_fit: str = field(
        default="validation",
        metadata={"help": "Dirichlet α from training beliefs as they come (online), after "
                          "training from the validation tracks' beliefs (validation), or left "
                          "at the Naive Bayes point after training (none)",
                 "choices": ALPHA_FITS},
    )
    alpha_fit_steps: int = field(
        default=300, metadata={"help": "Adam steps of the validation fit of α"}
    )
    head_iterations: int = field(
        default=150,
        metadata={"help": "Q-learning iterations of the action head on cached trunk outputs "
                          "after training (0: none)"},
    )
    head_batch: int = field(default=512, metadata={"help": "episodes per head iteration"})
    head_lr: float = field(default=1e-3, metadata={"help": "Adam learning rate of the head phase"})
    head_split: str = field(
        default="both",
        metadata={"help": "tracks the head phase plays on: train|validation|both",
                  "choices": HEAD_SPLITS},
    )
    head_init: str = field(
        default="fresh",
        metadata={"help": "what the head phase starts each head from: the weights Algorithm 1 "
                          "trained (algorithm1) or fresh ones (fresh)", "choices": HEAD_INITS},
    )
    head_members: int = field(
        default=5,
        metadata={"help": "action heads the head phase trains, one after another, after "
                          "Algorithm 1 trained one; Q is their mean (1: the paper's one head)"},
    )
    head_target: str = field(
        default="none",
        metadata={"help": "what values the next state in the head phase's target: the head "
                          "itself, as in Algorithm 1 (none), a target network (target) or "
                          "Double DQN (double)", "choices": HEAD_TARGETS},
    )
    head_target_sync: int = field(
        default=10, metadata={"help": "head iterations between copies of the target network"}
    )

    def validate(self) -> None:
        """Raise InputError for impossible values."""
        checks = [
            (
                self.encoding in ENCODINGS,
                f"unknown encoding {self.encoding!r} ({'|'.join(ENCODINGS)})",
            ),
            (self.arm in ARMS, f"unknown arm {self.arm!r} ({'|'.join(ARMS)})"),
            (self.preset in PRESETS, f"unknown preset {self.preset!r} (quick|paper)"),
            (self.optimizer in OPTIMIZERS, f"unknown optimizer {self.optimizer!r} (sgd|adam)"),
            (
                self.device == "cpu" or self.device.startswith("cuda"),
                f"unknown device {self.device!r}",
            ),
            (self.iterations >= 1, f"iterations must be at least 1, got {self.iterations}"),
            (self.batch_size >= 1, f"batch size must be at least 1, got {self.batch_size}"),
            (self.moves >= 1, f"moves must be at least 1, got {self.moves}"),
            (0.0 <= self.gamma <= 1.0, f"gamma must be in [0, 1], got {self.gamma}"),
            (self.lr > 0 and self.alpha_lr >= 0, "learning rates must be positive"),
            (
                0.0 <= self.epsilon_end <= self.epsilon_start <= 1.0,
                "need 0 <= epsilon_end <= epsilon_start <= 1",
            ),
            (self.epsilon_stages >= 1, "epsilon_stages must be at least 1"),
            (0.0 <= self.dropout < 1.0, f"dropout must be in [0, 1), got {self.dropout}"),
            (
                len(self.actions) >= 1 and all(math.isfinite(a) for a in self.actions),
                "actions must be at least one finite offset",
            ),
            (self.checkpoint_every >= 1, "checkpoint_every must be at least 1"),
            (self.validation_tracks >= 0, "validation_tracks must be non-negative"),
            (
                self.alpha_fit in ALPHA_FITS,
                f"unknown alpha_fit {self.alpha_fit!r} (online|validation|none)",
            ),
            (self.alpha_fit_steps >= 0, "alpha_fit_steps must be non-negative"),
            (self.head_iterations >= 0, "head_iterations must be non-negative"),
            (self.head_batch >= 1, f"head_batch must be at least 1, got {self.head_batch}"),
            (self.head_lr > 0, "head_lr must be positive"),
            (
                self.cl_frames in CL_FRAMES,
                f"unknown cl_frames {self.cl_frames!r} ({'|'.join(CL_FRAMES)})",
            ),
            (
                self.cl_frames == "visited" or not self.trunk_rl,
                "cl_frames drawn needs trunk_rl off: C_RL would train the trunk on the "
                "visited frames while C_CL trains it on others",
            ),
            (
                self.head_target in HEAD_TARGETS,
                f"unknown head_target {self.head_target!r} ({'|'.join(HEAD_TARGETS)})",
            ),
            (self.head_target_sync >= 1, "head_target_sync must be at least 1"),
            (self.head_members >= 1, f"head_members must be at least 1, got {self.head_members}"),
            (
                self.head_init in HEAD_INITS,
                f"unknown head_init {self.head_init!r} ({'|'.join(HEAD_INITS)})",
            ),
            (
                self.head_split in HEAD_SPLITS,
                f"unknown head_split {self.head_split!r} (train|validation|both)",
            ),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(message)

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TrainConfig:
        return from_values(cls, values, "training")


def preset(name: str, **overrides: Any) -> TrainConfig:
    """The named preset with `overrides` applied.

    `paper`: the protocol of Section 5.1 (SGD, lr 0.1, 4000 iterations of 128 episodes).
    `quick`: the same algorithm sized for 2 CPU cores in under three minutes (the demo, CI):
    110 iterations of 32 episodes, Adam (lr 1e-3) so that so few steps still learn, halved
    after 71% and 89% of the run (the paper's milestones, at 10-37.5% of 4000 iterations,
    would leave a short run most of its steps at 1/16 of the rate); C_RL trains the head but
    not the trunk (early Q targets are noise that the trunk cannot afford in 550 steps), and
    C_CL trains it on frames drawn afresh at every move, not on the 5 neighbouring frames each
    episode visits, without dropout (measured better, docs/paper-mapping.md);
    then the finish (temperature and α on the validation tracks, then 5 action heads, each from
    fresh weights, 150 head iterations each on the cached outputs of all training tracks, the
    validation tracks among them; Q is their mean).
    """
    if name == "paper":
        base = TrainConfig(
            preset="paper",
            iterations=4000,
            batch_size=128,
            optimizer="sgd",
            lr=0.1,
            momentum=0.0,
            lr_milestones=(400, 800, 1200, 1500),
            alpha_lr=0.01,
            checkpoint_every=100,
            validation_tracks=0,
            augment=False,
            calibrate=False,
            alpha_fit="online",
            head_iterations=0,
            head_members=1,
            head_init="algorithm1",
            trunk_rl=True,
            cl_frames="visited",
            dropout=0.5,
        )
    elif name == "quick":
        base = TrainConfig(preset="quick")
    else:
        raise InputError(f"unknown preset {name!r} (quick|paper)")
    if "iterations" in overrides and "lr_milestones" not in overrides:
        n = int(overrides["iterations"])
        overrides["lr_milestones"] = tuple(
            max(1, round(m * n / base.iterations)) for m in base.lr_milestones
        )
    if "iterations" in overrides and "head_iterations" not in overrides and base.head_iterations:
        # a shorter run gets a proportionally shorter head phase, as it gets earlier milestones
        n = int(overrides["iterations"])
        overrides["head_iterations"] = max(1, round(base.head_iterations * n / base.iterations))
    return dataclasses.replace(base, **overrides)


def epsilon_at(config: TrainConfig, iteration: int) -> float:
    """ε falls step-wise from `epsilon_start` to `epsilon_end` in equal stages."""
    stages = config.epsilon_stages
    if stages == 1:
        return config.epsilon_end
    stage = min(stages - 1, iteration * stages // config.iterations)
    return config.epsilon_start - (config.epsilon_start - config.epsilon_end) * stage / (stages - 1)
