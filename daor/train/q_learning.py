"""The reinforcement-learning pieces of Algorithm 1, shared by the full training step and
the head phase on cached outputs (`daor/train/cached_q.py`): ε-greedy exploration and the
target of C_RL (eq. 2). The correct-label reward (eq. 11) is `daor.env.reward`."""

from __future__ import annotations

import math

import torch


def epsilon_greedy(
    q: torch.Tensor, allowed: torch.Tensor, epsilon: float, generator: torch.Generator
) -> torch.Tensor:
    """Best allowed action, or with probability ε a uniformly random allowed one."""
    greedy = q.masked_fill(~allowed, -math.inf).argmax(dim=-1)
    random = torch.multinomial(allowed.float().cpu(), 1, generator=generator).squeeze(1)
    explore = torch.rand(q.shape[0], generator=generator) < epsilon
    return torch.where(explore.to(q.device), random.to(q.device), greedy)


def td_target(
    reward: torch.Tensor, next_q: torch.Tensor, allowed: torch.Tensor, gamma: float, last: bool,
    select_q: torch.Tensor | None = None,
) -> torch.Tensor:
    """R(s_{t+1}) + γ max_a Q(s_{t+1}, a) over the allowed actions; R alone after the last move
    (Algorithm 1, lines 10-12).

    With `select_q` (Double DQN, van Hasselt et al. 2016), the action is the best allowed one
    of `select_q` (the online network) and `next_q` (the target network) gives its value.
    """
    if last:
        return reward
    if select_q is None:
        return reward + gamma * next_q.masked_fill(~allowed, -math.inf).max(-1).values
    best = select_q.masked_fill(~allowed, -math.inf).argmax(-1, keepdim=True)
    return reward + gamma * next_q.gather(-1, best).squeeze(-1)
