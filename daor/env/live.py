"""A closed-loop environment, `daor/LiveRotation-v0`: the object is rendered at whatever angle
the policy turns it to, instead of the nearest recorded frame.

Each episode draws an object, an arm, a session (day 1: one of the arm's fixed grasps; day 2:
a natural random grasp) and a scene (light, wall, clutter, screen, camera offset) with the
generators of `daor data sim`, from the preset and the episode's seed. The joint range is a
parameter (default ±π: the whole turn). Rendering is deterministic: the same seed gives the
same pixels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from daor.common.checks import (
    check_angles,
    check_count,
    check_joint_range,
    check_number,
    renamed_argument,
)
from daor.common.errors import InputError
from daor.common.vocabulary import ARMS
from daor.data.sim.config import PRESETS, SimConfig
from daor.data.sim.renderer import Renderer
from daor.data.sim.scene import ObjectSpec
from daor.data.sim.tracks import make_objects, random_scene
from daor.env.actions import PAPER_ACTIONS, angle_seen, unseen_turns
from daor.env.allowed import default_revisit_tolerance
from daor.env.forked import one_thread_if_forked
from daor.env.reward import Classifier, classifier_reward

SESSIONS = ("day1", "day2")


class LiveRotationEnv(gym.Env):
    """Rotate a simulated held object to any angle; observe its rendered image.

    Observation: uint8 S×S×3 image of the preset's size. Action: Discrete(H), action i turns
    the wrist by ``actions[i]`` radians; or with ``continuous=True`` a Box of one turn in
    [-max_turn, max_turn] radians. The new angle is clipped to ``joint_range``. Reward: with a
    `classifier`, +1 when the label it predicts from the observations so far is right and -1
    otherwise (eq. 11); 0 without one. Truncated after `horizon` actions; never terminated.

    `arm` and `session` (default: drawn per episode) fix those draws for every episode.
    A revisit is an angle within `revisit_tolerance` (default: half the smallest discrete
    turn) of one already seen. With `no_revisit`, ``info["action_mask"]`` allows only the
    discrete actions that reach an unseen angle (all of them where none does), as in the
    recorded environment; with continuous actions the mask is all ones and
    ``info["revisit"]`` says whether the last turn went back to a seen angle.
    ``info`` has ``label``, ``name`` (the class), ``angle`` (radians), ``arm``, ``session``,
    ``action_mask`` and ``revisit``. ``reset(options={"label": k, "arm": a, "session": s,
    "angle": x})`` fixes any of the episode's draws.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        preset: str = "small",
        *,
        seed: int | None = None,
        sim: SimConfig | None = None,
        arm: str | None = None,
        session: str | None = None,
        horizon: int = 5,
        no_revisit: bool = False,
        actions: Sequence[float] = PAPER_ACTIONS,
        continuous: bool = False,
        max_turn: float = math.pi / 4,
        joint_range: tuple[float, float] = (-math.pi, math.pi),
        revisit_tolerance: float | None = None,
        classifier: Classifier | None = None,
        render_mode: str | None = None,
        max_moves: int | None = None,
    ) -> None:
        one_thread_if_forked()
        if sim is None and preset not in PRESETS:
            raise InputError(f"unknown preset {preset!r}, expected one of {list(PRESETS)}")
        actions = check_angles(actions, "actions")
        horizon = check_count(renamed_argument(max_moves, "max_moves", horizon, "horizon"),
                              "horizon", minimum=1)
        max_turn = check_number(max_turn, "max_turn", minimum=0)
        joint_range = check_joint_range(joint_range)
        if arm is not None and arm not in ARMS:
            raise InputError(f"unknown arm {arm!r}, expected one of {list(ARMS)}")
        if session is not None and session not in SESSIONS:
            raise InputError(f"unknown session {session!r}, expected one of {list(SESSIONS)}")
        self.arm, self.session = arm, session
        self.sim = sim if sim is not None else PRESETS[preset]
        self.objects: list[ObjectSpec] = make_objects(self.sim)
        self.class_names = [o.name for o in self.objects]
        self.actions = tuple(float(a) for a in actions)
        self.continuous, self.max_turn = continuous, float(max_turn)
        self.joint_range = joint_range
        self.horizon, self.no_revisit = horizon, no_revisit
        self.revisit_tolerance = (
            float(revisit_tolerance) if revisit_tolerance is not None
            else default_revisit_tolerance(self.actions)
        )
        self.classifier, self.render_mode = classifier, render_mode
        size = self.sim.image_size
        self.observation_space = gym.spaces.Box(0, 255, (size, size, 3), np.uint8)
        if continuous:
            self.action_space = gym.spaces.Box(-self.max_turn, self.max_turn, (1,), np.float32)
        else:
            self.action_space = gym.spaces.Discrete(len(self.actions))
        self._renderer: Renderer | None = None
        self._seed = seed
        self._episode: dict[str, Any] = {}
        self._seen: list[float] = []
        self._images: list[np.ndarray] = []

    @property
    def renderer(self) -> Renderer:
        """The pybullet renderer, connected on first use."""
        if self._renderer is None:
            self._renderer = Renderer(self.sim.camera())
        return self._renderer

    @property
    def seen_angles(self) -> list[float]:
        """The joint angles of this episode's views so far, in order (radians)."""
        return list(self._seen)

    @property
    def scene(self):
        """The current episode's `TrackScene` (what `Renderer.build` renders)."""
        return self._episode.get("scene")

    @property
    def angle(self) -> float:
        """The current joint angle (radians)."""
        return self._seen[-1]

    def target(self, turn: float) -> float:
        """The joint angle a turn by `turn` radians reaches from here, clipped to the range."""
        low, high = self.joint_range
        return float(min(max(self.angle + turn, low), high))

    def action_mask(self) -> np.ndarray:
        """(H,) int8: the discrete actions allowed by the no-revisit rule (all ones without
        the rule, and with continuous actions)."""
        if self.continuous or not self.no_revisit:
            return np.ones(len(self.actions), dtype=np.int8)
        return unseen_turns(self.angle, self.actions, self._seen, self.revisit_tolerance,
                            self.joint_range).astype(np.int8)

    def _info(self, revisit: bool = False) -> dict[str, Any]:
        e = self._episode
        return {"label": e["label"], "name": self.class_names[e["label"]], "angle": self.angle,
                "arm": e["arm"], "session": e["session"], "action_mask": self.action_mask(),
                "revisit": revisit}

    def _render(self) -> np.ndarray:
        image = self.renderer.frame(self.angle, len(self._seen) - 1)
        self._images.append(image)
        return image.copy()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is None and self._seed is not None and not self._episode:
            seed = self._seed  # the constructor's seed fixes the first episode and all after
        super().reset(seed=seed)
        options = dict(options or {})
        rng = self.np_random
        label = int(options.get("label", rng.integers(len(self.objects))))
        arm = str(options.get("arm", self.arm or ARMS[int(rng.integers(len(ARMS)))]))
        session = str(options.get(
            "session", self.session or SESSIONS[int(rng.integers(len(SESSIONS)))]))
        if not 0 <= label < len(self.objects):
            raise InputError(f"label {label} is not one of the {len(self.objects)} classes")
        if arm not in ARMS:
            raise InputError(f"unknown arm {arm!r}, expected one of {list(ARMS)}")
        scene = random_scene(self.sim, np.random.default_rng(int(rng.integers(2**63))), arm,
                             session, frames=self.horizon + 1)
        low, high = self.joint_range
        angle = float(options.get("angle", rng.uniform(low, high)))
        if not low <= angle <= high:
            raise InputError(f"angle {angle} is outside the joint range {self.joint_range}")
        self._episode = {"label": label, "arm": arm, "session": session, "scene": scene}
        self.renderer.rebuild(self.objects[label], scene)
        self._seen, self._images = [angle], []
        return self._render(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self._episode:
            raise RuntimeError("call reset() before step()")
        if len(self._seen) > self.horizon:
            raise RuntimeError("the episode is over: call reset()")
        if self.continuous:
            turn = check_number(float(np.asarray(action, dtype=np.float64).reshape(-1)[0]),
                                "action")
            turn = float(np.clip(turn, -self.max_turn, self.max_turn))
        else:
            if not self.action_space.contains(action):
                raise ValueError(f"invalid action {action!r}")
            turn = self.actions[int(action)]
        angle = self.target(turn)
        revisit = angle_seen(angle, self._seen, self.revisit_tolerance)
        self._seen.append(angle)
        obs = self._render()
        reward = classifier_reward(self.classifier, self._images, self._episode["label"])
        truncated = len(self._seen) > self.horizon
        return obs, reward, False, truncated, self._info(revisit)

    def render(self) -> np.ndarray | None:
        if self.render_mode == "rgb_array" and self._images:
            return self._images[-1].copy()
        return None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
