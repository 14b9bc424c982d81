"""The closed-loop environment `daor/LiveRotation-v0`: the Gymnasium API, determinism, and
renders at exactly the angle the policy turned to."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import daor
from daor.common.errors import InputError
from daor.data.sim.renderer import Renderer
from daor.env.actions import angle_seen
from daor.env.live import LiveRotationEnv

pytest.importorskip("pybullet")


@pytest.mark.parametrize("continuous", [False, True])
def test_check_env_passes(continuous: bool) -> None:
    env = gym.make(daor.LIVE_ENV_ID, preset="tiny", seed=0, continuous=continuous)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_same_seed_same_episode_and_different_seeds_differ() -> None:
    env = gym.make(daor.LIVE_ENV_ID, preset="tiny", seed=0)
    first, info = env.reset(seed=11)
    again, info_again = env.reset(seed=11)
    assert np.array_equal(first, again) and info["angle"] == info_again["angle"]
    frames = [env.step(7)[0] for _ in range(3)]
    env.reset(seed=11)
    assert all(np.array_equal(f, env.step(7)[0]) for f in frames)
    other, _ = env.reset(seed=12)
    assert not np.array_equal(first, other)
    env.close()


def test_a_continuous_turn_renders_exactly_that_angle() -> None:
    env = LiveRotationEnv(preset="tiny", continuous=True, seed=0)
    for label in (2, 0):  # earlier episodes leave kept bodies and shapes behind
        env.reset(seed=9, options={"label": label})
        env.step(np.array([0.2], dtype=np.float32))
    start, info = env.reset(seed=5, options={"angle": 0.1, "label": 1})
    obs, _, _, _, info = env.step(np.array([0.3], dtype=np.float32))
    assert info["angle"] == pytest.approx(0.1 + float(np.float32(0.3)))
    renderer = Renderer(env.sim.camera())
    try:
        renderer.build(env.objects[info["label"]], env.scene)
        direct = renderer.frame(info["angle"], 1)  # the second frame of the episode
        assert np.array_equal(obs, direct)  # pixel for pixel
        assert np.array_equal(start, renderer.frame(0.1, 0))
    finally:
        renderer.close()
    assert not np.array_equal(obs, start)  # the object did turn
    env.close()


def test_turns_are_clipped_to_the_joint_range_and_revisits_masked() -> None:
    env = LiveRotationEnv(preset="tiny", seed=0, no_revisit=True, joint_range=(-1.0, 1.0))
    _, info = env.reset(seed=1, options={"angle": 0.9})
    assert info["action_mask"].all()  # nothing seen but the start
    _, _, _, _, info = env.step(9)  # +π/4 from 0.9 stops at the end of the range
    assert info["angle"] == 1.0 and not info["revisit"]
    # positive turns stay at 1.0 (seen); -π/32 reaches 0.902, within π/128 of the start 0.9
    assert info["action_mask"].tolist() == [1, 1, 1, 0, 1, 0, 0, 0, 0, 0]
    _, _, _, _, info = env.step(0)  # -π/4: 0.215, unseen
    assert info["angle"] == pytest.approx(1.0 - math.pi / 4)
    env.close()


def test_angle_seen_uses_the_tolerance() -> None:
    assert angle_seen(0.5, [0.0, 0.49], 0.02) and not angle_seen(0.5, [0.0, 0.47], 0.02)


def test_episode_is_truncated_after_the_horizon_and_reward_uses_the_classifier() -> None:
    labels = []

    def classifier(images: list[np.ndarray]) -> np.ndarray:
        labels.append(len(images))
        belief = np.zeros(6)
        belief[0] = 1.0
        return belief

    env = LiveRotationEnv(preset="tiny", seed=0, horizon=2, classifier=classifier)
    env.reset(seed=2, options={"label": 0})
    _, r1, _, t1, _ = env.step(5)
    _, r2, _, t2, _ = env.step(5)
    assert (r1, r2, t1, t2) == (1.0, 1.0, False, True)
    assert labels == [2, 3]  # the classifier sees every observation so far
    with pytest.raises(RuntimeError):
        env.step(5)
    env.close()


def test_bad_options_name_the_problem() -> None:
    with pytest.raises(InputError, match="unknown preset"):
        LiveRotationEnv(preset="huge")
    with pytest.raises(InputError, match="joint_range"):
        LiveRotationEnv(preset="tiny", joint_range=(1.0, -1.0))
    env = LiveRotationEnv(preset="tiny", seed=0)
    with pytest.raises(InputError, match="label 99"):
        env.reset(options={"label": 99})
    env.close()


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory: pytest.TempPathFactory):
    """A tiny simulator store and a few-iteration quick run on it."""
    from daor.cli import main
    from daor.train import preset, train

    tmp = tmp_path_factory.mktemp("live")
    store = tmp / "tiny.h5"
    assert main(["data", "sim", str(store), "--preset", "tiny", "--workers", "1",
                 "--no-progress"]) == 0
    run = train(preset("quick", data=str(store), out=str(tmp / "run"), trunk_epochs=3,
                       head_iterations=2, head_batch=16), tensorboard=False)
    return run


@pytest.mark.slow
def test_evaluate_live_plays_the_same_episodes_for_every_policy(sim_run, capsys) -> None:
    from daor.cli import main
    from daor.evaluation.results import read_evaluation

    assert main(["evaluate", str(sim_run), "--live", "--episodes", "6", "--horizon", "3"]) == 0
    results = [read_evaluation(sim_run, p, False, "live", horizon=3)
               for p in ("daor", "random", "sequential", "infogain")]
    assert all(len(r["accuracy"]) == 4 and r["episodes"] == 6 for r in results)
    assert len({r["accuracy"][0] for r in results}) == 1  # the same first views
    assert "policy infogain" in capsys.readouterr().out


def test_evaluate_live_refuses_a_store_that_is_not_simulated(toy_path) -> None:
    from daor.evaluation.live import sim_config_of

    with pytest.raises(InputError, match="not a simulator store"):
        sim_config_of(str(toy_path))


@pytest.mark.slow
def test_sb3_example_runs_to_the_end(sim_run, tmp_path) -> None:
    pytest.importorskip("stable_baselines3")
    import subprocess
    import sys
    from pathlib import Path

    out = tmp_path / "sb3.json"
    example = Path(__file__).resolve().parents[1] / "examples" / "sb3_live.py"
    subprocess.run([sys.executable, str(example), str(sim_run), "--timesteps", "64",
                    "--episodes", "4", "--horizon", "2", "--json", str(out)], check=True)
    result = __import__("json").loads(out.read_text())
    assert len(result["ppo"]) == len(result["random"]) == 3
    assert result["ppo"][0] == result["random"][0]  # the same held-out episodes
    assert all(0.0 <= a <= 1.0 for a in result["ppo"] + result["random"])


@pytest.mark.slow
def test_recognizer_example_drives_the_live_env(sim_run) -> None:
    import subprocess
    import sys
    from pathlib import Path

    example = Path(__file__).resolve().parents[1] / "examples" / "recognizer_live.py"
    out = subprocess.run([sys.executable, str(example), str(sim_run), "--episodes", "3",
                          "--horizon", "2"], check=True, capture_output=True, text=True).stdout
    lines = out.splitlines()
    episodes = [line for line in lines if line.startswith("episode ")]
    assert [line.split(":")[0] for line in episodes] == ["episode 0", "episode 1", "episode 2"]
    for line in episodes:  # the angles seen: the first view and one per action
        assert len(line.split("angles ")[1].split()) == 3
    assert lines[-2].split() == ["actions", "0", "1", "2"]
    shares = [float(x.rstrip("%")) for x in lines[-1].split()[1:]]
    assert lines[-1].startswith("accuracy") and len(shares) == 3
    for share in shares:  # each the share of the 3 episodes that named the object
        assert any(abs(share - 100 * k / 3) < 0.06 for k in range(4)), share


def test_recognizer_no_revisit_rule_matches_the_live_mask() -> None:
    """With the joint range given, ActiveRecognizer avoids exactly the turns the env masks."""
    import torch

    from daor.model import DAORNetwork
    from daor.recognizer import ActiveRecognizer

    env = LiveRotationEnv(preset="tiny", seed=0, no_revisit=True, joint_range=(-1.0, 1.0))
    env.reset(seed=1, options={"angle": 0.9})
    _, _, _, _, info = env.step(9)
    torch.manual_seed(0)
    net = DAORNetwork(6, len(env.actions), "dirichlet", 64)
    rec = ActiveRecognizer(net, env.class_names, list(env.actions), True,
                           joint_range=env.joint_range)
    rec.seen_angles = env.seen_angles
    assert rec._allowed(env.angle).int().tolist() == info["action_mask"].tolist()
    env.close()


@pytest.mark.parametrize("joint_range", [(1.0, -1.0), (float("nan"), 1.0), (0.5, 0.5),
                                         (0.0, float("inf"))])
def test_a_reversed_or_non_finite_joint_range_is_refused_by_both(joint_range) -> None:
    """The recognizer refuses what the live environment refuses, naming the argument,
    instead of turning at every angle as if the range were empty."""
    from daor.model import DAORNetwork
    from daor.recognizer import ActiveRecognizer

    net = DAORNetwork(6, 10, "dirichlet", 64)
    with pytest.raises(ValueError, match="`joint_range`"):  # an InputError, a ValueError
        ActiveRecognizer(net, [str(i) for i in range(6)], [0.1] * 10, True,
                         joint_range=joint_range)
    with pytest.raises(InputError, match="`joint_range`"):
        LiveRotationEnv(preset="tiny", joint_range=joint_range)


def test_a_view_with_negative_strides_decides_as_its_copy() -> None:
    """img[..., ::-1] (OpenCV's BGR flip of an RGB image) is accepted and decides exactly as
    the same pixels laid out contiguously."""
    import numpy as np
    import torch

    from daor.model import DAORNetwork
    from daor.recognizer import ActiveRecognizer

    torch.manual_seed(0)
    net = DAORNetwork(6, 10, "dirichlet", 64)
    image = np.random.default_rng(0).integers(0, 256, (64, 64, 3), dtype=np.uint8)
    flipped = image[..., ::-1]
    assert any(s < 0 for s in flipped.strides)
    decisions = []
    for view in (flipped, flipped.copy()):
        rec = ActiveRecognizer(net, [str(i) for i in range(6)], [0.1 * i for i in range(10)],
                               False)
        decisions.append(rec.observe(view))
    assert np.array_equal(decisions[0].belief, decisions[1].belief)
    assert decisions[0].action == decisions[1].action


@pytest.fixture(scope="module")
def no_revisit_run(sim_run):
    """A run trained with no revisits (as DN is), on sim_run's store."""
    from daor.run.directory import read_config
    from daor.train import preset, train

    return train(preset("quick", data=str(read_config(sim_run).data),
                        out=str(sim_run.parent / "no-revisit"), trunk_epochs=3,
                        head_iterations=2, head_batch=16, no_revisit=True), tensorboard=False)


@pytest.mark.slow
@pytest.mark.parametrize("live", [False, True])
def test_a_run_is_evaluated_as_it_was_trained_unless_a_flag_departs(
        no_revisit_run, live: bool, capsys) -> None:
    """Without a flag, `daor evaluate` plays a no-revisit run without revisits (static and
    live), as `--no-revisit` does; `--revisit` departs, and says so in print and on file."""
    from daor.cli import main
    from daor.evaluation.results import read_evaluation

    how = ["--live", "--episodes", "4"] if live else ["--episodes", "40"]
    split = "live" if live else "test"
    common = ["evaluate", str(no_revisit_run), "--policy", "daor", "--horizon", "2", *how]
    results = []
    for flags in ([], ["--no-revisit"]):
        assert main([*common, *flags, "--json"]) == 0
        results.append(json.loads(capsys.readouterr().out))
    assert results[0] == results[1] and results[0]["no_revisit"] is True
    assert main([*common, "--revisit"]) == 0
    assert "(revisits allowed, unlike training)" in capsys.readouterr().out
    saved = read_evaluation(no_revisit_run, "daor", False, split, horizon=2)
    assert saved["no_revisit"] is False and saved["trained_no_revisit"] is True
