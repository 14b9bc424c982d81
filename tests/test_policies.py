"""Policies: valid actions, the no-revisit rule, determinism under a seed."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from daor.env.rotation import RotationEnv
from daor.evaluation.accuracy import POLICIES, evaluate
from daor.evaluation.trained_run import TrainedRun
from daor.policies import GreedyPolicy, RandomPolicy, SequentialPolicy, Situation
from daor.train import preset, train


@pytest.fixture(scope="module")
def toy_run(toy_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("run") / "dn"
    return train(preset("quick", data=str(toy_path), out=str(out), trunk_epochs=2,
                        head_iterations=2, head_batch=16, no_revisit=True), tensorboard=False)


def situation(allowed: torch.Tensor, seed: int = 0) -> Situation:
    b, h = allowed.shape
    g = torch.Generator().manual_seed(seed)
    return Situation(t=0, q=torch.randn(b, h, generator=g), allowed=allowed,
                     label_log_posterior=torch.log_softmax(torch.randn(b, 3, generator=g), -1),
                     current=torch.zeros(b, dtype=torch.long),
                     candidates=torch.randint(0, 5, (b, h), generator=g),
                     labels=torch.zeros(b, dtype=torch.long), generator=g)


def test_simple_policies_choose_only_allowed_actions() -> None:
    g = torch.Generator().manual_seed(1)
    allowed = torch.rand(500, 10, generator=g) < 0.3
    allowed[allowed.sum(1) == 0, 3] = True
    s = situation(allowed)
    for policy in (GreedyPolicy(), RandomPolicy(), SequentialPolicy(tuple(range(-5, 5)))):
        a = policy.act(s)
        assert a.shape == (500,) and a.dtype == torch.long
        assert allowed[torch.arange(500), a].all(), policy.name


def test_greedy_takes_the_best_allowed_value() -> None:
    q = torch.tensor([[1.0, 5.0, 3.0], [1.0, 5.0, 3.0]])
    s = situation(torch.tensor([[True, True, True], [True, False, True]]))
    s.q = q
    assert GreedyPolicy().act(s).tolist() == [1, 2]


def test_sequential_moves_to_the_next_frame_and_turns_back_at_the_end() -> None:
    policy = SequentialPolicy((-0.2, -0.1, 0.1, 0.2))
    s = situation(torch.ones(2, 4, dtype=torch.bool))
    s.current = torch.tensor([5, 9])
    s.candidates = torch.tensor([[3, 4, 6, 7], [7, 8, 9, 9]])  # episode 2 is at the track's end
    assert policy.act(s).tolist() == [2, 1]


def _replay_and_check_allowed(env: RotationEnv, start: torch.Tensor, actions: torch.Tensor):
    env.reset(start=start)
    for t in range(actions.shape[1]):
        allowed = env.allowed()
        assert allowed[torch.arange(len(start)), actions[:, t]].all()
        env.step(actions[:, t])


@pytest.mark.slow
@pytest.mark.parametrize("no_revisit", [False, True])
def test_every_policy_respects_the_rule_and_is_deterministic(toy_run: Path, toy_path: Path,
                                                             no_revisit: bool) -> None:
    run = TrainedRun.load(toy_run)
    first, _ = evaluate(run, list(POLICIES), no_revisit, horizon=5, seed=3)
    again, _ = evaluate(run, list(POLICIES), no_revisit, horizon=5, seed=3)
    check = RotationEnv(toy_path, "test", "left", no_revisit=no_revisit)
    for a, b in zip(first, again, strict=True):
        assert torch.equal(a.record.actions, b.record.actions), a.policy
        assert a.accuracy == b.accuracy
        assert ((a.record.actions >= 0) & (a.record.actions < 10)).all()
        _replay_and_check_allowed(check, a.record.start, a.record.actions)
        if no_revisit:  # with 24-frame tracks an unseen frame is always within reach
            f = a.record.frames.sort(1).values
            assert ((f[:, 1:] != f[:, :-1]).all(1)).float().mean() > 0.9, a.policy
    # another seed draws other random turns (compared by name, whatever the order of POLICIES)
    other, _ = evaluate(run, ["random"], no_revisit, horizon=5, seed=4)
    same_seed = {r.policy: r for r in first}["random"]
    assert not torch.equal(other[0].record.actions, same_seed.record.actions)
