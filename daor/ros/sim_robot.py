"""`daor ros sim`: `daor/LiveRotation-v0` as a ROS 2 camera and wrist, a robot without a robot.

It renders the held object (pybullet), publishes the view as a `sensor_msgs/Image` (rgb8) and
the wrist angle as a `sensor_msgs/JointState` with the same stamp, and turns the object when
a `trajectory_msgs/JointTrajectory` on the command topic asks for an absolute angle of the
joint (clipped to the joint range). ``~/next_object`` (`std_srvs/Trigger`) puts the next
object of the seeded sequence in the gripper and publishes its first view; an episode ends
after `horizon` actions, and later commands wait for the next object. The label of the held
object is published on ``~/truth`` (`std_msgs/String`), for scoring.

While a view waits for its command, the sim publishes it again, with the same stamp, every
`repeat` seconds (otherwise it publishes only when the wrist turns, as a camera triggered
once per pose does, with joint states to match). A message sent before two
processes' endpoints have matched is lost (the topics are volatile), so without the repeats
one lost view or command would stall the loop for good. The node fuses a view once, and
answers a repeat with its last command again; a command that is not newer than the last
one the sim obeyed is ignored, so a repeated command never turns the object twice (an
unstamped one, as `ros2 topic pub` sends, is always obeyed).
"""

from __future__ import annotations

import math

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from daor.common.vocabulary import PROGRAM
from daor.env.live import LiveRotationEnv
from daor.ros.node import declare_options, spin_node, stamp_ns
from daor.ros.options import SimOptions
from daor.ros.pairing import bad_stamp


class SimulatedRobot(Node):
    """The simulator behind a camera topic and a wrist joint (see the module docstring)."""

    def __init__(self, options: SimOptions, name: str = f"{PROGRAM}_sim") -> None:
        super().__init__(name)
        self.opts = declare_options(self, options)
        self.env = LiveRotationEnv(self.opts.preset, seed=self.opts.seed, continuous=True,
                                   max_turn=2 * math.pi, horizon=self.opts.horizon)
        self.image_pub = self.create_publisher(Image, self.opts.image_topic, 10)
        self.joint_pub = self.create_publisher(JointState, self.opts.joint_topic, 10)
        self.truth_pub = self.create_publisher(String, "~/truth", 10)
        self.create_subscription(JointTrajectory, self.opts.command_topic, self.on_command, 10)
        self.create_service(Trigger, "~/next_object", self.on_next)
        self.actions_taken, self.info = 0, None
        self.view: tuple[JointState, Image] | None = None  # the view that waits
        self.obeyed_ns = -1  # the stamp of the last command obeyed
        if self.opts.repeat > 0:
            self.create_timer(self.opts.repeat, self.publish_again)
        self.get_logger().info(f"daor sim: ready, preset {self.opts.preset}; "
                               "~/next_object puts an object in the gripper")

    def on_next(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        view, self.info = self.env.reset()
        self.actions_taken = 0
        self.truth_pub.publish(String(data=self.info["name"]))
        self.publish(view)
        response.success, response.message = True, self.info["name"]
        return response

    def on_command(self, msg: JointTrajectory) -> None:
        if self.info is None or self.actions_taken >= self.opts.horizon:
            self.get_logger().warning("daor sim: a command with no object to turn; call "
                                      "~/next_object")
            return
        if self.opts.joint not in msg.joint_names or not msg.points:
            self.get_logger().warning(f"daor sim: a command without the joint {self.opts.joint}")
            return
        positions = msg.points[0].positions
        if len(positions) != len(msg.joint_names):
            self.get_logger().warning(f"daor sim: a command with {len(msg.joint_names)} joints "
                                      f"and {len(positions)} positions, ignored")
            return
        target = float(positions[list(msg.joint_names).index(self.opts.joint)])
        if not math.isfinite(target):
            self.get_logger().warning("daor sim: a command to a non-finite angle, ignored")
            return
        stamp = stamp_ns(msg)
        why = bad_stamp(stamp, self.get_clock().now().nanoseconds) if stamp else None
        if why is not None:  # an unstamped command (0) is obeyed
            self.get_logger().warning(f"daor sim: a command with {why}, ignored")
            return
        if 0 < stamp <= self.obeyed_ns:
            return  # a repeat of a command already obeyed (0: unstamped, always obeyed)
        self.obeyed_ns = max(stamp, self.obeyed_ns)
        view, _, _, _, self.info = self.env.step(np.array([target - self.env.angle]))
        self.actions_taken += 1
        self.publish(view)

    def publish(self, view: np.ndarray) -> None:
        """The view and the wrist's angle, with one stamp; it waits (and repeats) while the
        episode has turns left."""
        stamp = self.get_clock().now().to_msg()
        joint = JointState(name=[self.opts.joint], position=[float(self.env.angle)])
        joint.header.stamp = stamp
        height, width = view.shape[:2]
        image = Image(height=height, width=width, encoding="rgb8", is_bigendian=0,
                      step=width * 3, data=np.ascontiguousarray(view).tobytes())
        image.header.stamp, image.header.frame_id = stamp, "camera"
        self.view = (joint, image) if self.actions_taken < self.opts.horizon else None
        self.joint_pub.publish(joint)
        self.image_pub.publish(image)

    def publish_again(self) -> None:
        """The view that waits, again (a timer's), should its first messages have been lost."""
        if self.view is not None:
            self.joint_pub.publish(self.view[0])
            self.image_pub.publish(self.view[1])


def spin(options: SimOptions, args: list[str] | None = None) -> None:
    """Run the simulated robot until Ctrl-C."""
    spin_node(lambda: SimulatedRobot(options), args)
