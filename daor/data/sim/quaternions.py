"""Rotations as (x, y, z, w) quaternions, pybullet's convention: the grasp's orientation."""

from __future__ import annotations

import math

import numpy as np


def quat_from_axis_angle(axis: tuple[float, float, float], angle: float) -> tuple[float, ...]:
    x, y, z = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    s = math.sin(angle / 2)
    return (x * s, y * s, z * s, math.cos(angle / 2))


def quat_between(a: np.ndarray, b: np.ndarray) -> tuple[float, ...]:
    """The shortest rotation taking unit vector `a` to unit vector `b`."""
    axis = np.cross(a, b)
    if np.linalg.norm(axis) < 1e-9:
        return (0.0, 0.0, 0.0, 1.0) if a @ b > 0 else (1.0, 0.0, 0.0, 0.0)
    return quat_from_axis_angle(tuple(axis), math.acos(float(np.clip(a @ b, -1, 1))))


def quat_multiply(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, ...]:
    """Hamilton product a*b of (x, y, z, w) quaternions: rotate by b, then by a."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def grasp_quaternion(yaw_deg: float, tilt_x_deg: float, tilt_y_deg: float) -> tuple[float, ...]:
    """The object's orientation in the gripper: tilted about x then y, then turned by yaw."""
    tilt = quat_multiply(quat_from_axis_angle((0, 1, 0), math.radians(tilt_y_deg)),
                          quat_from_axis_angle((1, 0, 0), math.radians(tilt_x_deg)))
    quat = quat_multiply(quat_from_axis_angle((0, 0, 1), math.radians(yaw_deg)), tilt)
    return tuple(float(q) for q in quat)
