"""Fitting what turns beliefs into evidence, on tracks the trunk never trained on.

A trunk that gets 95% of its training frames right teaches whatever is fitted on those
frames that its beliefs are reliable; on a new track it is right far less often, yet as
sure. So, after training, two things are fitted on the validation tracks
(`daor/data/store/validation.py`), with the trunk fixed:

1. the belief temperature T (B = softmax(logits / T)), by held-out likelihood
   (`daor/model/calibration.py`);
2. the Dirichlet α, from the beliefs that random-policy episodes on the validation tracks
   observe after each action (`random_episode_beliefs`), in the form held-out NLL chooses
   (`daor/train/alpha_choice.py`). Each fit starts again from the Naive Bayes point
   α = 1 + e_o, so nothing of the overconfident training beliefs is kept.
"""

from __future__ import annotations

import torch

from daor.env.allowed import random_allowed
from daor.env.rotation import RotationEnv
from daor.model.calibration import expected_calibration_error, fit_temperature
from daor.model.network import DAORNetwork


def calibrate_temperature(
    net: DAORNetwork, scores: torch.Tensor, labels: torch.Tensor, fit: bool = True
) -> dict[str, float]:
    """Set `net.temperature` from the validation frames' unscaled scores (if `fit`); return
    the temperature, the validation accuracy and the ECE before and after."""
    before = expected_calibration_error(net.log_beliefs(scores), labels)
    if fit:
        net.temperature.fill_(fit_temperature(scores, labels))
    after = expected_calibration_error(net.log_beliefs(scores), labels)
    return {
        "temperature": float(net.temperature),
        "ece_before": before,
        "ece": after,
        "accuracy": float((scores.argmax(-1) == labels).float().mean()),
    }


def random_episode_beliefs(
    env: RotationEnv, horizon: int, episodes: int, generator: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(frames, actions, labels), each (episodes, horizon + 1), of random-policy episodes.

    The action of the first view is −1: it is seen before any action.
    """
    env.reset(episodes, generator=generator)
    actions = [torch.full((episodes,), -1, dtype=torch.long, device=env.device)]
    for _ in range(horizon):
        actions.append(random_allowed(env.allowed(), generator))
        env.step(actions[-1])
    labels = env.labels()[:, None].expand(-1, horizon + 1)
    return env.visited.clone(), torch.stack(actions, 1), labels
