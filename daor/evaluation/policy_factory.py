"""Each policy an evaluation runs, built by name from the run (and, for information gain,
from the training frames' beliefs): the one place the recorded and the live evaluation get
their policies."""

from __future__ import annotations

import torch

from daor.bts.policy import load_policy
from daor.common.vocabulary import BTS, DAOR, INFOGAIN, ORACLE, RANDOM, SEQUENTIAL
from daor.env.rotation import RotationEnv
from daor.evaluation.trained_run import TrainedRun
from daor.policies.base import Policy
from daor.policies.infogain import InfoGainPolicy, angle_bins, confusion_by_view
from daor.policies.simple import GreedyPolicy, OracleLookahead, RandomPolicy, SequentialPolicy


def ready_policy(name: str, run: TrainedRun) -> Policy | None:
    """The policies that need nothing but the run (daor, random, sequential, and bts once
    planned), recorded or live; None for the others."""
    if name == BTS:
        return load_policy(run.path)
    if name == DAOR:
        return GreedyPolicy()
    if name == RANDOM:
        return RandomPolicy()
    if name == SEQUENTIAL:
        return SequentialPolicy(run.config.actions)
    return None


def make_policy(
    name: str,
    run: TrainedRun,
    env: RotationEnv,
    train_env: RotationEnv | None,
    train_beliefs: torch.Tensor | None,
    bins: int = 12,
) -> Policy:
    """Build a policy by name; infogain needs the training frames' beliefs, bts the run's
    planned policy (`daor plan`)."""
    net = run.net
    ready = ready_policy(name, run)
    if ready is not None:
        return ready
    if name == ORACLE:
        return OracleLookahead()
    if name == INFOGAIN:
        assert train_env is not None and train_beliefs is not None
        low = float(min(train_env.frame_angle.min(), env.frame_angle.min()))
        high = float(max(train_env.frame_angle.max(), env.frame_angle.max()))
        conf = confusion_by_view(
            train_beliefs.argmax(-1).cpu(),
            train_env.frame_label.cpu(),
            angle_bins(train_env.frame_angle.cpu(), low, high, bins),
            net.num_classes,
            bins,
        )
        return InfoGainPolicy(conf.to(env.device), angle_bins(env.frame_angle, low, high, bins))
    raise ValueError(f"unknown policy {name!r}")
