"""`daor ros node RUN` (the recogniser as a ROS 2 node) and `daor ros sim` (a simulated robot).

Each command's flags are its node's options (`daor/ros/options.py`), the defaults of the
node's ROS parameters of the same names; ROS arguments go after --ros-args.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from daor.cli.deprecated import DeprecatedFlag
from daor.common.options import add_flags, given_values
from daor.ros.options import NodeOptions, SimOptions


def register(commands: argparse._SubParsersAction) -> None:
    ros = commands.add_parser(
        "ros", help="the recogniser as a ROS 2 node, and a simulated robot (the ros extra)",
        description="daor ros node RUN runs the recogniser; daor ros sim runs a simulated "
        "camera and wrist to try it on. ROS arguments go after --ros-args.")
    which = ros.add_subparsers(dest="ros_command", metavar="ROS_COMMAND", parser_class=type(ros))
    which.required = True
    node = which.add_parser(
        "node", help="the recogniser: views in, actions out",
        description="The recogniser as a ROS 2 node. Flags are the defaults of its ROS "
        "parameters of the same names (docs/robot.md).")
    node.add_argument("run", help="a trained run folder")
    add_flags(node, NodeOptions, skip=("run",))
    node.set_defaults(func=run_node)
    sim = which.add_parser(
        "sim", help="a simulated camera and wrist (the sim extra too)",
        description="The simulator as a ROS 2 camera and wrist. Flags are the defaults of "
        "its ROS parameters of the same names (docs/robot.md).")
    add_flags(sim, SimOptions)
    sim.add_argument("--max-moves", action=DeprecatedFlag, new="--horizon", dest="horizon",
                     type=int, help=argparse.SUPPRESS)
    sim.set_defaults(func=run_sim)


def _require_rclpy() -> None:
    try:
        import rclpy  # noqa: F401
    except ModuleNotFoundError:
        from daor.common.errors import InputError

        raise InputError("`daor ros` needs ROS 2's rclpy: pip install \"daor[ros]\"") from None


def _ros_args(args: argparse.Namespace) -> list[str] | None:
    from daor.common.vocabulary import PROGRAM

    return None if args.ros_args is None else [PROGRAM, *args.ros_args]


def run_node(args: argparse.Namespace) -> int:
    from daor.common.errors import InputError
    from daor.run.directory import WEIGHTS_NAME, read_config, read_summary

    options = NodeOptions(run=args.run, **given_values(args, NodeOptions, skip=("run",)))
    options.validate()
    _require_rclpy()
    read_config(args.run), read_summary(args.run)  # a run folder, finished, or one line
    if not (Path(args.run) / WEIGHTS_NAME).exists():
        raise InputError(f"{args.run}: holds no trained weights ({WEIGHTS_NAME})")
    from daor.ros.node import spin

    spin(options, _ros_args(args))
    args.exit_at_once = True  # the node is shut down: `main` ends the process (its docstring)
    return 0


def run_sim(args: argparse.Namespace) -> int:
    options = SimOptions(**given_values(args, SimOptions))
    options.validate()
    _require_rclpy()
    from daor.ros.sim_robot import spin

    spin(options, _ros_args(args))
    args.exit_at_once = True
    return 0
