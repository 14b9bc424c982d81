"""Every schedule of training, each a small named function of the config and the step.

- `lr_at`, `epsilon_at`: Algorithm 1's learning rate (halved at `lr_milestones`) and its
  ε-greedy exploration (falling step-wise in `epsilon_stages`);
- `trunk_schedule`: the trunk phase's length, learning-rate milestones and warm-up;
- `head_epsilon`: the ε of the value phase's action heads.

Milestones move with a schedule's length by one rule, `scale_milestones`
(daor/run/config.py, where the presets use it too).
"""

from __future__ import annotations

from dataclasses import dataclass

from daor.run.config import TrainConfig, scale_milestones


def lr_at(config: TrainConfig, iteration: int) -> float:
    """Algorithm 1's learning rate: multiplied by `lr_decay` after each milestone."""
    passed = sum(1 for m in config.lr_milestones if iteration >= m)
    return config.lr * config.lr_decay**passed


def epsilon_at(config: TrainConfig, iteration: int) -> float:
    """Algorithm 1's ε: falls step-wise from `epsilon_start` to `epsilon_end` in
    `epsilon_stages` equal stages."""
    stages = config.epsilon_stages
    if stages == 1:
        return config.epsilon_end
    stage = min(stages - 1, iteration * stages // config.iterations)
    return config.epsilon_start - (config.epsilon_start - config.epsilon_end) * stage / (stages - 1)


def head_epsilon(start: float, end: float, iteration: int, total: int, span: float) -> float:
    """The action heads' ε: falls linearly from `start` to `end` over the first `span` of
    their `total` iterations (`head_epsilon_span`)."""
    frac = min(1.0, iteration / max(1.0, span * total))
    return start + (end - start) * frac


@dataclass(frozen=True)
class TrunkSchedule:
    """How many steps the trunk phase takes, in how many epochs (the last one may stop short
    of a full pass), and after which steps the learning rate is multiplied by
    `trunk_lr_decay` (halved by default)."""

    epochs: int
    steps: int
    milestone_steps: tuple[int, ...]
    warmup_steps: int = 0

    def lr_at(self, config: TrainConfig, step: int) -> float:
        """The trunk's learning rate at step `step` (0-based, of the whole phase): multiplied
        by `trunk_lr_decay` after each milestone, and raised linearly over the first
        `warmup_steps`."""
        passed = sum(1 for m in self.milestone_steps if step >= m)
        warm = min(1.0, (step + 1) / self.warmup_steps) if self.warmup_steps else 1.0
        return config.trunk_lr * config.trunk_lr_decay**passed * warm

    def steps_in_epoch(self, epoch: int, per_epoch: int) -> int:
        """Steps of epoch `epoch` (0-based): a full pass, or what is left of `steps`."""
        return max(0, min(per_epoch, self.steps - epoch * per_epoch))


def steps_per_epoch(frames: int, config: TrainConfig) -> int:
    """Trunk steps of one pass over `frames` frames."""
    return -(-frames // config.trunk_batch)


def trunk_schedule(config: TrainConfig, frames: int, num_classes: int) -> TrunkSchedule:
    """The trunk phase over `frames` training frames: the config's epochs and milestones (in
    epochs), or, with `trunk_epochs` 0, `trunk_default_epochs`, raised to whole epochs that
    give `num_classes` × `trunk_min_steps_per_class` steps or cut to `num_classes` ×
    `trunk_max_steps_per_class` steps, with the milestones at the same fractions of the
    phase. The warm-up is `trunk_warmup` steps, or a quarter of the phase where that is
    shorter (a short phase would otherwise be spent warming up)."""
    per_epoch = steps_per_epoch(frames, config)
    if config.trunk_epochs:
        epochs, steps = config.trunk_epochs, config.trunk_epochs * per_epoch
        milestones = tuple(m * per_epoch for m in config.trunk_lr_milestones)
    else:
        default = config.trunk_default_epochs
        epochs = max(default, -(-config.trunk_min_steps_per_class * num_classes // per_epoch))
        steps = epochs * per_epoch
        milestones = tuple(m * per_epoch for m in
                           scale_milestones(config.trunk_lr_milestones, default, epochs))
        most = config.trunk_max_steps_per_class * num_classes
        if epochs == default and steps > most:
            epochs, steps = -(-most // per_epoch), most
            milestones = scale_milestones(config.trunk_lr_milestones, default, most)
    return TrunkSchedule(epochs, steps, milestones, min(config.trunk_warmup, steps // 4))
