"""The action set: relative rotations of the gripper (paper, Section 4.5 "Action Coding")."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from daor.env.allowed import or_all_where_none

#: The paper's 10 actions, in radians, in ascending order: action id i rotates by
#: PAPER_ACTIONS[i]. Ids 0-4 turn one way (-π/4 … -π/64), ids 5-9 the other (+π/64 … +π/4).
PAPER_ACTIONS: tuple[float, ...] = tuple(
    sign * math.pi / d
    for sign, d in [
        (-1, 4),
        (-1, 8),
        (-1, 16),
        (-1, 32),
        (-1, 64),
        (1, 64),
        (1, 32),
        (1, 16),
        (1, 8),
        (1, 4),
    ]
)


def action_label(offset: float) -> str:
    """A short human name for an offset, e.g. '+π/64' or '-π/4' (or degrees if not π/2^k)."""
    if offset == 0:
        return "0"
    ratio = math.pi / abs(offset)
    sign = "+" if offset > 0 else "-"
    if abs(ratio - round(ratio)) < 1e-6:
        return f"{sign}π/{round(ratio)}" if round(ratio) != 1 else f"{sign}π"
    return f"{math.degrees(offset):+.1f}°"


def angle_seen(angle: float, seen: Sequence[float], tolerance: float) -> bool:
    """Whether `angle` lies within `tolerance` of an angle already seen: a revisit."""
    return any(abs(angle - s) <= tolerance for s in seen)


def unseen_turns(
    angle: float, turns: Sequence[float], seen: Sequence[float], tolerance: float,
    joint_range: tuple[float, float] | None = None,
) -> np.ndarray:
    """(H,) bool: the no-revisit rule for a joint at `angle` (the live environment, the
    robot API). A turn is allowed if the angle it reaches (clipped to `joint_range`) is
    farther than `tolerance` from every angle seen; where none is, every turn is, so that an
    episode always has a move. The recorded environment's view of the rule is
    `daor.env.rotation.RotationEnv.unseen`."""
    targets = float(angle) + np.asarray(turns, dtype=np.float64)
    if joint_range is not None:
        targets = np.clip(targets, *joint_range)
    if len(seen) == 0:
        return np.ones(targets.shape, dtype=bool)
    distance = np.abs(targets[:, None] - np.asarray(seen, dtype=np.float64)[None, :]).min(1)
    return or_all_where_none(distance > tolerance)
