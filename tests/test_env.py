"""The environment: transitions, no-revisit, batching, determinism, and Gymnasium."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import daor  # noqa: F401  (registers the Gymnasium environment)
from daor.common.errors import InputError
from daor.data.store.tracks import TrackArrays, write_store
from daor.env import PAPER_ACTIONS, RotationEnv, transition_table
from daor.env.allowed import or_all_where_none


def brute_force(track: np.ndarray, angle: np.ndarray, offsets) -> np.ndarray:
    out = np.zeros((len(track), len(offsets)), dtype=np.int64)
    a = angle.astype(np.float64)
    for i in range(len(track)):
        idx = np.flatnonzero(track == track[i])
        for h, d in enumerate(offsets):
            t = np.clip(a[i] + d, a[idx].min(), a[idx].max())
            dist = np.abs(a[idx] - t)
            out[i, h] = idx[dist == dist.min()].min()
    return out


def test_paper_actions() -> None:
    assert len(PAPER_ACTIONS) == 10
    assert PAPER_ACTIONS[0] == -math.pi / 4 and PAPER_ACTIONS[-1] == math.pi / 4
    assert PAPER_ACTIONS[4] == -math.pi / 64 and PAPER_ACTIONS[5] == math.pi / 64
    assert list(PAPER_ACTIONS) == sorted(PAPER_ACTIONS)


def test_nearest_angle_and_clipping() -> None:
    track = np.zeros(5, dtype=np.int32)
    angle = np.array([0.0, 0.1, 0.2, 0.3, 0.4], dtype=np.float32)
    table = transition_table(track, angle, [-1.0, -0.12, 0.08, 1.0])
    np.testing.assert_array_equal(table[2], [0, 1, 3, 4])  # clip low, 0.08->0.1, 0.28->0.3, clip
    np.testing.assert_array_equal(table[0], [0, 0, 1, 4])
    np.testing.assert_array_equal(table[4], [0, 3, 4, 4])


def test_ties_go_to_the_lower_frame_index() -> None:
    track = np.zeros(3, dtype=np.int32)
    angle = np.array([1.0, 0.0, 2.0], dtype=np.float32)  # frame 1 at 0, frame 0 at 1, 2 at 2
    table = transition_table(track, angle, [0.5, -0.5, 1.5])
    # From angle 1 (frame 0): 1.5 ties between frame 0 (1.0) and frame 2 (2.0) -> frame 0.
    # 0.5 ties between frame 1 (0.0) and frame 0 (1.0) -> frame 0.
    np.testing.assert_array_equal(table[0], [0, 0, 2])
    # From angle 0 (frame 1): 0.5 ties between frames 1 and 0 -> 0; 1.5 between 0 and 2 -> 0.
    np.testing.assert_array_equal(table[1], [0, 1, 0])


def test_single_frame_track_and_unsorted_interleaved_tracks() -> None:
    rng = np.random.default_rng(0)
    track = np.array([1, 0, 1, 2, 0, 1, 0, 1], dtype=np.int32)
    angle = np.array([0.3, 0.5, -0.2, 7.0, 0.1, 0.9, -0.4, 0.0], dtype=np.float32)
    table = transition_table(track, angle, PAPER_ACTIONS)
    assert (table[3] == 3).all()  # the one-frame track stays put
    np.testing.assert_array_equal(table, brute_force(track, angle, PAPER_ACTIONS))
    for _ in range(30):
        n = int(rng.integers(1, 60))
        tr = rng.integers(0, 4, n).astype(np.int32)
        ang = rng.permutation(np.arange(n) * 0.05).astype(np.float32)
        np.testing.assert_array_equal(
            transition_table(tr, ang, PAPER_ACTIONS), brute_force(tr, ang, PAPER_ACTIONS)
        )


def test_transitions_stay_in_the_track(toy_store) -> None:
    env = RotationEnv(toy_store, "train", "left")
    assert (env.frame_track[env.next_frame] == env.frame_track[:, None]).all()


def test_no_revisit_masks(tmp_path: Path) -> None:
    a = TrackArrays(
        class_names=["x"],
        frame_track=np.zeros(4, dtype=np.int32),
        frame_angle=np.array([0.0, 1.0, 2.0, 3.0], dtype=np.float32),
        track_label=np.zeros(1, dtype=np.int32),
        track_arm=np.array(["left"]),
        track_session=np.array(["day1"]),
        track_split=np.array(["train"]),
        images=np.zeros((4, 2, 2, 3), dtype=np.uint8),
    )
    path = write_store(tmp_path / "line.h5", a)
    env = RotationEnv(path, "train", "left", actions=[-1.0, 1.0], no_revisit=True)
    env.reset(start=torch.tensor([0, 1]))
    assert env.unseen().tolist() == [[False, True], [True, True]]
    env.step(torch.tensor([1, 0]))  # 0 -> 1 ; 1 -> 0
    assert env.visited.tolist() == [[0, 1], [1, 0]]
    assert env.unseen().tolist() == [[False, True], [False, False]]
    # Where every action leads to a seen frame, all actions are allowed.
    assert env.allowed().tolist() == [[False, True], [True, True]]
    free = RotationEnv(path, "train", "left", actions=[-1.0, 1.0], no_revisit=False)
    free.reset(start=torch.tensor([0]))
    assert free.allowed().all()
    assert or_all_where_none(torch.tensor([[False, False]])).tolist() == [[True, True]]
    assert or_all_where_none(np.array([[False, False], [True, False]])).tolist() == [
        [True, True], [True, False]]


def test_batched_equals_one_at_a_time(toy_store) -> None:
    env = RotationEnv(toy_store, "test", "right", no_revisit=True)
    g = torch.Generator().manual_seed(0)
    start = env.reset(64, generator=g).clone()
    actions = torch.randint(10, (5, 64), generator=g)
    masks, frames = [], []
    for t in range(5):
        masks.append(env.unseen().clone())
        frames.append(env.step(actions[t]).clone())
    for b in range(64):
        one = RotationEnv(toy_store, "test", "right", no_revisit=True)
        one.reset(start=start[b : b + 1])
        for t in range(5):
            assert torch.equal(one.unseen()[0], masks[t][b])
            assert int(one.step(actions[t, b : b + 1])[0]) == int(frames[t][b])


def test_seed_fixes_the_episodes(toy_store) -> None:
    env = RotationEnv(toy_store, "train", "left")
    a = env.reset(128, generator=torch.Generator().manual_seed(7)).clone()
    b = env.reset(128, generator=torch.Generator().manual_seed(7)).clone()
    c = env.reset(128, generator=torch.Generator().manual_seed(8)).clone()
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert env.observe().shape == (128, 64, 64, 3) and env.observe().dtype == torch.uint8


def test_split_and_arm_selection(toy_store) -> None:
    env = RotationEnv(toy_store, "train", "left")
    a = toy_store.arrays
    g = env.global_frame.numpy()
    assert (a.track_split[a.frame_track[g]] == "train").all()
    assert (a.track_arm[a.frame_track[g]] == "left").all()
    assert env.num_frames == 8 * 24
    with pytest.raises(InputError, match="unknown arm"):
        RotationEnv(toy_store, "train", "middle")
    with pytest.raises(InputError, match="unknown split"):
        RotationEnv(toy_store, "val", "left")


def test_gymnasium_check_env_and_api(toy_path: Path) -> None:
    env = gym.make(
        "daor/ActiveRecognition-v0",
        store=str(toy_path),
        split="train",
        arm="left",
        horizon=5,
        no_revisit=True,
    )
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert obs.shape == (64, 64, 3) and obs.dtype == np.uint8
    assert set(info) >= {"label", "track", "angle", "frame", "action_mask"}
    obs2, info2 = env.reset(seed=3)
    assert info2["frame"] == info["frame"] and np.array_equal(obs, obs2)
    truncated = False
    for moves in range(1, 6):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert reward == 0.0 and not terminated and truncated == (moves == 5)
    assert truncated


def test_gymnasium_reward_from_classifier(toy_path: Path) -> None:
    env = gym.make("daor/ActiveRecognition-v0", store=toy_path, classifier=None)
    _, info = env.reset(seed=0)
    right = gym.make(
        "daor/ActiveRecognition-v0",
        store=toy_path,
        classifier=lambda seen: np.eye(4)[info["label"]],
    )
    right.reset(seed=0)
    assert right.step(0)[1] == 1.0
    wrong = gym.make(
        "daor/ActiveRecognition-v0",
        store=toy_path,
        classifier=lambda seen: np.eye(4)[(info["label"] + 1) % 4],
    )
    wrong.reset(seed=0)
    assert wrong.step(0)[1] == -1.0
    # reset at a chosen frame, and the action rotates by the i-th offset
    _, info = env.reset(options={"frame": info["frame"]})
    _, _, _, _, info_after = env.step(9)
    assert info_after["angle"] >= info["angle"]


VECTOR_SCRIPT = """
import functools, sys
import gymnasium as gym, torch, daor

if __name__ == "__main__":
    x = torch.randn(1500, 1500)
    (x @ x).sum()  # a parallel operation in the parent, before the fork
    single = gym.make(daor.ENV_ID, store=sys.argv[1])
    single.reset(seed=0)
    single.step(0)  # one environment has run here
    make = functools.partial(gym.make, daor.ENV_ID, store=sys.argv[1])
    vec = gym.vector.AsyncVectorEnv([make] * 2,
                                    context=None if sys.argv[2] == "default" else sys.argv[2])
    obs, _ = vec.reset(seed=0)
    vec.step(vec.action_space.sample())
    vec.close()
    print("ok", obs.shape)
"""


@pytest.mark.slow
@pytest.mark.parametrize("context", ["default", "spawn"])
def test_async_vector_env_after_a_single_env_ran_in_the_parent(toy_path, tmp_path,
                                                               context: str) -> None:
    """Gymnasium's AsyncVectorEnv of two environments, after a torch operation and one
    environment in the parent: with fork (Linux's default) and spawn, each resets and steps
    (`one_thread_if_forked`: a forked child that kept torch's thread pool would hang)."""
    import subprocess
    import sys

    script = tmp_path / "vec.py"
    script.write_text(VECTOR_SCRIPT)
    out = subprocess.run([sys.executable, str(script), str(toy_path), context],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("ok (2,")
