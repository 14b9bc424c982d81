"""Known answers for the choices of information gain and the oracle: hand-made cases in which
different policies pick different actions."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from daor.common.errors import InputError
from daor.data.store.tracks import TrackArrays, write_store
from daor.evaluation.accuracy import evaluate
from daor.evaluation.trained_run import TrainedRun
from daor.model.dirichlet import BELIEF_FLOOR
from daor.policies import GreedyPolicy, InfoGainPolicy, LookAhead, OracleLookahead, Situation
from daor.train import preset, train


def situation(q: list[list[float]], prior: list[list[float]], candidates: list[list[int]],
              labels: list[int], look_ahead: LookAhead | None = None) -> Situation:
    q_t = torch.tensor(q)
    return Situation(t=0, q=q_t, allowed=torch.ones_like(q_t, dtype=torch.bool),
                     label_log_posterior=torch.tensor(prior).log(),
                     current=torch.zeros(len(q), dtype=torch.long),
                     candidates=torch.tensor(candidates), labels=torch.tensor(labels),
                     generator=torch.Generator().manual_seed(0), look_ahead=look_ahead)


def test_expected_entropy_by_hand() -> None:
    # view bin 0: a 90% reliable classifier; bin 1: the same answer whatever the object
    confusion = torch.tensor([[[0.9, 0.1], [0.1, 0.9]], [[0.5, 0.5], [0.5, 0.5]]])
    policy = InfoGainPolicy(confusion, candidate_bins=torch.tensor([0, 1]))
    s = situation([[1.0, 0.0]], [[0.5, 0.5]], [[1, 0]], [0])  # action 0 → bin 1, 1 → bin 0
    h = policy.expected_entropy(s.label_log_posterior, s.candidates)
    # action 1: P(ŷ) = ½ each and P(O | ŷ) = (.9, .1) or (.1, .9): H = -(.9 ln .9 + .1 ln .1)
    reliable = -(0.9 * math.log(0.9) + 0.1 * math.log(0.1))
    assert h[0].tolist() == pytest.approx([math.log(2), reliable])
    assert policy.act(s).tolist() == [1]
    assert GreedyPolicy().act(s).tolist() == [0]  # the learned values say otherwise
    # a sure prior has nothing left to learn: both actions leave it at (near) zero entropy
    sure = situation([[0.0, 0.0]], [[1.0 - 1e-9, 1e-9]], [[1, 0]], [0])
    assert policy.expected_entropy(sure.label_log_posterior, sure.candidates).max() < 1e-6


def test_expected_entropy_equals_the_direct_sum_over_labels_and_answers() -> None:
    """The closed form H(O) + E[H(Ŷ | O)] − H(Ŷ) against Σ_ŷ P(ŷ) H(P(O | ŷ)) summed out."""
    g = torch.Generator().manual_seed(3)
    bins, c, h, b = 4, 7, 5, 64
    confusion = torch.rand(bins, c, c, generator=g) ** 3
    confusion /= confusion.sum(-1, keepdim=True)
    frame_bin = torch.randint(bins, (30,), generator=g)
    log_post = torch.log_softmax(3 * torch.randn(b, c, generator=g), -1)
    candidates = torch.randint(30, (b, h), generator=g)
    got = InfoGainPolicy(confusion, frame_bin, chunk=16).expected_entropy(log_post, candidates)
    prior = log_post.exp()
    m = confusion[frame_bin[candidates]]  # (b, H, C, Ŷ)
    joint = prior[:, None, :, None] * m
    p_obs = joint.sum(2, keepdim=True)
    post = joint / p_obs
    direct = (p_obs * -(post * post.log()).sum(2, keepdim=True)).sum((2, 3))
    assert torch.allclose(got, direct, atol=1e-5)


def test_the_oracle_takes_the_action_best_for_the_true_label() -> None:
    ahead = torch.tensor([
        [[0.7, 0.3], [0.2, 0.8], [0.5, 0.5]],  # episode 0, label 0: action 0 is best
        [[0.7, 0.3], [0.2, 0.8], [0.5, 0.5]],  # episode 1, label 1: action 1 is best
    ]).log()
    calls = []
    look = LookAhead(lambda: calls.append(1) or ahead)
    s = situation([[0.0, 0.0, 9.0]] * 2, [[0.5, 0.5]] * 2, [[0, 1, 2]] * 2, [0, 1], look)
    assert GreedyPolicy().act(s).tolist() == [2, 2] and not calls  # computed only when asked
    assert OracleLookahead().act(s).tolist() == [0, 1]
    s.allowed = torch.tensor([[False, True, True], [True, False, True]])
    assert OracleLookahead().act(s).tolist() == [2, 2]  # label 1: 0.5 after action 2 > 0.3
    assert len(calls) == 1  # then kept
    with pytest.raises(InputError, match="recorded tracks"):
        OracleLookahead().act(situation([[0.0]], [[0.5, 0.5]], [[0]], [0]))


# A belief store of 3 views per track at angles 0, 1, 2 and two actions (-1, +1 rad).
# Training says the view at angle 2 tells a from b and the view at angle 0 does not; the test
# track of `a` is the other way round. From the middle frame (an even belief), information
# gain therefore turns to angle 2 (+1) and the oracle, which sees the test track's label, to
# angle 0 (-1).
TRAIN = {0: [[0.3, 0.7], [0.6, 0.4], [0.9, 0.1]], 1: [[0.2, 0.8], [0.4, 0.6], [0.1, 0.9]]}
TEST = {0: [[0.8, 0.2], [0.5, 0.5], [0.3, 0.7]], 1: [[0.5, 0.5], [0.5, 0.5], [0.5, 0.5]]}


def two_way_store(path: Path) -> Path:
    beliefs, track, angle, labels, splits = [], [], [], [], []
    tracks = [(lab, "train", rows) for lab, rows in TRAIN.items()]
    tracks += [(lab, "test", rows) for lab, rows in TEST.items()]
    for t, (label, split, rows) in enumerate(tracks):
        labels.append(label)
        splits.append(split)
        beliefs += rows
        track += [t] * len(rows)
        angle += [float(i) for i in range(len(rows))]
    n = len(tracks)
    return write_store(path, TrackArrays(
        class_names=["a", "b"], frame_track=np.array(track, dtype=np.int32),
        frame_angle=np.array(angle, dtype=np.float32),
        track_label=np.array(labels, dtype=np.int32), track_arm=np.array(["left"] * n),
        track_session=np.array(["day1"] * n), track_split=np.array(splits),
        beliefs=np.array(beliefs, dtype=np.float32)))


def test_info_gain_and_the_oracle_choose_differently_on_a_known_store(tmp_path: Path) -> None:
    store = two_way_store(tmp_path / "two-way.h5")
    run_dir = train(preset("quick", data=str(store), out=str(tmp_path / "run"), encoding="nb",
                           trunk_epochs=1, horizon=1, actions=(-1.0, 1.0),
                           validation_tracks=0, calibrate=False, head_iterations=0),
                    tensorboard=False)
    results, env = evaluate(TrainedRun.load(run_dir), ["infogain", "oracle", "sequential"],
                            no_revisit=False, horizon=1)
    middle = int(torch.nonzero((env.frame_label == 0) & (env.frame_angle == 1.0))[0])
    picked, posterior = {}, {}
    for r in results:
        i = int(torch.nonzero(r.record.start == middle)[0])
        picked[r.policy] = int(r.record.actions[i, 0])
        posterior[r.policy] = float(r.record.true_posterior[i, 1])
    assert picked == {"infogain": 1, "oracle": 0, "sequential": 1}
    # Naive Bayes from an even first view: the posterior of `a` is the next view's belief B,
    # floored as the network floors every belief: (B + ε) / (1 + 2ε)
    eps = BELIEF_FLOOR
    assert posterior["oracle"] == pytest.approx((0.8 + eps) / (1 + 2 * eps), abs=1e-6)
    assert posterior["infogain"] == pytest.approx((0.3 + eps) / (1 + 2 * eps), abs=1e-6)
