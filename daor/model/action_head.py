"""The action part of the network: ReLU3 (256), ReLU4 (256) and LU (H action values).

`ActionEnsemble` holds several such heads and values an action by their mean (an option of
the head phase, docs/paper-mapping.md; one head is the paper's network).
"""

from __future__ import annotations

import torch
from torch import nn


class ActionHead(nn.Module):
    """(state, latest features) → Q(s, a) for each of the H actions (Section 4.2)."""

    def __init__(self, state_dim: int, feature_dim: int, num_actions: int, hidden: int = 256):
        super().__init__()
        self.relu3 = nn.Linear(state_dim + feature_dim, hidden)
        self.relu4 = nn.Linear(hidden, hidden)
        self.lu = nn.Linear(hidden, num_actions)  # the paper's LU2

    def reinitialise(self, seed: int) -> None:
        """Draw fresh weights, as at construction, from `seed` alone: the same on any device,
        and the global generators are left as they were."""
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            for layer in (self.relu3, self.relu4, self.lu):
                fresh = nn.Linear(layer.in_features, layer.out_features)
                with torch.no_grad():
                    layer.weight.copy_(fresh.weight)
                    layer.bias.copy_(fresh.bias)

    def forward(self, state_input: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        h = torch.relu(self.relu3(torch.cat([state_input, features], dim=-1)))
        return self.lu(torch.relu(self.relu4(h)))


class ActionEnsemble(nn.Module):
    """Several `ActionHead`s; Q(s, a) is the mean of their values."""

    def __init__(self, heads: list[ActionHead]):
        super().__init__()
        self.members = nn.ModuleList(heads)

    def forward(self, state_input: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        return torch.stack([m(state_input, features) for m in self.members]).mean(0)


def head_members(head: nn.Module) -> list[ActionHead]:
    """The heads that make up `head`: its members, or the head itself."""
    return list(head.members) if isinstance(head, ActionEnsemble) else [head]
