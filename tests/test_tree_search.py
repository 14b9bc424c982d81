"""Belief tree search and the BTS policy: known answers, the search against every sequence
evaluated directly, and a planned policy that is deterministic and keeps to the rules."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from same_tensors import assert_same_tensors

from daor.bts.plan import PlanConfig, fuse_with, plan
from daor.bts.policy import load_policy
from daor.bts.search import LOG_FLOOR, TIE_BREAK, beam_width, search
from daor.cli import main
from daor.data.store.tracks import TrackArrays, write_store
from daor.env.rotation import RotationEnv
from daor.evaluation.accuracy import evaluate
from daor.evaluation.trained_run import TrainedRun
from daor.model.dirichlet import BELIEF_FLOOR
from daor.model.network import DAORNetwork
from daor.run.directory import BTS_WEIGHTS, bts_dir
from daor.train import preset, train

# One track of `a` (label 0), five frames at angles 0..4, two actions (-1, +1 rad).
BELIEFS = [[0.9, 0.1], [0.4, 0.6], [0.5, 0.5], [0.7, 0.3], [0.6, 0.4]]


def line_store(path: Path) -> Path:
    n = len(BELIEFS)
    return write_store(path, TrackArrays(
        class_names=["a", "b"], frame_track=np.zeros(n, dtype=np.int32),
        frame_angle=np.arange(n, dtype=np.float32), track_label=np.array([0], dtype=np.int32),
        track_arm=np.array(["left"]), track_session=np.array(["day1"]),
        track_split=np.array(["train"]), beliefs=np.array(BELIEFS, dtype=np.float32)))


def nb_posterior_of_a(frames: list[int]) -> float:
    """P(a | views) by hand: the product of the floored beliefs, normalised."""
    floored = [[(p + BELIEF_FLOOR) / (1 + 2 * BELIEF_FLOOR) for p in BELIEFS[f]] for f in frames]
    pa, pb = math.prod(b[0] for b in floored), math.prod(b[1] for b in floored)
    return pa / (pa + pb)


def line_search(tmp_path: Path, objective: str, gamma: float):
    env = RotationEnv(line_store(tmp_path / "line.h5"), "train", "left", actions=(-1.0, 1.0))
    net = DAORNetwork(2, 2, "nb", image_size=None)
    log_b, _, _ = net.perceive_frames(env.observations)
    return search(fuse_with(net), net.initial_state(1), log_b, env.next_frame, env.frame_label,
                  torch.tensor([2]), depth=2, gamma=gamma, objective=objective)


def test_the_search_finds_the_known_best_sequence(tmp_path: Path) -> None:
    # From f2 (an even belief): +1, +1 sees f3 then f4; P(a) = .7, then .7·.6 / (.7·.6 + .3·.4)
    result = line_search(tmp_path, "posterior", gamma=1.0)
    actions, posts = result.best_sequence()
    assert actions.tolist() == [[1, 1]]
    by_hand = math.log(nb_posterior_of_a([2, 3])) + math.log(nb_posterior_of_a([2, 3, 4]))
    assert float(result.best_value[0]) == pytest.approx(by_hand, abs=1e-5)
    assert posts[0, :, 0].exp().tolist() == pytest.approx(
        [0.5, nb_posterior_of_a([2, 3]), nb_posterior_of_a([2, 3, 4])], abs=1e-5)
    assert result.nodes == 2 + 4  # exhaustive: H + H²
    # eq. 11: +1, +1 both right (1 + γ); +1, -1 too, and the true label's posterior breaks the tie
    result = line_search(tmp_path, "reward", gamma=0.9)
    assert result.best_sequence()[0].tolist() == [[1, 1]]
    tie = math.log(nb_posterior_of_a([2, 3])) + 0.9 * math.log(nb_posterior_of_a([2, 3, 4]))
    assert float(result.best_value[0]) == pytest.approx(1.9 + TIE_BREAK * tie, abs=1e-6)


def test_beam_width_keeps_to_the_budget() -> None:
    assert beam_width(3, 10, 1110) >= 100  # exhaustive: 10 + 100 + 1000 nodes
    beam = beam_width(5, 10, 4000)  # levels of 10, 100, min(1000, 10 b), 10 b, 10 b nodes
    assert 10 + 100 + 1000 + 2 * 10 * beam <= 4000 < 10 + 100 + 1000 + 2 * 10 * (beam + 1)


def _direct_values(net: DAORNetwork, env: RotationEnv, log_b: torch.Tensor, start: int,
                   depth: int, gamma: float) -> dict[tuple[int, ...], float]:
    """Every allowed sequence from `start`, played in the environment: its value (eq. 11
    with the tie break), computed step by step without the search."""
    values = {}
    for seq in itertools.product(range(env.num_actions), repeat=depth):
        env.reset(start=torch.tensor([start]))
        label = int(env.labels()[0])
        state = net.fusion.update(net.initial_state(1), log_b[env.frame], None)
        value, ok = 0.0, True
        for t, a in enumerate(seq):
            ok &= bool(env.allowed()[0, a])
            env.step(torch.tensor([a]))
            state = net.fusion.update(state, log_b[env.frame], torch.tensor([a]))
            post = net.fusion.label_log_posterior(state)[0]
            reward = 1.0 if int(post.argmax()) == label else -1.0
            value += gamma**t * (reward + TIE_BREAK * max(float(post[label]), LOG_FLOOR))
        if ok:
            values[seq] = value
    return values


@pytest.mark.parametrize("no_revisit", [False, True])
def test_no_sequence_beats_the_search(toy_path: Path, no_revisit: bool) -> None:
    actions = (-0.3, -0.1, 0.1, 0.3)
    env = RotationEnv(toy_path, "train", "left", actions=actions, no_revisit=no_revisit)
    torch.manual_seed(0)
    net = DAORNetwork(env.num_classes, len(actions), "dirichlet", image_size=64).eval()
    with torch.no_grad():
        log_b, _, _ = net.perceive_frames(env.observations)
        starts = torch.tensor([0, 5, 23])
        result = search(fuse_with(net), net.initial_state(1), log_b, env.next_frame,
                        env.frame_label, starts, depth=3, gamma=0.9, no_revisit=no_revisit)
        beamed = search(fuse_with(net), net.initial_state(1), log_b, env.next_frame,
                        env.frame_label, starts, depth=3, gamma=0.9, no_revisit=no_revisit,
                        beam=2)
        best_actions = result.best_sequence()[0]
        for i, start in enumerate(starts.tolist()):
            direct = _direct_values(net, env, log_b, start, 3, 0.9)
            best = float(result.best_value[i])
            assert best >= max(direct.values()) - 1e-5
            assert best == pytest.approx(max(direct.values()), abs=1e-5)
            assert direct[tuple(best_actions[i].tolist())] == pytest.approx(best, abs=1e-5)
            # a beam finds a sequence no better than the best, and its value is that sequence's
            assert float(beamed.best_value[i]) <= best + 1e-6
            found = tuple(beamed.best_sequence()[0][i].tolist())
            assert direct[found] == pytest.approx(float(beamed.best_value[i]), abs=1e-5)


@pytest.fixture(scope="module")
def planned_run(toy_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("bts") / "dn"
    run = train(preset("quick", data=str(toy_path), out=str(out), trunk_epochs=2,
                       head_iterations=2, head_batch=16, no_revisit=True), tensorboard=False)
    plan(run, PlanConfig(depth=3, iterations=30, checkpoint_every=10))
    return run


@pytest.mark.slow
def test_the_planned_policy_keeps_to_the_rule_and_is_deterministic(planned_run: Path,
                                                                   toy_path: Path) -> None:
    run = TrainedRun.load(planned_run)
    first, _ = evaluate(run, ["bts"], no_revisit=True, horizon=5, seed=1)
    again, _ = evaluate(run, ["bts"], no_revisit=True, horizon=5, seed=1)
    assert torch.equal(first[0].record.actions, again[0].record.actions)
    env = RotationEnv(toy_path, "test", "left", no_revisit=True)
    r = first[0].record
    env.reset(start=r.start)
    for t in range(r.actions.shape[1]):
        assert env.allowed()[torch.arange(r.start.shape[0]), r.actions[:, t]].all()
        env.step(r.actions[:, t])
    assert len(set(r.actions.flatten().tolist())) > 1  # it does not repeat one move


def test_an_interrupted_plan_resumes_to_the_same_policy(planned_run: Path,
                                                        tmp_path: Path) -> None:
    import shutil

    run = tmp_path / "run"
    shutil.copytree(planned_run, run, ignore=shutil.ignore_patterns("policies"))

    def stop(done: int, total: int, metrics: dict) -> None:
        if done == 15:
            raise KeyboardInterrupt

    config = PlanConfig(depth=3, iterations=30, checkpoint_every=10)
    with pytest.raises(KeyboardInterrupt):
        plan(run, config, progress=stop)
    assert not (bts_dir(run) / BTS_WEIGHTS).exists()
    plan(run, config, resume=True)
    resumed, whole = load_policy(run).net.state_dict(), load_policy(planned_run).net.state_dict()
    assert_same_tensors(resumed, whole)
    assert load_policy(run).net.constructor_args["hidden"] == config.hidden


def test_a_finished_plan_keeps_what_is_read_and_its_resume_changes_nothing(
        planned_run: Path) -> None:
    """The searched examples and the checkpoint are read only by a resume: a finished plan
    has removed them, and resuming it rewrites nothing (nor searches again)."""
    out = bts_dir(planned_run)
    assert sorted(p.name for p in out.iterdir()) == ["config.json", "policy.safetensors",
                                                     "summary.json"]
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    plan(planned_run, PlanConfig(depth=3, iterations=30, checkpoint_every=10), resume=True)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_plan_and_evaluate_from_the_command_line(planned_run: Path, tmp_path: Path,
                                                 capsys) -> None:
    import shutil

    run = tmp_path / "run"
    shutil.copytree(planned_run, run, ignore=shutil.ignore_patterns("policies"))
    assert main(["evaluate", str(run), "--policy", "bts"]) == 2
    assert "run `daor plan RUN` first" in capsys.readouterr().err
    assert main(["plan", str(run), "--depth", "2", "--iterations", "5", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "tree search, true label" in out and "one-step oracle" in out
    assert main(["plan", str(run), "--depth", "2", "--iterations", "5", "--no-progress"]) == 2
    assert "--resume" in capsys.readouterr().err  # a second plan needs --resume
    assert main(["plan", str(run), "--depth", "0", "--no-progress"]) == 2
    assert "--depth must be at least 1" in capsys.readouterr().err
    assert main(["evaluate", str(run), "--policy", "bts", "--no-revisit"]) == 0
    assert "policy bts" in capsys.readouterr().out
    assert main(["plan", str(tmp_path / "nope"), "--no-progress"]) == 2
    assert "no such run directory" in capsys.readouterr().err


TIMING_KEYS = ("search_seconds", "nodes_per_second", "train_seconds_this_session")


def _without_timings(text: str) -> dict:
    import json

    return {k: v for k, v in json.loads(text).items() if k not in TIMING_KEYS}


@pytest.mark.slow
def test_plan_and_reproduce_leave_the_same_bts_files(toy_path: Path, tmp_path: Path) -> None:
    """`daor reproduce` plans each run through the same library call as `daor plan`: the plan
    of a run made by `daor reproduce`, redone by `daor plan` on a copy of the run, leaves the
    same files (timings aside)."""
    import json
    import shutil

    from daor.run.directory import BTS_SUMMARY, EVAL_DIR
    from daor.run.weights import read_safetensors

    exp = tmp_path / "exp"
    assert main(["reproduce", "--data", str(toy_path), "--out", str(exp), "--arms", "left",
                 "--variants", "DN", "--set", "trunk_epochs=2", "--set", "head_iterations=2",
                 "--set", "head_batch=16", "--no-progress"]) == 0
    ran = exp / "runs" / "DN-left-s0"
    copy = tmp_path / "copy"
    shutil.copytree(ran, copy)
    shutil.rmtree(bts_dir(copy))
    oracle_train = [p.name for p in (ran / EVAL_DIR).glob("oracle-*-train.json")]
    assert oracle_train
    for name in oracle_train:
        (copy / EVAL_DIR / name).unlink()
    assert main(["plan", str(copy), "--no-progress"]) == 0
    a, b = bts_dir(ran), bts_dir(copy)
    assert sorted(p.name for p in a.iterdir()) == sorted(p.name for p in b.iterdir())
    (wmeta_a, w_a), (wmeta_b, w_b) = read_safetensors(a / BTS_WEIGHTS), read_safetensors(
        b / BTS_WEIGHTS)
    assert wmeta_a == wmeta_b and w_a.keys() == w_b.keys()
    assert_same_tensors(w_a, w_b)
    assert (a / "config.json").read_text() == (b / "config.json").read_text()
    assert _without_timings((a / BTS_SUMMARY).read_text()) == _without_timings(
        (b / BTS_SUMMARY).read_text())
    for name in oracle_train:
        assert json.loads((ran / EVAL_DIR / name).read_text()) == json.loads(
            (copy / EVAL_DIR / name).read_text())


@pytest.mark.slow
def test_a_plan_searches_from_every_kth_frame_beyond_its_start_cap(toy_path: Path,
                                                                   tmp_path: Path) -> None:
    import json

    from daor.bts.plan import LEVEL_STATE_BYTES, search_chunk, search_starts

    assert search_chunk(128, 144, 10, 20 * 10) == 128  # the small store's Dirichlet runs
    assert search_chunk(128, 144, 10, 136 * 10) == LEVEL_STATE_BYTES // (4 * 144 * 10 * 1360)
    assert search_chunk(128, 10**9, 10, 1360) == 1
    assert search_starts(10, 4).tolist() == [0, 3, 6, 9]
    assert search_starts(10, 10).tolist() == list(range(10))
    run = train(preset("quick", data=str(toy_path), out=str(tmp_path / "run"), trunk_epochs=1,
                       head_iterations=1, head_batch=16), tensorboard=False)
    frames = RotationEnv(toy_path, "train", "left").num_frames
    out = plan(run, PlanConfig(depth=2, iterations=2, max_starts=frames // 3))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == frames
    assert summary["starts"] == len(search_starts(frames, frames // 3)) <= frames // 3
    assert summary["nodes"] == pytest.approx(summary["nodes_per_start"] * summary["starts"])
