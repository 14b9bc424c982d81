"""The Dirichlet α's forms: the batched fused posterior, the shared fit and the held-out
choice among the forms (daor/train/alpha_choice.py)."""

from __future__ import annotations

import torch

from daor.common.vocabulary import SHARED_FORM
from daor.model.dirichlet import (
    DirichletFusion,
    floored_log,
    init_alpha,
    sequence_log_posterior,
)
from daor.train.alpha_choice import (
    NAIVE_BAYES,
    Candidate,
    Episodes,
    choose_alpha,
    fit_full,
    fused_nll,
    generative_nll,
    off_diagonal_penalty,
)

C, H, T = 5, 3, 4


def _episodes(e: int, confusion: float, seed: int = 0) -> Episodes:
    """Beliefs whose argmax is the true object's neighbour (o + 1) % C with probability
    `confusion` (a systematic mistake the shared α can undo), else the true object."""
    g = torch.Generator().manual_seed(seed)
    labels = torch.randint(0, C, (e,), generator=g)
    shifted = torch.rand(e, T, generator=g) < confusion
    peak = torch.where(shifted, (labels[:, None] + 1) % C, labels[:, None])
    logits = torch.randn(e, T, C, generator=g) + 3.0 * torch.nn.functional.one_hot(peak, C)
    actions = torch.randint(0, H, (e, T), generator=g)
    actions[:, 0] = -1
    half = torch.randint(0, 2, (e, 1), generator=g).expand(e, T).clone()
    return Episodes(torch.log_softmax(logits, -1), actions, labels, half)


def test_the_batched_fused_posterior_is_the_step_by_step_fusion() -> None:
    """sequence_log_posterior after view t equals t updates of DirichletFusion, for any α;
    at the Naive Bayes point it is the normalised sum of the floored log beliefs."""
    ep = _episodes(6, 0.3)
    fusion = DirichletFusion(C, H)
    with torch.no_grad():
        g = torch.Generator().manual_seed(1)
        fusion.log_alpha.add_(0.3 * torch.randn(C, H, C, generator=g))
    batched = sequence_log_posterior(ep.log_beliefs, ep.actions, fusion.alpha)
    state = fusion.initial_state(6)
    for t in range(T):
        action = None if t == 0 else ep.actions[:, t]
        state = fusion.update(state, ep.log_beliefs[:, t], action)
        torch.testing.assert_close(batched[:, t], fusion.label_log_posterior(state))
    nb = sequence_log_posterior(ep.log_beliefs, ep.actions, init_alpha(C, H))
    expected = torch.log_softmax(floored_log(ep.log_beliefs).cumsum(1), -1)
    torch.testing.assert_close(nb, expected)


def test_the_penalty_is_zero_at_the_naive_bayes_point_and_grows_off_it() -> None:
    point = init_alpha(C, 1)[:, 0].log()
    assert float(off_diagonal_penalty(point)) == 0.0
    moved = point.clone()
    moved[0, 1] = torch.tensor(3.0).log()  # α_01 = 3: (3 − 1)² / C
    assert float(off_diagonal_penalty(moved)) == torch.tensor(4.0 / C).item()


def test_the_shared_alpha_moves_where_the_beliefs_can_teach_it_and_stays_where_not() -> None:
    """A systematic confusion: the choice takes the shared α, whose held-out NLL is below
    the Naive Bayes point's. Beliefs with no confusion between objects: under a strong
    penalty the fit stays at 1 off the diagonal (it may still sharpen or soften the
    diagonal: that is a temperature per object)."""
    candidates = [Candidate(NAIVE_BAYES), Candidate(SHARED_FORM, 0.3)]
    fusion = DirichletFusion(C, H)
    ep = _episodes(400, 0.45)
    chosen = choose_alpha(fusion, ep, candidates, steps=150, lr=0.05)
    assert chosen["form"] == SHARED_FORM
    assert chosen["held_out_nll"]["shared (λ 0.3)"] < chosen["held_out_nll"][NAIVE_BAYES] - 0.05
    assert chosen["nll"] < chosen["nll_before"]
    assert not torch.allclose(fusion.log_alpha, init_alpha(C, H).log())
    columns = fusion.log_alpha.detach()
    assert torch.equal(columns[:, :1].expand_as(columns), columns)  # the same for every action

    honest = _episodes(400, 0.0, seed=2)
    choose_alpha(fusion, honest, [Candidate(SHARED_FORM, 30.0)], steps=150, lr=0.05)
    off = fusion.alpha[:, 0] * (1 - torch.eye(C))
    assert (off - (1 - torch.eye(C))).abs().max() < 0.1


def test_the_full_fit_lowers_eq_9_and_the_choice_scores_on_the_other_half() -> None:
    ep = _episodes(200, 0.2)
    fusion = DirichletFusion(C, H)
    before = float(generative_nll(fusion, ep, ep.weights(0)))
    fit_full(fusion, ep, ep.weights(0), steps=50, lr=0.05)
    assert float(generative_nll(fusion, ep, ep.weights(0))) < before
    # the weights of a half count only the episodes (and views) of that half
    w0, w1 = ep.weights(0), ep.weights(1)
    assert float((w0 * w1).sum()) == 0.0 and float((w0 + w1).sum()) == ep.half.numel()
    assert float(fused_nll(fusion.alpha, ep, w1)) > 0
