"""The reinforcement-learning pieces of Algorithm 1, shared by the full training step and
the value phase on cached outputs (`daor/train/heads.py`): ε-greedy exploration and the
target of C_RL (eq. 2). The correct-label reward (eq. 11) is `daor.env.reward`."""

from __future__ import annotations

import math

import torch

from daor.env.allowed import best_allowed, random_allowed


def epsilon_greedy(
    q: torch.Tensor, allowed: torch.Tensor, epsilon: float, generator: torch.Generator
) -> torch.Tensor:
    """Best allowed action, or with probability ε a uniformly random allowed one."""
    greedy = best_allowed(q, allowed)
    random = random_allowed(allowed, generator)
    explore = torch.rand(q.shape[0], generator=generator) < epsilon
    return torch.where(explore.to(q.device), random, greedy)


def td_target(
    reward: torch.Tensor, next_q: torch.Tensor, allowed: torch.Tensor, gamma: float, last: bool
) -> torch.Tensor:
    """R(s_{t+1}) + γ max_a Q(s_{t+1}, a) over the allowed actions; R alone after the last move
    (Algorithm 1, lines 10-12)."""
    if last:
        return reward
    return reward + gamma * next_q.masked_fill(~allowed, -math.inf).max(-1).values


#: The potential of a state is floored here: log P(true label) of a confident mistake can
#: be −100, and one such state would swamp the ±1 rewards.
POTENTIAL_FLOOR = -10.0


def shaping(true_log_posterior: torch.Tensor, next_true_log_posterior: torch.Tensor,
            gamma: float, last: bool, scale: float) -> torch.Tensor:
    """Potential-based shaping γΦ(s_{t+1}) − Φ(s_t), Φ = `scale` · log P(true label | s)
    floored at POTENTIAL_FLOOR, and Φ = 0 after the last move: added to eq. 11's reward it
    leaves the optimal policy as it is (Ng, Harada and Russell, ICML 1999), and gives every
    move a signal where the label read from the state does not change."""
    now = scale * true_log_posterior.clamp(min=POTENTIAL_FLOOR)
    if last:
        return -now
    return gamma * scale * next_true_log_posterior.clamp(min=POTENTIAL_FLOOR) - now
