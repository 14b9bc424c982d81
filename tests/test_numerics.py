"""Numerics of the two belief layers, under hypothesis.

* Posteriors are finite and sum to 1 for any beliefs: random, one-hot (exact zeros), uniform,
  and over long sequences (500 fusions).
* Dirichlet fusion does not depend on the order of the observations.
* Naive Bayes, kept in log space, never underflows (1000 near-one-hot fusions).
* α stays positive through training, even with a huge learning rate.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from daor.model.dirichlet import DirichletFusion
from daor.model.naive_bayes import NaiveBayesFusion

SETTINGS = settings(deadline=None, max_examples=40,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
FUSIONS = {"nb": NaiveBayesFusion, "dirichlet": DirichletFusion}


def beliefs_strategy(max_classes: int = 6, max_frames: int = 12):
    """(C, H, beliefs (T, C) float64 numpy, actions (T,)): any mix of random, one-hot,
    uniform and nearly one-hot rows."""

    @st.composite
    def build(draw: st.DrawFn) -> tuple[int, int, np.ndarray, np.ndarray]:
        c = draw(st.integers(2, max_classes))
        h = draw(st.integers(1, 5))
        t = draw(st.integers(1, max_frames))
        rows = []
        for _ in range(t):
            kind = draw(st.sampled_from(["random", "one-hot", "uniform", "near-one-hot"]))
            if kind == "random":
                raw = draw(st.lists(st.floats(0.0, 1e6, allow_nan=False), min_size=c,
                                    max_size=c).filter(lambda v: sum(v) > 0))
                row = np.array(raw) / np.sum(raw)
            elif kind == "one-hot":
                row = np.eye(c)[draw(st.integers(0, c - 1))]
            elif kind == "uniform":
                row = np.full(c, 1.0 / c)
            else:
                eps = draw(st.floats(1e-30, 1e-3))
                row = np.full(c, eps)
                row[draw(st.integers(0, c - 1))] = 1.0
                row /= row.sum()
            rows.append(row)
        actions = np.array(draw(st.lists(st.integers(0, h - 1), min_size=t, max_size=t)))
        return c, h, np.stack(rows), actions

    return build()


def log_beliefs(beliefs: np.ndarray) -> torch.Tensor:
    """log B as float32, with -inf where B is exactly 0 (what a stored one-hot belief gives)."""
    with np.errstate(divide="ignore"):
        return torch.as_tensor(np.log(beliefs), dtype=torch.float32)


def fuse(fusion: torch.nn.Module, logb: torch.Tensor, actions: np.ndarray,
         first_without_action: bool = True) -> torch.Tensor:
    """Fuse the rows of `logb` (T, C) one by one; returns the final state (batch of one)."""
    state = fusion.initial_state(1)
    for i in range(logb.shape[0]):
        action = None if (i == 0 and first_without_action) else torch.tensor([int(actions[i])])
        state = fusion.update(state, logb[i : i + 1], action)
    return state


def assert_posterior_ok(fusion: torch.nn.Module, state: torch.Tensor) -> None:
    log_post = fusion.label_log_posterior(state)
    post = log_post.exp()
    assert torch.isfinite(state).all(), state
    assert torch.isfinite(log_post).all(), log_post
    assert (post >= 0).all()
    assert float(post.sum()) == pytest.approx(1.0, abs=1e-5)
    action_input = fusion.action_input(state)
    assert torch.isfinite(action_input).all()


@pytest.mark.parametrize("encoding", sorted(FUSIONS))
@SETTINGS
@given(data=beliefs_strategy())
def test_posterior_finite_and_normalised(encoding: str, data) -> None:
    c, h, beliefs, actions = data
    fusion = FUSIONS[encoding](c, h)
    logb = log_beliefs(beliefs)
    if encoding == "nb":
        # Naive Bayes fuses log beliefs as given; the network floors them first (as for
        # Dirichlet), so exact zeros never reach it. Feed what the network would feed.
        from daor.model.dirichlet import floored_log

        logb = floored_log(logb)
    state = fusion.initial_state(1)
    assert_posterior_ok(fusion, state)
    for i in range(len(beliefs)):
        action = None if i == 0 else torch.tensor([int(actions[i])])
        state = fusion.update(state, logb[i : i + 1], action)
        assert_posterior_ok(fusion, state)


@pytest.mark.parametrize("encoding", sorted(FUSIONS))
@settings(deadline=None, max_examples=8)
@given(data=beliefs_strategy(max_frames=4), seed=st.integers(0, 2**16))
def test_long_sequences_stay_finite(encoding: str, data, seed: int) -> None:
    """500 fusions, cycling through drawn beliefs and random actions (and random α for
    Dirichlet), keep the posterior finite and normalised."""
    from daor.model.dirichlet import floored_log

    c, h, beliefs, _ = data
    fusion = FUSIONS[encoding](c, h)
    g = torch.Generator().manual_seed(seed)
    if encoding == "dirichlet":
        with torch.no_grad():
            fusion.log_alpha.copy_(torch.randn(fusion.log_alpha.shape, generator=g) * 3)
    logb = floored_log(log_beliefs(beliefs))
    actions = torch.randint(h, (500,), generator=g)
    state = fusion.initial_state(1)
    for i in range(500):
        row = logb[i % len(logb)][None]
        state = fusion.update(state, row, None if i == 0 else actions[i : i + 1])
    assert_posterior_ok(fusion, state)


@SETTINGS
@given(data=beliefs_strategy(), seed=st.integers(0, 2**16), alpha_scale=st.floats(0.0, 3.0))
def test_dirichlet_fusion_is_order_free(data, seed: int, alpha_scale: float) -> None:
    """Permuting the (belief, action) pairs gives the same state, for any α."""
    c, h, beliefs, actions = data
    fusion = DirichletFusion(c, h)
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        fusion.log_alpha.add_(torch.randn(fusion.log_alpha.shape, generator=g) * alpha_scale)
    logb = log_beliefs(beliefs)
    order = torch.randperm(len(beliefs), generator=g).numpy()
    a = fuse(fusion, logb, actions, first_without_action=False)
    b = fuse(fusion, logb[order], actions[order], first_without_action=False)
    scale = max(1.0, float(a.abs().max()))
    torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-4 * scale)
    torch.testing.assert_close(fusion.label_log_posterior(a), fusion.label_log_posterior(b),
                               rtol=1e-4, atol=1e-3)


@SETTINGS
@given(data=beliefs_strategy(max_frames=6), seed=st.integers(0, 2**16))
def test_dirichlet_batch_equals_one_by_one(data, seed: int) -> None:
    """Fusing a batch of sequences at once equals fusing each alone (no cross-talk)."""
    c, h, beliefs, actions = data
    fusion = DirichletFusion(c, h)
    logb = log_beliefs(beliefs)
    state = fusion.initial_state(len(beliefs))
    batch = fusion.update(state, logb, torch.as_tensor(actions))
    for i in range(len(beliefs)):
        alone = fusion.update(fusion.initial_state(1), logb[i : i + 1],
                              torch.as_tensor(actions[i : i + 1]))
        torch.testing.assert_close(batch[i : i + 1], alone)


@settings(deadline=None, max_examples=10)
@given(c=st.integers(2, 20), eps=st.floats(1e-38, 1e-6), seed=st.integers(0, 2**16))
def test_naive_bayes_never_underflows(c: int, eps: float, seed: int) -> None:
    """1000 fusions of near-one-hot beliefs (the peak class chosen at random each time, so the
    product of raw probabilities would be far below the smallest float) stay finite and
    normalised in log space."""
    fusion = NaiveBayesFusion(c, 3)
    g = torch.Generator().manual_seed(seed)
    peaks = torch.randint(c, (1000,), generator=g)
    state = fusion.initial_state(1)
    for peak in peaks.tolist():
        belief = torch.full((1, c), eps, dtype=torch.float64)
        belief[0, peak] = 1.0
        logb = (belief / belief.sum()).log().float()
        state = fusion.update(state, logb)
    assert_posterior_ok(fusion, state)
    counts = torch.bincount(peaks, minlength=c)
    # the most frequent peak wins (ties: any of them)
    assert counts[int(state.argmax())] == counts.max()


def test_naive_bayes_same_peak_1000_times() -> None:
    """The one class seen every time ends at posterior 1, the others at exp(-huge) = 0, not NaN."""
    fusion = NaiveBayesFusion(4, 3)
    logb = torch.tensor([[0.0, -80.0, -80.0, -80.0]])  # float32 exp(-80) is subnormal
    state = fusion.initial_state(1)
    for _ in range(1000):
        state = fusion.update(state, logb)
    post = fusion.label_log_posterior(state).exp()
    assert torch.isfinite(fusion.label_log_posterior(state)).all()
    assert float(post[0, 0]) == pytest.approx(1.0)


# ---------------------------------------------------------------- α through training


@pytest.mark.parametrize(
    ("optimizer", "alpha_lr"),
    [
        ("adam", 10.0),  # 500x the quick preset's 0.02
        ("sgd", 1.0),  # 100x the paper preset's 0.01
        ("sgd", 10.0),  # one step moves log α past float32's exp range without the clamp
        ("adam", 1e4),
    ],
)
def test_alpha_positive_under_huge_learning_rate(tmp_path: Path, optimizer: str,
                                                 alpha_lr: float) -> None:
    """A few steps of Algorithm 1 with a huge alpha_lr leave α finite and positive (α = exp(ρ)).

    The paper preset learns α online and refits nothing afterwards, so the α saved is the one
    those steps left."""
    from daor.data.sim.toy import make_toy
    from daor.data.store.tracks import write_store
    from daor.run.config import preset
    from daor.run.weights import load_weights
    from daor.train.run import train

    store = write_store(tmp_path / "toy.h5",
                        make_toy(seed=0, num_objects=3, frames_per_track=8, image_size=24))
    config = preset("paper", data=str(store), out=str(tmp_path / "run"), iterations=3,
                    batch_size=4, alpha_lr=alpha_lr, optimizer=optimizer, lr=1e-3, horizon=3)
    run = train(config, tensorboard=False)
    weights = load_weights(run)
    log_alpha = weights["fusion.log_alpha"]
    assert torch.isfinite(log_alpha).all()
    assert not torch.equal(log_alpha, torch.eye(3)[:, None, :].add(1).log().expand_as(log_alpha))
    fusion = DirichletFusion(3, log_alpha.shape[1])
    with torch.no_grad():
        fusion.log_alpha.copy_(log_alpha)
    alpha = fusion.alpha  # the α the layer uses
    assert torch.isfinite(alpha).all() and (alpha > 0).all()
    beliefs = torch.softmax(torch.randn(50, 3), -1).log()
    state = fusion.initial_state(1)
    for i in range(50):
        state = fusion.update(state, beliefs[i : i + 1], torch.tensor([i % log_alpha.shape[1]]))
    # α may be huge after such steps; the state may be extreme but never NaN
    assert not torch.isnan(state).any()
    assert not torch.isnan(fusion.label_log_posterior(state)).any()


@settings(deadline=None, max_examples=20)
@given(rho=st.floats(-30.0, 30.0))
def test_alpha_from_any_rho_is_positive(rho: float) -> None:
    fusion = DirichletFusion(3, 2)
    with torch.no_grad():
        fusion.log_alpha.fill_(rho)
    assert (fusion.alpha > 0).all()
    ll = fusion.log_likelihoods(torch.softmax(torch.randn(4, 3), -1).log())
    assert torch.isfinite(ll).all()


@pytest.mark.parametrize("encoding", sorted(FUSIONS))
@SETTINGS
@given(data=beliefs_strategy())
def test_network_on_raw_stored_beliefs(encoding: str, data) -> None:
    """Through the whole network (a belief store: no trunk), raw beliefs with exact zeros,
    unnormalised rows and conflicting one-hots give finite, normalised posteriors and Q."""
    from daor.model.network import DAORNetwork

    c, h, beliefs, actions = data
    net = DAORNetwork(c, h, encoding, image_size=None).eval()
    obs = torch.as_tensor(beliefs * 7.0, dtype=torch.float32)  # stores need not normalise
    state = net.initial_state(1)
    with torch.no_grad():
        for i in range(len(beliefs)):
            action = None if i == 0 else torch.tensor([int(actions[i])])
            out = net.step(obs[i : i + 1], state, action)
            state = out.state
            assert torch.isfinite(out.q).all()
            assert_posterior_ok(net.fusion, state)
            post = out.label_log_posterior.exp()
            assert float(post.sum()) == pytest.approx(1.0, abs=1e-5)
