"""The Dirichlet α's form, chosen by held-out NLL of the fused label posterior.

At 136 objects the paper's full α (C·H·C = 184,960 numbers) is more than a run's held-out
beliefs can fit by eq. 9 (docs/results.md), so candidates are compared on what the state
is for, the label posterior after every view of random episodes:

- the Naive Bayes point, α = 1 + e_o (nothing fitted);
- the full α, fitted by maximum likelihood (eq. 9), where there is a held-out belief for
  every `alpha_parameters_per_belief` of its parameters;
- the shared α (one vector per object, the same for every action), fitted to the fused
  label posterior with an off-diagonal penalty λ Σ_{o≠j} (α_oj − 1)² / C, one candidate per
  λ of `alpha_penalties`. At the Naive Bayes point the penalty is 0, so where the beliefs
  say nothing the fit stays there.

Each candidate is fitted on the episodes of one half of the held-out frames and scored on
the other's, both ways (each track's frames are split into its first and its second half,
so neighbouring frames, which look alike, fall on one side; an episode belongs to the half
of its first view and counts only its views in that half). The winner is fitted again on
all of them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from daor.common.vocabulary import FULL_FORM, SHARED_FORM
from daor.env.rotation import RotationEnv
from daor.model.dirichlet import (
    LOG_ALPHA_BOUND,
    DirichletFusion,
    init_alpha,
    sequence_log_posterior,
)
from daor.train.belief_fit import random_episode_beliefs

NAIVE_BAYES = "naive_bayes"


@dataclass
class Episodes:
    """Random episodes' beliefs: log beliefs (E, T, C), actions (E, T) (−1 first), labels
    (E,), and each view's half of the held-out frames (E, T)."""

    log_beliefs: torch.Tensor
    actions: torch.Tensor
    labels: torch.Tensor
    half: torch.Tensor

    def weights(self, half: int | None) -> torch.Tensor:
        """(E, T): 1 for the views that count in `half` (None: all), else 0."""
        if half is None:
            return torch.ones_like(self.half, dtype=torch.float32)
        return ((self.half[:, :1] == half) & (self.half == half)).float()


def track_halves(env: RotationEnv) -> torch.Tensor:
    """(N,) 0 for the first half of each track's frames (in store order), 1 for the rest."""
    order = torch.argsort(env.global_frame, stable=True)
    track = env.frame_track[order]
    order = order[torch.argsort(track, stable=True)]
    track = env.frame_track[order]
    counts = torch.bincount(track)
    starts = torch.cumsum(counts, 0) - counts
    rank = torch.arange(len(order), device=track.device) - starts[track]
    halves = torch.empty_like(order)
    halves[order] = (2 * rank >= counts[track]).long()
    return halves


def sample_episodes(env: RotationEnv, log_beliefs: torch.Tensor, horizon: int,
                    episodes: int, generator: torch.Generator) -> Episodes:
    """`episodes` random episodes of `horizon` actions in `env`, whose frames' log beliefs are
    `log_beliefs` (N, C)."""
    frames, actions, labels = random_episode_beliefs(env, horizon, episodes, generator)
    return Episodes(log_beliefs[frames], actions, labels[:, 0], track_halves(env)[frames])


def fused_nll(alpha: torch.Tensor, ep: Episodes, weights: torch.Tensor) -> torch.Tensor:
    """Mean −log P(true object | the views so far) over the counted views."""
    log_post = sequence_log_posterior(ep.log_beliefs, ep.actions, alpha, weights)
    true = log_post.gather(2, ep.labels[:, None, None].expand(-1, log_post.shape[1], 1))[..., 0]
    return -(true * weights).sum() / weights.sum().clamp(min=1)


def generative_nll(fusion: DirichletFusion, ep: Episodes, weights: torch.Tensor) -> torch.Tensor:
    """Eq. 9 over the counted views, as Algorithm 1's line 18 takes it: each view's
    −log Dir(B; α_{y,a}) (the first view averaged over a), averaged over a step's views, then
    over the steps. The loop is over the few steps of an episode, not over episodes."""
    per_step = []
    for t in range(ep.actions.shape[1]):
        keep = weights[:, t] > 0
        if bool(keep.any()):
            action = None if t == 0 else ep.actions[keep, t]
            per_step.append(fusion.negative_log_likelihood(ep.log_beliefs[keep, t],
                                                           ep.labels[keep], action))
    return torch.stack(per_step).mean()


def off_diagonal_penalty(log_alpha: torch.Tensor) -> torch.Tensor:
    """Σ_{o≠j} (α_oj − 1)² / C for a shared α (C, C)."""
    c = log_alpha.shape[0]
    off = (log_alpha.exp() - 1.0) * (1.0 - torch.eye(c, device=log_alpha.device))
    return off.pow(2).sum() / c


def fit_shared(fusion: DirichletFusion, ep: Episodes, weights: torch.Tensor, penalty: float,
               steps: int, lr: float, on_step: Callable[[int], None] | None = None) -> None:
    """The shared α: full-batch Adam on its log (C, C) from the Naive Bayes point, on the
    fused NLL plus the off-diagonal penalty; set into `fusion`. All columns being equal, the
    fit fuses into one (the first view then counts once, as in H columns at 1/H)."""
    c = fusion.num_classes
    rho = init_alpha(c, 1)[:, 0].log().to(ep.log_beliefs.device).requires_grad_(True)
    one_column = Episodes(ep.log_beliefs, torch.zeros_like(ep.actions), ep.labels, ep.half)
    optimizer = torch.optim.Adam([rho], lr=lr)
    for step in range(steps):
        optimizer.zero_grad(set_to_none=True)
        log_alpha = rho.clamp(-LOG_ALPHA_BOUND, LOG_ALPHA_BOUND)
        loss = (fused_nll(log_alpha.exp()[:, None, :], one_column, weights)
                + penalty * off_diagonal_penalty(log_alpha))
        loss.backward()
        optimizer.step()
        if on_step is not None:
            on_step(step + 1)
    fusion.set_shared(rho.detach().clamp(-LOG_ALPHA_BOUND, LOG_ALPHA_BOUND))


def fit_full(fusion: DirichletFusion, ep: Episodes, weights: torch.Tensor, steps: int,
             lr: float, on_step: Callable[[int], None] | None = None) -> None:
    """The paper's full α by maximum likelihood (eq. 9): full-batch Adam on log α from the
    Naive Bayes point."""
    fusion.reset_to_naive_bayes()
    optimizer = torch.optim.Adam([fusion.log_alpha], lr=lr)
    for step in range(steps):
        optimizer.zero_grad(set_to_none=True)
        generative_nll(fusion, ep, weights).backward()
        optimizer.step()
        if on_step is not None:
            on_step(step + 1)


@dataclass(frozen=True)
class Candidate:
    """One way to set α: a form, and the penalty of a shared fit."""

    form: str  # NAIVE_BAYES, FULL_FORM or SHARED_FORM
    penalty: float = 0.0

    @property
    def name(self) -> str:
        return f"{self.form} (λ {self.penalty:g})" if self.form == SHARED_FORM else self.form


def apply(candidate: Candidate, fusion: DirichletFusion, ep: Episodes, weights: torch.Tensor,
          steps: int, lr: float, on_step: Callable[[int], None] | None = None) -> None:
    """Set `fusion`'s α as `candidate` says, fitted on the `weights` views of `ep`."""
    if candidate.form == NAIVE_BAYES:
        fusion.reset_to_naive_bayes()
    elif candidate.form == FULL_FORM:
        fit_full(fusion, ep, weights, steps, lr, on_step)
    else:
        fit_shared(fusion, ep, weights, candidate.penalty, steps, lr, on_step)


def choose_alpha(fusion: DirichletFusion, ep: Episodes, candidates: list[Candidate], steps: int,
                 lr: float, on_step: Callable[[int], None] | None = None) -> dict:
    """Score every candidate by two-fold held-out NLL of the fused label posterior, set α
    by the best, fitted on every episode; what was scored and chosen. One candidate is
    fitted on every episode without a score: there is nothing to choose."""
    scores = {}
    for cand in candidates if len(candidates) > 1 else []:
        nll = []
        for fit_half in (0, 1):
            apply(cand, fusion, ep, ep.weights(fit_half), steps, lr)
            with torch.no_grad():
                nll.append(float(fused_nll(fusion.alpha, ep, ep.weights(1 - fit_half))))
        scores[cand.name] = sum(nll) / 2
    best = min(candidates, key=lambda c: scores.get(c.name, 0.0))
    everything = ep.weights(None)

    def objective() -> float:  # what the fit of `best` lowers (the shared fit: less λ's term)
        with torch.no_grad():
            if best.form == FULL_FORM:
                return float(generative_nll(fusion, ep, everything))
            return float(fused_nll(fusion.alpha, ep, everything))

    fusion.reset_to_naive_bayes()
    before = objective()
    apply(best, fusion, ep, everything, steps, lr, on_step)
    return {"form": best.form, "penalty": best.penalty, "held_out_nll": scores,
            "objective": "eq. 9" if best.form == FULL_FORM else "fused label NLL",
            "nll_before": before, "nll": objective()}
