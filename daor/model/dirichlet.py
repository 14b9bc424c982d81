"""Dirichlet state encoding (paper eqs. 4-9): one Dirichlet unit per (object, action) pair.

The belief B produced after performing action a on object o is modelled as B ~ Dir(α_{o,a})
(eq. 4). Each observation is fused into the units of the action that produced it (eq. 7):

    L_t[o, a] = Σ_{i ≤ t, a_i = a} log Dir(B_i; α_{o,a})

The state (eq. 8) is P(O, a | A_0..t, B_0..t) for all C×H pairs, passed on normalised over
objects within each action's column; the label posterior multiplies the columns,
log P(O | all) = Σ_a L_t[O, a] + const, since each observation is counted in exactly one
column. The first view is seen before any action: it is fused into every column with weight
1/H (the geometric mean of its H action-conditional likelihoods), so it too counts once.

Beliefs are floored before the logarithm, B̃ = (B + ε) / (1 + Cε), so exact zeros (possible in
stored beliefs) are safe. α = exp(ρ) is positive by construction, and finite (ρ is clamped to
±10); ρ starts at log(1 + e_o), for which Dirichlet fusion equals Naive Bayes exactly
(see `init_alpha`).

α comes in two forms (`daor.common.vocabulary.ALPHA_FORMS`): the paper's full α, one vector per
object and action (C·H·C numbers), and α shared over actions, one vector per object (C·C),
the same in every column. The shared form is what can be fitted at 136 objects from a run's
held-out beliefs; its likelihood is a linear map of log B plus a per-object constant, the
form Dirichlet calibration fits (Kull et al., NeurIPS 2019). Both are stored as the (C, H, C) α.
"""

from __future__ import annotations

import math

import torch
from torch import nn

BELIEF_FLOOR = 1e-4
LOG_ALPHA_BOUND = 10.0


def floored_log(log_belief: torch.Tensor, floor: float = BELIEF_FLOOR) -> torch.Tensor:
    """log B̃ from log B, where B̃ = (B + ε) / (1 + Cε): finite where B holds zeros (log B =
    −inf), and B̃ still sums to 1."""
    c = log_belief.shape[-1]
    return torch.logaddexp(log_belief, torch.tensor(math.log(floor))) - math.log1p(c * floor)


def dirichlet_log_pdf(log_belief: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """log Dir(B; α) (eq. 4) from log B, broadcasting over leading dimensions."""
    return (
        torch.lgamma(alpha.sum(-1))
        - torch.lgamma(alpha).sum(-1)
        + ((alpha - 1.0) * log_belief).sum(-1)
    )


def init_alpha(num_classes: int, num_actions: int) -> torch.Tensor:
    """α_{o,a} = 1 + e_o: then log Dir(B; α_{o,a}) = log B_o + const, i.e. Naive Bayes."""
    eye = torch.eye(num_classes)
    return (1.0 + eye)[:, None, :].expand(num_classes, num_actions, num_classes).clone()


class DirichletFusion(nn.Module):
    """State: (B, C, H) log-likelihoods L_t[o, a]; parameters α (C, H, C)."""

    def __init__(self, num_classes: int, num_actions: int, floor: float = BELIEF_FLOOR) -> None:
        super().__init__()
        self.num_classes, self.num_actions, self.floor = num_classes, num_actions, floor
        self.log_alpha = nn.Parameter(init_alpha(num_classes, num_actions).log())

    @torch.no_grad()
    def reset_to_naive_bayes(self) -> None:
        """α back to `init_alpha`'s point, at which this fusion is Naive Bayes."""
        self.log_alpha.copy_(init_alpha(self.num_classes, self.num_actions).log())

    @torch.no_grad()
    def set_shared(self, log_alpha: torch.Tensor) -> None:
        """The shared form: one log α vector per object (C, C), copied into every column."""
        self.log_alpha.copy_(log_alpha[:, None, :].expand_as(self.log_alpha))

    @property
    def alpha(self) -> torch.Tensor:
        """The Dirichlet parameters α_{o,a} (C, H, C), all positive and finite.

        log α is clamped to [−10, 10] (α in [4.5e-5, 2.2e4]) so that no step, however large,
        overflows α to infinity and the likelihoods to NaN.
        """
        return self.log_alpha.clamp(-LOG_ALPHA_BOUND, LOG_ALPHA_BOUND).exp()

    @property
    def state_dim(self) -> int:
        return self.num_classes * self.num_actions

    def initial_state(self, batch_size: int, device: torch.device | str = "cpu") -> torch.Tensor:
        """No observation yet: every pair equally likely."""
        return torch.zeros(batch_size, self.num_classes, self.num_actions, device=device)

    def log_likelihoods(
        self, log_belief: torch.Tensor, alpha: torch.Tensor | None = None
    ) -> torch.Tensor:
        """log Dir(B; α_{o,a}) for every unit: (B, C) log beliefs → (B, C, H).

        One matrix product: Σ_j (α_{o,a,j} − 1) log B_j for all C·H units at once.
        """
        return log_likelihoods(log_belief, self.alpha if alpha is None else alpha, self.floor)

    def action_weights(
        self, action: torch.Tensor | None, batch_size: int, device: torch.device
    ) -> torch.Tensor:
        """(B, 1, H): one-hot of the action that produced the view, or 1/H for the first view."""
        h = self.num_actions
        if action is None:
            return torch.full((batch_size, 1, h), 1.0 / h, device=device)
        return nn.functional.one_hot(action, h).to(torch.float32)[:, None, :]

    def update(
        self, state: torch.Tensor, log_belief: torch.Tensor, action: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Fuse one log belief (B, C) into the units of `action` (eq. 7).

        α enters detached: the paper trains α by maximum likelihood (eq. 9) only.
        """
        ll = self.log_likelihoods(log_belief, self.alpha.detach())
        return state + ll * self.action_weights(action, log_belief.shape[0], log_belief.device)

    def label_log_posterior(self, state: torch.Tensor) -> torch.Tensor:
        """log P(O | all observations): the columns' product, normalised."""
        return torch.log_softmax(state.sum(-1), dim=-1)

    def action_input(self, state: torch.Tensor) -> torch.Tensor:
        """The C×H state of eq. 8 for ReLU3: each action's column normalised over objects."""
        return torch.softmax(state, dim=1).flatten(1)

    def negative_log_likelihood(
        self, log_belief: torch.Tensor, label: torch.Tensor, action: torch.Tensor | None
    ) -> torch.Tensor:
        """Mean −log Dir(B; α_{y,a}) of observed beliefs under the true object and the action
        performed (eq. 9; the first view averages over actions). Gradient reaches α only."""
        ll = self.log_likelihoods(log_belief.detach())  # (B, C, H)
        ll_true = ll[torch.arange(ll.shape[0], device=ll.device), label]  # (B, H)
        w = self.action_weights(action, log_belief.shape[0], log_belief.device)[:, 0, :]
        return -(ll_true * w).sum(-1).mean()


def log_likelihoods(log_belief: torch.Tensor, alpha: torch.Tensor,
                    floor: float = BELIEF_FLOOR) -> torch.Tensor:
    """log Dir(B; α_{o,a}) for every unit: (N, C) log beliefs, α (C, H, C) → (N, C, H)."""
    c, h = alpha.shape[0], alpha.shape[1]
    log_b = floored_log(log_belief, floor)
    norm = torch.lgamma(alpha.sum(-1)) - torch.lgamma(alpha).sum(-1)  # (C, H)
    return (log_b @ (alpha - 1.0).reshape(c * h, c).T).view(-1, c, h) + norm


def sequence_log_posterior(log_beliefs: torch.Tensor, actions: torch.Tensor, alpha: torch.Tensor,
                           weights: torch.Tensor | None = None,
                           floor: float = BELIEF_FLOOR) -> torch.Tensor:
    """log P(O | views 0..t) after every view t of a batch of sequences (eqs. 7-8), with α
    in the graph: what a fit of α on the fused label posterior differentiates.

    `log_beliefs` (E, T, C); `actions` (E, T), the first view's −1 (seen before any action);
    `weights` (E, T) where given: how much each view counts (0: left out). Returns (E, T, C).
    """
    e, t, c = log_beliefs.shape
    h = alpha.shape[1]
    ll = log_likelihoods(log_beliefs.reshape(e * t, c), alpha, floor).view(e, t, c, h)
    first = torch.full((e, 1, h), 1.0 / h, device=ll.device)
    later = nn.functional.one_hot(actions[:, 1:].clamp(min=0), h).to(ll.dtype)
    per_view = (ll * torch.cat([first, later], 1)[:, :, None, :]).sum(-1)  # (E, T, C)
    if weights is not None:
        per_view = per_view * weights[..., None]
    return torch.log_softmax(per_view.cumsum(1), dim=-1)
