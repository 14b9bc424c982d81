"""A Gymnasium view of the environment: one episode at a time, `daor/ActiveRecognition-v0`."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch

from daor.common.checks import check_count, renamed_argument
from daor.data.store.tracks import TrackStore, open_store
from daor.env.actions import PAPER_ACTIONS
from daor.env.forked import one_thread_if_forked
from daor.env.reward import Classifier, classifier_reward
from daor.env.rotation import RotationEnv

#: Maps the observations seen so far in an episode to a label belief (C,).


class ActiveRecognitionEnv(gym.Env):
    """Rotate a held object; observe the image after each rotation.

    Observation: the current image, uint8 H×W×3 (a float32 belief vector for belief stores).
    Action: Discrete(H); action i rotates the gripper by ``actions[i]`` radians.
    Reward: with a `classifier`, +1 when the label it predicts from the observations so far is
    right and -1 otherwise (the paper's eq. 11); 0 without one.
    Truncated after `horizon` actions; never terminated. ``info`` has ``label``, ``track``,
    ``angle`` (radians), ``frame`` (index in the store) and ``action_mask`` (int8, H): the
    actions allowed by the no-revisit rule, or all ones when `no_revisit` is False.
    ``reset(options={"frame": i})`` starts at frame i of the store.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        store: str | TrackStore,
        split: str = "train",
        arm: str | None = "left",
        horizon: int = 5,
        no_revisit: bool = False,
        actions: Sequence[float] = PAPER_ACTIONS,
        classifier: Classifier | None = None,
        render_mode: str | None = None,
        max_moves: int | None = None,
    ) -> None:
        self.horizon = check_count(renamed_argument(max_moves, "max_moves", horizon, "horizon"),
                                   "horizon", minimum=1)
        one_thread_if_forked()
        self._env = RotationEnv(open_store(store), split, arm, actions, no_revisit)
        self.classifier = classifier
        self.render_mode = render_mode
        self.action_space = gym.spaces.Discrete(self._env.num_actions)
        sample = self._env.observations[0].numpy()
        if self._env.is_image_store:
            self.observation_space = gym.spaces.Box(0, 255, sample.shape, np.uint8)
        else:
            self.observation_space = gym.spaces.Box(0.0, 1.0, sample.shape, np.float32)
        self._seen: list[np.ndarray] = []
        self._moves = 0

    @property
    def rotation_env(self) -> RotationEnv:
        """The underlying batched environment (batch of one)."""
        return self._env

    def _info(self) -> dict[str, Any]:
        e = self._env
        f = int(e.frame[0])
        return {
            "label": int(e.frame_label[f]),
            "track": int(e.frame_track[f]),
            "angle": float(e.frame_angle[f]),
            "frame": int(e.global_frame[f]),
            "action_mask": e.allowed()[0].numpy().astype(np.int8),
        }

    def _observation(self) -> np.ndarray:
        return self._env.observe()[0].numpy().copy()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if options and "frame" in options:
            local = torch.nonzero(self._env.global_frame == int(options["frame"])).flatten()
            if local.numel() == 0:
                raise ValueError(f"frame {options['frame']} is not in this split and arm")
            start = local[:1]
        else:
            start = torch.tensor([int(self.np_random.integers(self._env.num_frames))])
        self._env.reset(start=start)
        self._moves = 0
        obs = self._observation()
        self._seen = [obs]
        return obs, self._info()

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self.action_space.contains(action):
            raise ValueError(f"invalid action {action!r}")
        self._env.step(torch.tensor([int(action)]))
        self._moves += 1
        obs = self._observation()
        self._seen.append(obs)
        reward = classifier_reward(self.classifier, self._seen, int(self._env.labels()[0]))
        truncated = self._moves >= self.horizon
        return obs, reward, False, truncated, self._info()

    def render(self) -> np.ndarray | None:
        if self.render_mode == "rgb_array" and self._env.is_image_store:
            return self._observation()
        return None
