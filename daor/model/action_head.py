"""The action part of the network: ReLU3 (256), ReLU4 (256) and LU (H action values)."""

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

    def forward(self, state_input: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        h = torch.relu(self.relu3(torch.cat([state_input, features], dim=-1)))
        return self.lu(torch.relu(self.relu4(h)))
