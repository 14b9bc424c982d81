"""`daor ros RUN`: a ROS 2 node that tells a robot's wrist where to turn next.

It subscribes to a camera (`sensor_msgs/Image`: rgb8, bgr8 or mono8, any size) and to the
joint states (`sensor_msgs/JointState`). Each image is paired with the wrist angle nearest in
time (within `tolerance` seconds; the joint is `joint`, or the only one the states name; an
image that comes before its state waits for it, in order, up to `WAITING_IMAGES` of them),
turned into the network's input by `daor.data.images.camera_image` (as the importers do),
and fused by an `ActiveRecognizer`. A view is fused once: an image with the stamp of the last
view fused is a repeat (a view published again, as `daor ros sim` does while it waits), and
gets the last joint command again rather than a second decision; one older than it is
skipped. Every image is a view unless `settle` > 0: then, for a camera that streams, an
image is a view only once the wrist has been still (within `STILL` radians) for `settle`
seconds after the last view, and has moved from that view's angle, unless the last decision
asked for no move (a turn clipped at the joint's end). After each view it publishes:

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
most 10 images and 50 joint states per subscription (keep-last), the node at most
`WAITING_IMAGES` images waiting for their state and `JOINT_HISTORY` states.
"""

from __future__ import annotations

import bisect
import math
import signal
import threading
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from types import FrameType

import rclpy
from rclpy.node import Node
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float32MultiArray, Float64, MultiArrayDimension, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from daor.data.images import camera_image
from daor.data.rosbag_import import joint_index
from daor.errors import DaorError
from daor.recognizer import BACKENDS, TORCH, ActiveRecognizer
from daor.vocabulary import PROGRAM

JOINT_HISTORY = 256  # joint states kept for pairing
#: Images kept, in order, while their joint state is on its way: two topics are not
#: delivered in order, so a view may come before the state stamped with it.
WAITING_IMAGES = 8
STILL = 0.01  # radians: a wrist that moves less than this over `settle` seconds is still
#: Seconds a message's stamp may lie ahead of the node's clock (clocks of two machines
#: differ): one further ahead, or unstamped (0), is never paired, lest it stall pairing.
FUTURE_STAMP = 5.0


@dataclass
class NodeOptions:
    """The node's parameters (ROS parameters of the same names; these are the defaults)."""

    run: str = ""
    image_topic: str = "/camera/image_raw"
    joint_topic: str = "/joint_states"
    joint: str = ""  # "" : the only joint the states name
    tolerance: float = 0.05  # seconds from an image to its joint state
    no_revisit: bool = False  # or the run's own rule, whichever forbids more
    joint_range: tuple[float, float] | None = None
    command_topic: str = ""  # "": publish no joint command
    backend: str = TORCH
    threads: int = 0
    settle: float = 0.0  # seconds the wrist is still before a view; 0: every image is a view


def stamp_ns(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


class RecognizerNode(Node):
    """The ROS 2 node around an `ActiveRecognizer` (see the module's docstring)."""

    def __init__(self, options: NodeOptions, name: str = PROGRAM) -> None:
        super().__init__(name)
        self.opts = self._declare_options(options)
        self.recognizer: ActiveRecognizer | None = None
        self.joints: deque[tuple[int, float]] = deque(maxlen=JOINT_HISTORY)
        self.waiting: deque[Image] = deque()
        self.fused_ns = -1  # the stamp of the last view fused since ~/reset
        self.fused_angle = 0.0  # and its wrist angle
        self.target: float | None = None  # the angle the last decision turns to
        self.command: JointTrajectory | None = None  # the last one published
        self._warned: set[str] = set()
        self.belief_pub = self.create_publisher(Float32MultiArray, "~/belief", 10)
        self.label_pub = self.create_publisher(String, "~/label", 10)
        self.rotation_pub = self.create_publisher(Float64, "~/rotation", 10)
        self.command_pub = (self.create_publisher(JointTrajectory, self.opts.command_topic, 10)
                            if self.opts.command_topic else None)
        self.create_subscription(JointState, self.opts.joint_topic, self.on_joints, 50)
        self.create_subscription(Image, self.opts.image_topic, self.on_image, 10)
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.load()

    def _declare_options(self, defaults: NodeOptions) -> NodeOptions:
        """The options as ROS parameters, the CLI's values as their defaults."""
        low, high = defaults.joint_range or (0.0, 0.0)
        values = {
            "run": defaults.run, "image_topic": defaults.image_topic,
            "joint_topic": defaults.joint_topic, "joint": defaults.joint,
            "tolerance": float(defaults.tolerance), "no_revisit": defaults.no_revisit,
            "joint_range": [float(low), float(high)], "command_topic": defaults.command_topic,
            "backend": defaults.backend, "threads": int(defaults.threads),
            "settle": float(defaults.settle),
        }
        got = {k: self.declare_parameter(k, v).value for k, v in values.items()}
        lo, hi = got.pop("joint_range")
        return NodeOptions(**got, joint_range=(lo, hi) if lo < hi else None)

    def _once(self, key: str, message: str) -> None:
        """Log `message` as an error the first time `key` comes up (not at every image)."""
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().error(message)

    def load(self) -> bool:
        """Load the run (again); log one line where it cannot be."""
        try:
            if self.opts.backend not in BACKENDS:
                raise DaorError(f"unknown backend {self.opts.backend!r} ({'|'.join(BACKENDS)})")
            self.recognizer = ActiveRecognizer.load(
                self.opts.run, joint_range=self.opts.joint_range, backend=self.opts.backend,
                threads=self.opts.threads)
        except DaorError as err:
            self.recognizer = None
            self.get_logger().error(f"daor: cannot load the run: {err}")
            return False
        self.recognizer.no_revisit = self.recognizer.no_revisit or self.opts.no_revisit
        self._warned.discard("run")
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
        while self.waiting:  # views of the last object
            self._skip(self.waiting.popleft())
        self.fused_ns, self.target, self.command = -1, None, None
        if ok:
            self.recognizer.reset()
        response.success = ok
        response.message = "a new object" if ok else "the run could not be loaded"
        return response

    def bad_stamp(self, ns: int) -> str | None:
        """Why a message stamped `ns` cannot be paired (None: it can)."""
        if ns <= 0:
            return "no stamp (0)"
        ahead = (ns - self.get_clock().now().nanoseconds) / 1e9
        if ahead > FUTURE_STAMP:
            return f"a stamp {ahead:.0f} s ahead of this node's clock"
        return None

    def on_joints(self, msg: JointState) -> None:
        """Keep the wrist's angle of a well-formed joint state; one log line (per kind) for
        any other, which is never paired with an image."""
        try:
            index = joint_index(list(msg.name), self.opts.joint)
        except DaorError as err:
            self._once("joint", f"daor: {err}; images wait for the wrist's angle")
            return
        if len(msg.position) != len(msg.name):
            self._once(f"position {len(msg.name)}/{len(msg.position)}",
                       f"daor: a joint state with {len(msg.name)} names and "
                       f"{len(msg.position)} positions; ignored")
            return
        angle, why = float(msg.position[index]), self.bad_stamp(stamp_ns(msg))
        if not math.isfinite(angle):
            why = f"the wrist's position {angle}"
        if why is not None:  # one line for each kind: nan, inf, unstamped, ahead
            self._once(f"state {why}" if why.startswith("the wrist") else f"state {why[:8]}",
                       f"daor: a joint state with {why}; ignored")
            return
        state = (stamp_ns(msg), angle)
        if not self.joints or state[0] >= self.joints[-1][0]:
            self.joints.append(state)
        else:  # a state that comes late goes to its place: `angle_at` searches by time
            if len(self.joints) == self.joints.maxlen:
                self.joints.popleft()
            self.joints.insert(bisect.bisect_right([t for t, _ in self.joints], state[0]), state)
        self.fuse_waiting()

    def angle_at(self, ns: int) -> float | None:
        """The paired joint angle: the state nearest to `ns`, within the tolerance."""
        if not self.joints:
            return None
        times = [t for t, _ in self.joints]
        i = bisect.bisect_left(times, ns)
        near = min((j for j in (i - 1, i) if 0 <= j < len(times)),
                   key=lambda j: abs(times[j] - ns))
        if abs(times[near] - ns) > self.opts.tolerance * 1e9:
            return None
        return self.joints[near][1]

    def on_image(self, msg: Image) -> None:
        if self.recognizer is None:
            self._once("run", "daor: no run loaded: images are ignored until ~/reset loads one")
            return
        why = self.bad_stamp(stamp_ns(msg))
        if why is not None:
            self._once(f"image {why[:8]}", f"daor: an image with {why}; skipped")
            return
        self.waiting.append(msg)
        self.fuse_waiting()

    def fuse_waiting(self) -> None:
        """Fuse the waiting images in order, each once a joint state lies within the
        tolerance; skip one whose state can no longer come (a later state is already past
        it) or that is pushed out of the queue."""
        while self.waiting:
            msg = self.waiting[0]
            ns = stamp_ns(msg)
            if ns <= self.fused_ns:
                self.waiting.popleft()
                self.repeated(ns)
                continue
            angle = self.angle_at(ns)
            if angle is None:
                passed = bool(self.joints) and self.joints[-1][0] > ns + self.opts.tolerance * 1e9
                if not passed and len(self.waiting) <= WAITING_IMAGES:
                    return
                self._skip(self.waiting.popleft())
                continue
            self.waiting.popleft()
            if self.opts.settle > 0 and not self.settled(ns, angle):
                continue  # a frame of a stream while the wrist moves, or again at the last view
            self.fused_ns, self.fused_angle = ns, angle
            self.fuse(msg, angle)

    def settled(self, ns: int, angle: float) -> bool:
        """Whether an image at `ns` is the next view of a stream: the wrist still for `settle`
        seconds, all after the last view, at a new angle unless no move was asked for."""
        start = ns - int(self.opts.settle * 1e9)
        times = [t for t, _ in self.joints]
        first = bisect.bisect_right(times, start) - 1  # the state in force at `start`
        if first < 0 and len(self.joints) == self.joints.maxlen:
            self._once("settle", f"daor: settle {self.opts.settle} s is longer than the "
                       f"{JOINT_HISTORY} joint states kept; no image can be a view")
        if start <= self.fused_ns or first < 0:
            return False
        window = [a for _, a in list(self.joints)[first:bisect.bisect_right(times, ns)]]
        if max(window) - min(window) > STILL:
            return False
        stay = self.target is None or abs(self.target - self.fused_angle) <= STILL
        return stay or abs(angle - self.fused_angle) > STILL

    def repeated(self, ns: int) -> None:
        """A view not newer than the last one fused: the last command again for a repeat
        (should the first have been lost), a log line for an older view."""
        if ns < self.fused_ns:
            self.get_logger().warning(f"daor: an image (stamp {ns / 1e9:.3f} s) older than the "
                                      "last view fused: skipped")
        elif self.command is not None:
            self.command_pub.publish(self.command)

    def _skip(self, msg: Image) -> None:
        self.get_logger().warning(f"daor: an image (stamp {stamp_ns(msg) / 1e9:.3f} s) with no "
                                  f"joint state within {self.opts.tolerance} s: skipped")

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
        if self.opts.joint_range is not None:
            target = min(max(target, self.opts.joint_range[0]), self.opts.joint_range[1])
        self.target = target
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
