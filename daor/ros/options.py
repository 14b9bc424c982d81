"""The options of `daor ros node` and `daor ros sim`: each node's ROS parameters, their
defaults and their flags, spelled once (`daor.common.options`). Free of rclpy and torch, so that
the CLI can list the flags of a machine without ROS.

Each field's ROS parameter has the type its annotation names (`ros_values`, `from_ros`): a
string, a bool, an integer, a double, or for `tuple[float, ...]` a double array.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, TypeVar

from daor.common.errors import InputError
from daor.common.options import check_fields, field_types, option
from daor.common.vocabulary import BACKENDS, TORCH
from daor.data.sim.config import PRESETS

#: An empty `tuple[float, ...]` as its ROS parameter holds it. ROS types a parameter by its
#: default's value, and an empty list has no element type (rclpy makes it a byte array);
#: two zeros make it a double array, and read back as no range.
NO_RANGE = (0.0, 0.0)
SCALARS = (str, bool, int, float)  # the field types whose ROS parameter is of the same type


@dataclass
class NodeOptions:
    """The node's parameters (ROS parameters of the same names; these are the defaults) and
    `daor ros node`'s flags."""

    run: str = option("", None, "a trained run folder")
    image_topic: str = option("/camera/image_raw", None, "the camera's images")
    joint_topic: str = option("/joint_states", None, "the wrist's joint states")
    joint: str = option("", None, "the wrist joint's name (default: the only one the states "
                        "name)")
    tolerance: float = option(0.05, None, "seconds from an image to its joint state",
                              minimum=0)
    no_revisit: bool = option(False, None, "avoid actions back to angles already seen (the "
                              "run's own rule applies too)")
    joint_range: tuple[float, ...] = option((), None, "LOW HIGH: the joint's range in "
                                            "radians (actions past it stay at its end)")
    command_topic: str = option("", None, "publish the absolute target as a JointTrajectory "
                                "here (default: none)")
    backend: str = option(TORCH, None, "what runs the network", choices=BACKENDS)
    threads: int = option(0, None, "CPU threads (0: the backend's default)", minimum=0)
    settle: float = option(0.0, None, "for a camera that streams: take an image as a view "
                           "only once the wrist has been still this many seconds, at a new "
                           "angle (0: every image is a view)", minimum=0)

    def validate(self) -> None:
        """InputError for impossible values, before ROS starts."""
        check_fields(self)
        if self.joint_range and not (len(self.joint_range) == 2
                                     and self.joint_range[0] < self.joint_range[1]):
            raise InputError(f"`joint_range` must be LOW HIGH with LOW < HIGH, got "
                             f"{' '.join(map(str, self.joint_range))}")

    @property
    def wrist_range(self) -> tuple[float, float] | None:
        """`joint_range` as (low, high), or None where it is not given."""
        return (self.joint_range[0], self.joint_range[1]) if self.joint_range else None


@dataclass
class SimOptions:
    """The simulated robot's parameters (ROS parameters of the same names) and `daor ros
    sim`'s flags."""

    preset: str = option("small", None, "the simulator's preset", choices=tuple(PRESETS))
    seed: int = option(0, None, "the objects' sequence")
    image_topic: str = option("/camera/image_raw", None, "where the camera's images go")
    joint_topic: str = option("/joint_states", None, "where the wrist's joint states go")
    command_topic: str = option("/daor/command", None, "the JointTrajectory commands it obeys")
    joint: str = option("wrist", None, "the wrist joint's name")
    horizon: int = option(5, None, "actions per object", minimum=1)
    repeat: float = option(1.0, None, "seconds between repeats of a view that waits for its "
                           "command (0: never)", minimum=0)

    def validate(self) -> None:
        """InputError for impossible values, before ROS starts."""
        check_fields(self)


Options = TypeVar("Options", NodeOptions, SimOptions)


def ros_values(options: Options) -> dict[str, Any]:
    """Each field of `options` as its ROS parameter's value, of the type its annotation
    names (so a float field is a double parameter even where its value is whole)."""
    return {name: _to_ros(kind, getattr(options, name))
            for name, kind in field_types(type(options)).items()}


def from_ros(cls: type[Options], values: dict[str, Any]) -> Options:
    """The options that ROS parameters' `values` hold (`ros_values`' inverse; NO_RANGE is
    the empty tuple), checked (`validate`): a range set with --ros-args that is not LOW <
    HIGH is refused in one line, as the flag is."""
    kinds = field_types(cls)
    options = cls(**{name: _from_ros(kinds[name], value) for name, value in values.items()})
    options.validate()
    return options


def _to_ros(kind: Any, value: Any) -> Any:
    """One field's value as a ROS parameter of the type its annotation `kind` names."""
    if kind == tuple[float, ...]:
        return [float(v) for v in value or NO_RANGE]
    if kind in SCALARS:
        return kind(value)
    raise TypeError(f"no ROS parameter type for a field of type {kind}")


def _from_ros(kind: Any, value: Any) -> Any:
    """One ROS parameter's value as a field of annotation `kind` holds it."""
    if kind == tuple[float, ...]:
        values = tuple(float(v) for v in value)
        return () if values == NO_RANGE else values
    return kind(value)
