"""The network: Table 2's sizes, the belief layers' equations, and the paper's NB argument."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.special import digamma, gammaln
from scipy.stats import dirichlet

from daor.model import DAORNetwork, DirichletFusion, NaiveBayesFusion, dirichlet_log_pdf
from daor.model.dirichlet import BELIEF_FLOOR, floored_log

# Table 2 of the paper, C = 136 classes, H = 10 actions: (layer, units, parameters).
TABLE2 = [
    ("conv1", (64, 30, 30), 3 * 7 * 7 * 64 + 64),  # "9K"
    ("conv2", (128, 13, 13), 64 * 5 * 5 * 128 + 128),  # "204K"
    ("conv3", (256, 11, 11), 128 * 3 * 3 * 256 + 256),  # "294K"
    ("relu1", (256,), 30976 * 256 + 256),  # "7M", 30976 inputs
    ("relu2", (256,), 256 * 256 + 256),  # "65K"
    ("softmax", (136,), 256 * 136 + 136),  # "34K"
    ("state", (1360,), 1360 * 136),  # "184K": α, C×H units of C parameters
    ("relu3", (256,), (1360 + 256) * 256 + 256),  # "413K"
    ("relu4", (256,), 256 * 256 + 256),  # "65K"
    ("lu", (10,), 256 * 10 + 10),  # "2K"
]


def count(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def test_table2_units_and_parameters() -> None:
    net = DAORNetwork(136, 10, "dirichlet")
    t = net.trunk
    layers = {
        "conv1": t.conv[0],
        "conv2": t.conv[1],
        "conv3": t.conv[2],
        "relu1": t.relu1,
        "relu2": t.relu2,
        "softmax": t.softmax,
        "state": net.fusion,
        "relu3": net.head.relu3,
        "relu4": net.head.relu4,
        "lu": net.head.lu,
    }
    for name, _, params in TABLE2:
        assert count(layers[name]) == params, name
    x = torch.zeros(2, 3, 64, 64)
    for block, (_, units, _) in zip(t.conv, TABLE2[:3], strict=True):
        x = block(x)
        assert tuple(x.shape[1:]) == units
    assert t.relu1.in_features == 30976
    step = net.step(torch.zeros(2, 64, 64, 3, dtype=torch.uint8), net.initial_state(2), None)
    assert net.fusion.action_input(step.state).shape == (2, 1360)
    assert step.q.shape == (2, 10) and step.label_log_posterior.shape == (2, 136)


def test_naive_bayes_network_keeps_the_rest_of_the_network() -> None:
    nb = DAORNetwork(136, 10, "nb")
    dr = DAORNetwork(136, 10, "dirichlet")
    assert count(nb.trunk) == count(dr.trunk)
    assert nb.head.relu3.in_features == 136 + 256  # the NB state is C wide
    assert count(nb.fusion) == 0


def test_dirichlet_log_pdf_matches_scipy() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        c = int(rng.integers(2, 12))
        alpha = rng.uniform(0.2, 20.0, size=c)
        b = rng.dirichlet(np.ones(c))
        ours = dirichlet_log_pdf(torch.tensor(np.log(b)), torch.tensor(alpha)).item()
        assert ours == pytest.approx(dirichlet.logpdf(b, alpha), rel=1e-9, abs=1e-9)


def test_dirichlet_alpha_gradient_matches_eq9() -> None:
    """d/dα_k Σ_n log Dir(B_n; α) = N ψ(Σα) − N ψ(α_k) + Σ_n log B_nk (eq. 9)."""
    rng = np.random.default_rng(1)
    c, n = 7, 13
    alpha_np = rng.uniform(0.5, 5.0, size=c)
    beliefs = rng.dirichlet(np.ones(c), size=n)
    alpha = torch.tensor(alpha_np, requires_grad=True)
    dirichlet_log_pdf(torch.tensor(np.log(beliefs)), alpha).sum().backward()
    expected = n * digamma(alpha_np.sum()) - n * digamma(alpha_np) + np.log(beliefs).sum(0)
    np.testing.assert_allclose(alpha.grad.numpy(), expected, rtol=1e-9, atol=1e-9)
    value = (
        n * (gammaln(alpha_np.sum()) - gammaln(alpha_np).sum())
        + ((alpha_np - 1) * np.log(beliefs)).sum()
    )
    assert dirichlet_log_pdf(torch.tensor(np.log(beliefs)), alpha).sum().item() == pytest.approx(
        value
    )


def test_layer_log_likelihoods_equal_the_per_unit_pdf() -> None:
    torch.manual_seed(0)
    fusion = DirichletFusion(5, 3)
    with torch.no_grad():
        fusion.log_alpha.normal_(0.5, 0.5)
    log_b = torch.log_softmax(torch.randn(4, 5, dtype=torch.float64), -1).float()
    ll = fusion.log_likelihoods(log_b)
    floored = floored_log(log_b)
    for o in range(5):
        for a in range(3):
            ref = dirichlet_log_pdf(floored, fusion.alpha[o, a])
            torch.testing.assert_close(ll[:, o, a], ref, rtol=1e-4, atol=1e-4)


def test_initial_alpha_makes_dirichlet_equal_naive_bayes() -> None:
    torch.manual_seed(0)
    dr, nb = DirichletFusion(6, 4), NaiveBayesFusion(6, 4)
    s_dr, s_nb = dr.initial_state(3), nb.initial_state(3)
    for t in range(5):
        log_b = torch.log_softmax(torch.randn(3, 6), -1)
        action = None if t == 0 else torch.randint(4, (3,))
        s_dr, s_nb = dr.update(s_dr, log_b, action), nb.update(s_nb, floored_log(log_b), action)
    torch.testing.assert_close(
        dr.label_log_posterior(s_dr), nb.label_log_posterior(s_nb), rtol=1e-4, atol=1e-4
    )


def test_repeated_view_sharpens_naive_bayes_but_not_a_calibrated_dirichlet() -> None:
    """The paper's argument: NB's state changes with repeats of one image. Two objects that
    both produce ambiguous beliefs near (0.6, 0.4) have the same Dirichlet; repeats of that
    belief then leave the Dirichlet posterior where it was, while NB grows certain."""
    belief = torch.tensor([[0.6, 0.4]]).log()
    nb = NaiveBayesFusion(2, 1)
    dr = DirichletFusion(2, 1)
    with torch.no_grad():
        dr.log_alpha.copy_(torch.tensor([[[6.0, 4.0]], [[6.0, 4.0]]]).log())
    s_nb, s_dr = nb.initial_state(1), dr.initial_state(1)
    nb_first = dr_first = None
    for k in range(10):
        action = None if k == 0 else torch.zeros(1, dtype=torch.long)
        s_nb, s_dr = nb.update(s_nb, belief, action), dr.update(s_dr, belief, action)
        if k == 0:
            nb_first = nb.label_log_posterior(s_nb).exp()
            dr_first = dr.label_log_posterior(s_dr).exp()
    nb_last = nb.label_log_posterior(s_nb).exp()
    assert nb_first[0, 0].item() == pytest.approx(0.6, abs=1e-3)
    assert nb_last[0, 0].item() > 0.98  # (0.6/0.4)^10 : 1
    torch.testing.assert_close(dr.label_log_posterior(s_dr).exp(), dr_first)
    torch.testing.assert_close(dr_first, torch.tensor([[0.5, 0.5]]))


def test_first_view_counts_once_and_state_columns_are_posteriors() -> None:
    torch.manual_seed(2)
    fusion = DirichletFusion(4, 3)
    with torch.no_grad():
        fusion.log_alpha.normal_(0.3, 0.3)
    log_b = torch.log_softmax(torch.randn(2, 4), -1)
    state = fusion.update(fusion.initial_state(2), log_b, None)
    ll = fusion.log_likelihoods(log_b)
    torch.testing.assert_close(state.sum(-1), ll.mean(-1))  # geometric mean over actions
    cols = fusion.action_input(state).view(2, 4, 3)
    torch.testing.assert_close(cols.sum(1), torch.ones(2, 3))


def test_zero_beliefs_are_safe_and_alpha_positive() -> None:
    fusion = DirichletFusion(3, 2)
    belief = torch.tensor([[1.0, 0.0, 0.0]])
    state = fusion.update(fusion.initial_state(1), belief.log(), torch.tensor([1]))
    assert torch.isfinite(state).all()
    assert torch.isfinite(fusion.negative_log_likelihood(belief.log(), torch.tensor([0]), None))
    assert floored_log(torch.tensor([[0.0, 1.0]]).log()).exp().sum().item() == pytest.approx(1.0)
    assert floored_log(torch.tensor([[0.0, 1.0]]).log())[0, 0].exp().item() == pytest.approx(
        BELIEF_FLOOR / (1 + 2 * BELIEF_FLOOR)
    )
    with torch.no_grad():
        fusion.log_alpha.fill_(-50.0)
    assert (fusion.alpha > 0).all()


def test_belief_store_network_skips_the_trunk() -> None:
    net = DAORNetwork(5, 10, "dirichlet", image_size=None)
    assert net.trunk is None and net.visual_parameters() == []
    beliefs = torch.softmax(torch.randn(3, 5), -1)
    out = net.step(beliefs, net.initial_state(3), None)
    assert out.logits is None and out.q.shape == (3, 10)
    torch.testing.assert_close(out.features, beliefs)


def test_fast_local_response_norm_equals_torchs() -> None:
    """The trunk's LRN (a faster channel-window mean) gives torch's values and gradients."""
    from daor.model.trunk import LocalResponseNorm

    torch.manual_seed(0)
    for size in (1, 2, 3, 5):
        x = torch.randn(2, 7, 5, 4, requires_grad=True)
        y = x.detach().clone().requires_grad_(True)
        ours = LocalResponseNorm(size, alpha=1e-4, beta=0.75, k=2.0)(x)
        ref = torch.nn.LocalResponseNorm(size, alpha=1e-4, beta=0.75, k=2.0)(y)
        torch.testing.assert_close(ours, ref, rtol=0, atol=0)
        g = torch.randn_like(ours)
        ours.backward(g)
        ref.backward(g)
        torch.testing.assert_close(x.grad, y.grad, rtol=1e-6, atol=1e-7)


def test_head_reinitialise_is_seeded_and_leaves_the_global_generator() -> None:
    from daor.model.action_head import ActionHead

    a, b = ActionHead(20, 8, 10, hidden=16), ActionHead(20, 8, 10, hidden=16)
    before = torch.get_rng_state()
    a.reinitialise(5)
    b.reinitialise(5)
    assert torch.equal(torch.get_rng_state(), before)
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(pa, pb)
    b.reinitialise(6)
    assert not torch.equal(a.lu.weight, b.lu.weight)
