"""`daor ros node RUN`: a ROS 2 node that tells a robot's wrist where to turn next.

It subscribes to a camera (`sensor_msgs/Image`: rgb8, bgr8 or mono8, any size) and to the
joint states (`sensor_msgs/JointState`; the joint is `joint`, or the only one the states
name). Which images are views, and at what wrist angle, is `daor/ros/pairing.py`'s
`ViewPairing` (within `tolerance` seconds, in order, once each; with `settle` > 0, a
streaming camera's image once the wrist is still). A view is turned into the network's input
by `daor.data.store.images.camera_image` (as the importers do) and fused by an `ActiveRecognizer`;
a repeat of the last view (as `daor ros sim` publishes while it waits) gets the last joint
command again rather than a second decision. After each view it publishes:

- ``~/belief`` (`std_msgs/Float32MultiArray`): P(object | views so far), in the class order
  its layout's first dimension names (comma-separated, also the ``classes`` parameter);
- ``~/label`` (`std_msgs/String`): the most likely object;
- ``~/rotation`` (`std_msgs/Float64`): the next turn, radians, relative;
- with ``command_topic`` set, the absolute target (the view's angle plus the turn, clipped to
  ``joint_range`` where given) as a `trajectory_msgs/JointTrajectory` for the joint.

``~/reset`` (`std_srvs/Trigger`) starts a new object (and loads the run again, should it
have failed). Every parameter is a ROS parameter whose default is the CLI flag. A run that
cannot be loaded, an image that cannot be read or an unknown joint gets one log line, and
the node stays up; nothing a message holds can crash it. A joint state whose names and
positions differ in number, whose wrist position is not finite, or that is unstamped or
stamped more than `FUTURE_STAMP` seconds ahead of the node's clock, is never kept; an
image stamped so is never fused. Memory is bounded however fast messages come: ROS keeps at
most `IMAGE_QUEUE` images and `JOINT_QUEUE` joint states per subscription (keep-last), the
pairing at most `WAITING_IMAGES` images waiting for their state and `JOINT_HISTORY` states.
Images not fused for want of time or of a joint state are counted, and said with their cause
in one line every `REPORT_SECONDS` (`report_line`), not one line each.
"""

from __future__ import annotations

import math
import signal
import threading
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from enum import Enum
from types import FrameType

import rclpy
import torch
from rclpy.node import Node
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float32MultiArray, Float64, MultiArrayDimension, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from daor.common.errors import DaorError
from daor.common.vocabulary import BACKENDS, ONNXRUNTIME, PROGRAM
from daor.data.importers.rosbag import joint_index
from daor.data.store.images import camera_image
from daor.recognizer import ActiveRecognizer
from daor.ros.options import NodeOptions, Options, from_ros, ros_values
from daor.ros.pairing import JOINT_HISTORY, Outcome, Refusal, ViewPairing, stamp_refusal

#: Subscription depths (keep-last): every joint state kept (5 s of a 100 Hz arm), the newest
#: images only.
JOINT_QUEUE, IMAGE_QUEUE = 500, 2
#: Seconds between the lines that count the images not fused.
REPORT_SECONDS = 10.0


def stamp_ns(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def declare_options(node: Node, defaults: Options) -> Options:
    """The fields of `defaults` as ROS parameters of `node` (`ros_values`: names, types and
    these defaults), and the options they hold (a parameter set with --ros-args, else the
    default)."""
    got = {k: node.declare_parameter(k, v).value for k, v in ros_values(defaults).items()}
    return from_ros(type(defaults), got)


class Once(Enum):
    """What the node logs once (`RecognizerNode._once`), each its own key; a detail (a
    `Refusal`'s kind, the numbers of names and positions) gives each variant its line."""

    NO_RUN = "no run"
    UNKNOWN_JOINT = "unknown joint"
    LENGTHS = "names and positions"
    STATE = "joint state"
    IMAGE_STAMP = "image stamp"
    SETTLE = "settle"


class RecognizerNode(Node):
    """The ROS 2 node around an `ActiveRecognizer` (see the module's docstring)."""

    def __init__(self, options: NodeOptions, name: str = PROGRAM) -> None:
        super().__init__(name)
        self.opts = declare_options(self, options)
        self.recognizer: ActiveRecognizer | None = None
        self.pairing = ViewPairing(self.opts.tolerance, self.opts.settle)
        self.command: JointTrajectory | None = None  # the last one published
        self._warned: set[tuple[Once, str]] = set()
        self.belief_pub = self.create_publisher(Float32MultiArray, "~/belief", 10)
        self.label_pub = self.create_publisher(String, "~/label", 10)
        self.rotation_pub = self.create_publisher(Float64, "~/rotation", 10)
        self.command_pub = (self.create_publisher(JointTrajectory, self.opts.command_topic, 10)
                            if self.opts.command_topic else None)
        # Joint states are cheap and every one may pair an image: a deep queue, so that none
        # is lost while a view is decided. Images are not: a shallow one, so that a node
        # slower than its camera decides the newest image and the oldest go (as a sensor-data
        # QoS does), rather than deciding ever older ones.
        self.create_subscription(JointState, self.opts.joint_topic, self.on_joints,
                                 JOINT_QUEUE)
        self.create_subscription(Image, self.opts.image_topic, self.on_image, IMAGE_QUEUE)
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.counts: Counter[str] = Counter()  # outcomes since the last report
        self.create_timer(REPORT_SECONDS, self.report)
        self.load()

    def _once(self, kind: Once, message: str, detail: str = "") -> None:
        """Log `message` as an error the first time `kind` (with `detail`) comes up, not at
        every message."""
        if (kind, detail) not in self._warned:
            self._warned.add((kind, detail))
            self.get_logger().error(message)

    def load(self) -> bool:
        """Load the run (again); log one line where it cannot be."""
        try:
            if self.opts.backend not in BACKENDS:
                raise DaorError(f"unknown backend {self.opts.backend!r} ({'|'.join(BACKENDS)})")
            if self.opts.threads and self.opts.backend != ONNXRUNTIME:
                torch.set_num_threads(self.opts.threads)  # this process is the node's own
            self.recognizer = ActiveRecognizer.load(
                self.opts.run, joint_range=self.opts.wrist_range, backend=self.opts.backend,
                threads=self.opts.threads)
        except DaorError as err:
            self.recognizer = None
            self.get_logger().error(f"daor: cannot load the run: {err}")
            return False
        self.recognizer.no_revisit = self.recognizer.no_revisit or self.opts.no_revisit
        self._warned.discard((Once.NO_RUN, ""))
        self.declare_or_set("classes", ",".join(self.recognizer.class_names))
        self.get_logger().info(f"daor: ready, {len(self.recognizer.class_names)} classes, "
                               f"run {self.opts.run}")
        return True

    def declare_or_set(self, name: str, value: str) -> None:
        if self.has_parameter(name):
            self.set_parameters([rclpy.parameter.Parameter(name, value=value)])
        else:
            self.declare_parameter(name, value)

    def on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        ok = self.recognizer is not None or self.load()
        self.act_on(self.pairing.reset())  # views of the last object are skipped
        self.command = None
        if ok:
            self.recognizer.reset()
        response.success = ok
        response.message = "a new object" if ok else "the run could not be loaded"
        return response

    def stamp_refusal(self, ns: int) -> Refusal | None:
        """Why a message stamped `ns` cannot be paired (None: it can)."""
        return stamp_refusal(ns, self.get_clock().now().nanoseconds)

    def state_refusal(self, angle: float, ns: int) -> Refusal | None:
        """Why a joint state with the wrist at `angle`, stamped `ns`, is not kept (None: it
        is): a non-finite angle (its kind 'nan', 'inf' or '-inf'), or the stamp."""
        if not math.isfinite(angle):
            return Refusal(str(angle), f"the wrist's position {angle}")
        return self.stamp_refusal(ns)

    def on_joints(self, msg: JointState) -> None:
        """Keep the wrist's angle of a well-formed joint state; one log line (per kind) for
        any other, which is never paired with an image."""
        try:
            index = joint_index(list(msg.name), self.opts.joint)
        except DaorError as err:
            self._once(Once.UNKNOWN_JOINT, f"daor: {err}; images wait for the wrist's angle")
            return
        names, positions = len(msg.name), len(msg.position)
        if positions != names:
            self._once(Once.LENGTHS, f"daor: a joint state with {names} names and "
                       f"{positions} positions; ignored", f"{names}/{positions}")
            return
        angle = float(msg.position[index])
        refusal = self.state_refusal(angle, stamp_ns(msg))
        if refusal is not None:  # one line for each kind: nan, inf, -inf, unstamped, ahead
            self._once(Once.STATE, f"daor: a joint state with {refusal.why}; ignored",
                       refusal.kind)
            return
        self.act_on(self.pairing.add_state(stamp_ns(msg), angle))

    def on_image(self, msg: Image) -> None:
        if self.recognizer is None:
            self._once(Once.NO_RUN,
                       "daor: no run loaded: images are ignored until ~/reset loads one")
            return
        refusal = self.stamp_refusal(stamp_ns(msg))
        if refusal is not None:
            self._once(Once.IMAGE_STAMP, f"daor: an image with {refusal.why}; skipped",
                       refusal.kind)
            return
        self.act_on(self.pairing.add_image(stamp_ns(msg), msg))

    def act_on(self, outcomes: list[Outcome]) -> None:
        """Each image's outcome: fused, answered again, logged, or counted for `report`."""
        for o in outcomes:
            self.counts[o.kind] += 1
            if o.kind == "view":
                self.fuse(o.image, o.angle)
            elif o.kind == "repeat" and self.command is not None:
                self.command_pub.publish(self.command)  # should the first have been lost
            elif o.kind == "stale":  # a camera that sends older stamps: said at once
                self.get_logger().warning(f"daor: an image (stamp {o.ns / 1e9:.3f} s) older "
                                          "than the last view fused: skipped")
            elif o.kind == "moving" and self.pairing.settle_outlasts_history(o.ns):
                self._once(Once.SETTLE, f"daor: settle {self.opts.settle} s is longer than the "
                           f"{JOINT_HISTORY} joint states kept; no image can be a view")

    def report(self) -> None:
        """One line, every `REPORT_SECONDS`, for the images not fused since the last and why:
        a node under load drops many, and one line for each would bury the log."""
        lost = {k: self.counts[k] for k in ("dropped", "skipped", "reset") if self.counts[k]}
        if lost:
            self.get_logger().warning(report_line(self.counts, self.opts.tolerance))
        self.counts.clear()

    def destroy_node(self) -> None:
        self.report()  # what the last seconds dropped is said too
        super().destroy_node()

    def fuse(self, msg: Image, angle: float) -> None:
        """One view into the recogniser, and its decision out."""
        size = self.recognizer.net.constructor_args.get("image_size") or 64
        try:
            view = camera_image(msg.data, int(msg.height), int(msg.width), str(msg.encoding),
                                size, int(msg.step))
            decision = self.recognizer.observe(view, angle=angle)
        except DaorError as err:
            self.get_logger().warning(f"daor: image skipped: {err}")
            return
        self.publish(decision, angle)

    def publish(self, decision, angle: float) -> None:
        """The decision out; the turn's target kept, for `settled`."""
        target = angle + decision.rotation
        if self.opts.wrist_range is not None:
            target = min(max(target, self.opts.wrist_range[0]), self.opts.wrist_range[1])
        self.pairing.decided(target)
        names = self.recognizer.class_names
        belief = Float32MultiArray()
        belief.layout.dim = [MultiArrayDimension(label=",".join(names), size=len(names),
                                                 stride=len(names))]
        belief.data = [float(p) for p in decision.belief]
        self.belief_pub.publish(belief)
        self.label_pub.publish(String(data=decision.label_name))
        self.rotation_pub.publish(Float64(data=float(decision.rotation)))
        if self.command_pub is not None:
            command = JointTrajectory(joint_names=[self.opts.joint or "wrist"])
            command.header.stamp = self.get_clock().now().to_msg()
            command.points = [JointTrajectoryPoint(positions=[float(target)])]
            self.command = command
            self.command_pub.publish(command)


def report_line(counts: Counter[str], tolerance: float) -> str:
    """The images fused and not fused since the last report, each kind with its cause."""
    why = {"dropped": "dropped while they waited for their joint state, newer images behind "
                      "them (the node is slower than its camera: the oldest go first)",
           "skipped": f"skipped: no joint state within {tolerance} s of their stamp came",
           "reset": "waiting at a ~/reset (views of the last object)"}
    parts = [f"{counts[k]} {text}" for k, text in why.items() if counts[k]]
    return (f"daor: {counts['view']} views fused in the last {REPORT_SECONDS:g} s or less; "
            "images not fused: " + "; ".join(parts))


@contextmanager
def signals_for_ros() -> Iterator[Callable[[], None]]:
    """SIGINT and SIGTERM, once ROS is up (call the function yielded), only stop ROS.

    rclpy's handler shuts ROS down, which ends the spin, and then calls Python's, which
    raises KeyboardInterrupt wherever the main thread is next: inside rclpy's constructors
    or finalisers, where it leaves objects half-built and prints a traceback. So Python's
    handlers (those that are functions) are wrapped: they act as before until ROS is up,
    then do nothing more, and are restored on the way out.
    """
    up = False

    def ros_is_up() -> None:
        nonlocal up
        up = True

    def wrapped(previous: Callable) -> Callable:
        def handler(signum: int, frame: FrameType | None) -> None:
            if not up:
                previous(signum, frame)
        return handler

    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    ours = threading.current_thread() is threading.main_thread()
    for number, handler in previous.items():
        if ours and callable(handler):
            signal.signal(number, wrapped(handler))
    try:
        yield ros_is_up
    finally:
        for number, handler in previous.items():
            if ours and callable(handler):
                signal.signal(number, handler)


def spin_node(make: Callable[[], Node], args: list[str] | None = None) -> None:
    """Start ROS (`args`: ROS arguments, e.g. --ros-args -p joint:=wrist), run the node
    `make` builds until Ctrl-C, SIGTERM or shutdown, and stop cleanly."""
    with signals_for_ros() as ros_is_up:
        rclpy.init(args=args)
        ros_is_up()
        node = executor = None
        try:
            executor = rclpy.executors.SingleThreadedExecutor()
            node = make()  # a signal while the model loads stops ROS; the spin then ends at once
            executor.add_node(node)
            executor.spin()
        except rclpy.executors.ExternalShutdownException:
            pass  # a signal: stop as below
        except Exception:
            if rclpy.ok():
                raise
            # else a signal shut ROS down mid-call, which failed on the dead context
        finally:
            if executor is not None:
                executor.shutdown()
            if node is not None:
                node.destroy_node()
            if rclpy.ok():
                rclpy.shutdown()


def spin(options: NodeOptions, args: list[str] | None = None) -> None:
    """Run the recogniser node until Ctrl-C."""
    spin_node(lambda: RecognizerNode(options), args)
