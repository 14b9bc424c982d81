"""Naive Bayes state encoding (paper eq. 3): the normalised product of per-image beliefs.

s_t = P(O | I_0..t) ∝ Π_i P(O | I_i), with uniform priors. Kept as a normalised log
posterior, so long sequences neither underflow nor overflow.
"""

from __future__ import annotations

import torch
from torch import nn


class NaiveBayesFusion(nn.Module):
    """State: (B, C) log posterior over objects. Has no parameters."""

    def __init__(self, num_classes: int, num_actions: int) -> None:
        super().__init__()
        self.num_classes, self.num_actions = num_classes, num_actions

    @property
    def state_dim(self) -> int:
        """Width of the state vector the action head sees."""
        return self.num_classes

    def initial_state(self, batch_size: int, device: torch.device | str = "cpu") -> torch.Tensor:
        """The uniform posterior, before any image."""
        return torch.full(
            (batch_size, self.num_classes),
            -torch.log(torch.tensor(float(self.num_classes))).item(),
            device=device,
        )

    def update(
        self, state: torch.Tensor, log_belief: torch.Tensor, action: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Fuse one image's log belief; the action does not matter to Naive Bayes."""
        return torch.log_softmax(state + log_belief, dim=-1)

    def label_log_posterior(self, state: torch.Tensor) -> torch.Tensor:
        """log P(O | all images so far), (B, C)."""
        return state

    def action_input(self, state: torch.Tensor) -> torch.Tensor:
        """What ReLU3 sees of the state: the posterior itself."""
        return state.exp()
