"""The action part of the network: ReLU3 (256), ReLU4 (256) and LU (H action values).

`ActionHead` is the paper's one head. `ActionEnsemble` is K such heads with their weights
stacked, so that all K run as one batched module (three batched matrix products); it values
an action by the members' mean (the two-phase recipe's head, docs/paper-mapping.md).
"""

from __future__ import annotations

import torch
from torch import nn


def _fresh_linear(layer_in: int, layer_out: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The weight and bias `nn.Linear(layer_in, layer_out)` draws from the global generator."""
    fresh = nn.Linear(layer_in, layer_out)
    return fresh.weight.detach(), fresh.bias.detach()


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
                weight, bias = _fresh_linear(layer.in_features, layer.out_features)
                with torch.no_grad():
                    layer.weight.copy_(weight)
                    layer.bias.copy_(bias)

    def forward(self, state_input: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        h = torch.relu(self.relu3(torch.cat([state_input, features], dim=-1)))
        return self.lu(torch.relu(self.relu4(h)))


class ActionEnsemble(nn.Module):
    """K action heads as one module: weights (K, in, out), Q(s, a) the members' mean.

    `members_forward` gives every member's values on its own inputs (K, B, ·), which is how
    the members are trained apart in one batched step (`daor.train.heads`).
    """

    def __init__(self, state_dim: int, feature_dim: int, num_actions: int, members: int,
                 hidden: int = 256):
        super().__init__()
        self.members = members
        sizes = ((state_dim + feature_dim, hidden), (hidden, hidden), (hidden, num_actions))
        self.weights = nn.ParameterList(nn.Parameter(torch.empty(members, i, o)) for i, o in sizes)
        self.biases = nn.ParameterList(nn.Parameter(torch.empty(members, 1, o)) for _, o in sizes)
        for k in range(members):  # each member as an ActionHead would be drawn, in turn
            for layer, (i, o) in enumerate(sizes):
                weight, bias = _fresh_linear(i, o)
                with torch.no_grad():
                    self.weights[layer][k].copy_(weight.T)
                    self.biases[layer][k, 0].copy_(bias)

    def reinitialise(self, seeds: list[int]) -> None:
        """Member k gets the weights `ActionHead.reinitialise(seeds[k])` draws; the global
        generators are left as they were."""
        if len(seeds) != self.members:
            raise ValueError(f"{len(seeds)} seeds for {self.members} members")
        for k, seed in enumerate(seeds):
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                for layer in range(3):
                    i, o = self.weights[layer].shape[1:]
                    weight, bias = _fresh_linear(i, o)
                    with torch.no_grad():
                        self.weights[layer][k].copy_(weight.T)
                        self.biases[layer][k, 0].copy_(bias)

    def members_forward(self, state_input: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        """(K, B, S) and (K, B, F) inputs, one batch per member → (K, B, H) values."""
        h = torch.cat([state_input, features], dim=-1)
        w, b = self.weights, self.biases
        h = torch.relu(torch.baddbmm(b[0], h, w[0]))
        h = torch.relu(torch.baddbmm(b[1], h, w[1]))
        return torch.baddbmm(b[2], h, w[2])

    def forward(self, state_input: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        """(B, S), (B, F) → (B, H): the mean of the members' values on the same input."""
        k = self.members
        q = self.members_forward(state_input.expand(k, *state_input.shape),
                                 features.expand(k, *features.shape))
        return q.mean(0)
