"""`daor ros RUN` (the recogniser as a ROS 2 node) and `daor ros sim` (a simulated robot)."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser(
        "ros", help="the recogniser as a ROS 2 node (needs the ros extra)",
        description="daor ros RUN runs the node; daor ros sim runs a simulated camera and "
        "wrist to try it on. Flags are the defaults of the nodes' ROS parameters; ROS "
        "arguments go after --ros-args.")
    p.add_argument("run", help="a trained run directory, or `sim`")
    p.add_argument("--image-topic", default="/camera/image_raw")
    p.add_argument("--joint-topic", default="/joint_states")
    p.add_argument("--joint", default="",
                   help="the wrist joint's name (default: the only one the states name; "
                        "the simulated robot's is wrist)")
    p.add_argument("--tolerance", type=float, default=0.05,
                   help="seconds from an image to its joint state (default 0.05)")
    p.add_argument("--no-revisit", action="store_true",
                   help="avoid turns back to angles already seen (the run's rule applies too)")
    p.add_argument("--joint-range", type=float, nargs=2, default=None, metavar=("LOW", "HIGH"),
                   help="the joint's range in radians (turns past it stay at its end)")
    p.add_argument("--command-topic", default="",
                   help="publish the absolute target as a JointTrajectory here (default: "
                        "none; the simulated robot listens on /daor/command)")
    p.add_argument("--settle", type=float, default=0.0,
                   help="for a camera that streams: take an image as a view only once the "
                        "wrist has been still this many seconds, at a new angle (default 0: "
                        "every image is a view)")
    p.add_argument("--backend", choices=("torch", "onnxruntime"), default="torch")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--preset", default="small", help="with sim: the simulator's preset")
    p.add_argument("--seed", type=int, default=0, help="with sim: the objects' sequence")
    p.add_argument("--max-moves", type=int, default=5, help="with sim: turns per object")
    p.add_argument("--repeat", type=float, default=1.0,
                   help="with sim: seconds between repeats of a view that waits for its "
                        "command (default 1; 0: never)")
    p.set_defaults(func=run_ros)


def run_ros(args: argparse.Namespace) -> int:
    from daor.checks import check_count, check_number
    from daor.errors import InputError

    check_number(args.tolerance, "tolerance", minimum=0)
    check_count(args.threads, "threads")
    check_count(args.max_moves, "max_moves", minimum=1)
    check_number(args.repeat, "repeat", minimum=0)
    check_number(args.settle, "settle", minimum=0)
    try:
        import rclpy  # noqa: F401
    except ModuleNotFoundError:
        raise InputError("`daor ros` needs ROS 2's rclpy: pip install \"daor[ros]\"") from None
    from daor.vocabulary import PROGRAM

    ros_args = None if args.ros_args is None else [PROGRAM, *args.ros_args]
    if args.run == "sim":
        from daor.ros.sim_robot import SimOptions, spin

        spin(SimOptions(args.preset, args.seed, args.image_topic, args.joint_topic,
                        args.command_topic or "/daor/command", args.joint or "wrist",
                        args.max_moves, args.repeat), ros_args)
        args.exit_at_once = True
        return 0
    from daor.ros.node import NodeOptions, spin
    from daor.train.run_dir import WEIGHTS_NAME, read_config, read_summary

    read_config(args.run), read_summary(args.run)  # a run folder, finished, or one line
    if not (Path(args.run) / WEIGHTS_NAME).exists():
        raise InputError(f"{args.run}: holds no trained weights ({WEIGHTS_NAME})")
    spin(NodeOptions(args.run, args.image_topic, args.joint_topic, args.joint, args.tolerance,
                     args.no_revisit, tuple(args.joint_range) if args.joint_range else None,
                     args.command_topic, args.backend, args.threads, args.settle), ros_args)
    args.exit_at_once = True  # the node is shut down: `main` ends the process (its docstring)
    return 0
