"""The policies that need no model of their own: DAOR (greedy on Q), random, sequential."""

from __future__ import annotations

import torch

from daor.common.vocabulary import DAOR, ORACLE, RANDOM, SEQUENTIAL
from daor.env.allowed import best_allowed, random_allowed
from daor.policies.base import Situation


class GreedyPolicy:
    """DAOR: the allowed action with the largest learned value (ε = 0, as the paper found
    best at test time)."""

    name = DAOR

    def act(self, s: Situation) -> torch.Tensor:
        return best_allowed(s.q, s.allowed)


class RandomPolicy:
    """A uniformly random allowed action."""

    name = RANDOM

    def act(self, s: Situation) -> torch.Tensor:
        return random_allowed(s.allowed, s.generator)


class SequentialPolicy:
    """Consecutive frames along the track (the GERMS authors' baseline).

    Takes the smallest rotation in the positive direction that reaches another allowed frame;
    at the end of the recorded range, the smallest one back.
    """

    name = SEQUENTIAL

    def __init__(self, offsets: tuple[float, ...]) -> None:
        self.offsets = torch.tensor(offsets, dtype=torch.float32)

    def act(self, s: Situation) -> torch.Tensor:
        offsets = self.offsets.to(s.q.device)
        moves = s.allowed & (s.candidates != s.current[:, None])
        forward = moves & (offsets > 0)
        backward = moves & (offsets < 0)
        size = offsets.abs().expand_as(s.q)
        use = torch.where(forward.any(-1, keepdim=True), forward, backward)
        use = torch.where(use.any(-1, keepdim=True), use, s.allowed)
        return best_allowed(-size, use)


class OracleLookahead:
    """An upper reference: the action whose next state gives the true label the highest
    posterior, found by trying every action one step ahead with the true label."""

    name = ORACLE

    def act(self, s: Situation) -> torch.Tensor:
        ahead = s.ahead()  # (B, H, C)
        index = s.labels[:, None, None].expand(-1, ahead.shape[1], 1)
        return best_allowed(ahead.gather(2, index).squeeze(2), s.allowed)
