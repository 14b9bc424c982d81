"""A recurrent policy: a GRU reads the label posterior after each view and the action that
led to it, and scores the next actions (trained to imitate the tree search, `daor.bts.plan`).
`load_policy` reads a run's.

It carries its hidden state across the steps of an episode batch: `act` at t = 0 starts it
afresh, so one object can serve any number of evaluations one after another.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from torch import nn

from daor.common.errors import RunError
from daor.common.vocabulary import BTS
from daor.env.allowed import best_allowed
from daor.policies.base import Situation
from daor.run.directory import BTS_WEIGHTS, bts_dir
from daor.run.weights import read_safetensors


class RecurrentPolicyNet(nn.Module):
    """GRU over (P(O | views so far), one-hot previous action or none) → action scores."""

    def __init__(self, num_classes: int, num_actions: int, hidden: int = 64) -> None:
        super().__init__()
        self.constructor_args = {"num_classes": num_classes, "num_actions": num_actions,
                                 "hidden": hidden}
        self.num_classes, self.num_actions = num_classes, num_actions
        self.gru = nn.GRU(num_classes + num_actions + 1, hidden, batch_first=True)
        self.out = nn.Linear(hidden, num_actions)

    def inputs(self, log_posterior: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
        """(..., C + H + 1) from log posteriors (..., C) and previous actions (...), -1 for the
        first view."""
        one_hot = nn.functional.one_hot(prev_action + 1, self.num_actions + 1).float()
        return torch.cat([log_posterior.exp(), one_hot], -1)

    def forward(
        self, log_posterior: torch.Tensor, prev_action: torch.Tensor,
        hidden: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, T, C) posteriors and (B, T) previous actions → ((B, T, H) scores, hidden)."""
        out, hidden = self.gru(self.inputs(log_posterior, prev_action), hidden)
        return self.out(out), hidden


class RecurrentPolicy:
    """BTS: the allowed action the recurrent network scores highest (deterministic)."""

    name = BTS

    def __init__(self, net: RecurrentPolicyNet) -> None:
        self.net = net.eval()
        self._hidden: torch.Tensor | None = None
        self._prev: torch.Tensor | None = None

    @torch.no_grad()
    def act(self, s: Situation) -> torch.Tensor:
        b = s.label_log_posterior.shape[0]
        if s.t == 0 or self._prev is None or self._prev.shape[0] != b:
            self._hidden = None
            self._prev = torch.full((b,), -1, dtype=torch.long, device=s.allowed.device)
        scores, self._hidden = self.net(s.label_log_posterior[:, None].float(),
                                        self._prev[:, None], self._hidden)
        action = best_allowed(scores[:, 0], s.allowed)
        self._prev = action
        return action


def load_policy(run_dir: str | Path) -> RecurrentPolicy:
    """The run's BTS policy (`daor plan`); RunError if it has none."""
    path = bts_dir(run_dir) / BTS_WEIGHTS
    if not path.exists():
        raise RunError(f"{run_dir}: no BTS policy ({path.name}); run `daor plan RUN` first")
    try:
        meta, weights = read_safetensors(path)
        net = RecurrentPolicyNet(**json.loads(meta["network"]))
        net.load_state_dict(weights)
    except Exception as err:  # damaged or foreign file
        raise RunError(f"{path}: unreadable BTS policy ({type(err).__name__})") from None
    return RecurrentPolicy(net)
