"""The action set: relative rotations of the gripper (paper, Section 4.5 "Action Coding")."""

from __future__ import annotations

import math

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
