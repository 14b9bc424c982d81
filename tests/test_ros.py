"""The ROS 2 node, started as a real process and talked to by a real rclpy node on the
loopback: its beliefs and rotations equal `ActiveRecognizer`'s on the same frames and angles,
~/reset restarts, bad messages leave it running; and the simulated robot closes the loop."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy", reason="the ros extra (rclpy) is not installed")

from sensor_msgs.msg import Image, JointState  # noqa: E402
from std_msgs.msg import Float32MultiArray, Float64, String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from daor.data.store import TrackStore  # noqa: E402
from daor.recognizer import ActiveRecognizer  # noqa: E402
from daor.train import preset, train  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
#: Loopback only, and a domain of this test run's own, so that parallel runs never meet.
ROS_ENV = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "ROS_DOMAIN_ID": str(30 + os.getpid() % 60)}
os.environ.update(ROS_ENV)
WAIT = 30.0


@pytest.fixture(scope="module")
def run(toy_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ros") / "run"
    return train(preset("quick", data=str(toy_path), out=str(out), trunk_epochs=1,
                        trunk_batch=32, head_iterations=3, head_batch=16, no_revisit=True),
                 tensorboard=False)


def start(*argv: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "daor.cli", "ros", *argv],
                            env={**os.environ, **ROS_ENV, "PYTHONPATH": str(REPO)},
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


class Probe:
    """The test's side of the conversation: publishes views, records what daor says."""

    def __init__(self) -> None:
        rclpy.init()
        self.node = rclpy.create_node("daor_test_probe")
        self.image_pub = self.node.create_publisher(Image, "/camera/image_raw", 10)
        self.joint_pub = self.node.create_publisher(JointState, "/joint_states", 10)
        self.beliefs: list[np.ndarray] = []
        self.rotations: list[float] = []
        self.labels: list[str] = []
        self.views: list[tuple[np.ndarray, float]] = []
        self.classes = ""
        node = self.node
        node.create_subscription(Float32MultiArray, "/daor/belief", self._belief, 50)
        node.create_subscription(Float64, "/daor/rotation",
                                 lambda m: self.rotations.append(m.data), 50)
        node.create_subscription(String, "/daor/label", lambda m: self.labels.append(m.data), 50)
        self.reset_client = node.create_client(Trigger, "/daor/reset")

    def _belief(self, msg: Float32MultiArray) -> None:
        self.beliefs.append(np.asarray(msg.data, dtype=np.float64))
        self.classes = msg.layout.dim[0].label

    def spin_until(self, done, timeout: float = WAIT) -> None:
        end = time.time() + timeout
        while not done():
            assert time.time() < end, "no answer from the daor node in time"
            rclpy.spin_once(self.node, timeout_sec=0.05)

    def spin_for(self, seconds: float) -> None:
        end = time.time() + seconds
        while time.time() < end:
            rclpy.spin_once(self.node, timeout_sec=0.05)

    def connected(self) -> None:
        self.spin_until(lambda: self.image_pub.get_subscription_count() > 0 and
                        self.joint_pub.get_subscription_count() > 0 and
                        self.node.count_publishers("/daor/rotation") > 0 and
                        self.reset_client.service_is_ready())

    def call(self, client) -> Trigger.Response:
        future = client.call_async(Trigger.Request())
        self.spin_until(future.done)
        return future.result()

    def send(self, image: np.ndarray, angle: float, stamp_ns: int, encoding: str = "rgb8",
             joints: tuple[str, ...] = ("elbow", "wrist"), data: bytes | None = None,
             image_first: bool = False) -> None:
        """One view and its joint state, with the same stamp; the state first, or the image."""
        stamp = rclpy.time.Time(nanoseconds=stamp_ns).to_msg()
        state = JointState(name=list(joints), position=[0.3, angle][: len(joints)])
        state.header.stamp = stamp
        pixels = image[..., ::-1] if encoding == "bgr8" else image
        msg = Image(height=image.shape[0], width=image.shape[1], encoding=encoding,
                    is_bigendian=0, step=image.shape[1] * 3,
                    data=data if data is not None else np.ascontiguousarray(pixels).tobytes())
        msg.header.stamp = stamp
        first, then = ((self.image_pub, msg), (self.joint_pub, state))[:: 1 if image_first else -1]
        first[0].publish(first[1])
        time.sleep(0.05)
        then[0].publish(then[1])

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.shutdown()


def stop(proc: subprocess.Popen) -> str:
    proc.terminate()
    try:
        out, _ = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out


def test_the_node_decides_as_the_recognizer_does(run: Path, toy_path: Path) -> None:
    proc = start(str(run), "--joint", "wrist")
    probe = Probe()
    try:
        probe.connected()
        offline = ActiveRecognizer.load(run)
        with TrackStore(toy_path, in_memory=True) as store:
            a = store.arrays
            tracks = np.flatnonzero((a.track_split == "test") & (a.track_arm == "left"))[:2]
            stamp = 1_000_000_000
            for n, track in enumerate(tracks):
                assert probe.call(probe.reset_client).success
                offline.reset()
                for frame in np.flatnonzero(a.frame_track == track)[:4]:
                    image, angle = store.images(np.array([frame]))[0], float(a.frame_angle[frame])
                    stamp += 200_000_000
                    before = len(probe.rotations)
                    # the second track's images come before their joint states
                    probe.send(image, angle, stamp, encoding="bgr8" if n else "rgb8",
                               image_first=bool(n))
                    probe.spin_until(lambda b=before: len(probe.rotations) > b and
                                     len(probe.beliefs) > b)
                    expected = offline.observe(image, angle)
                    np.testing.assert_allclose(probe.beliefs[-1], expected.belief, atol=1e-5)
                    assert probe.rotations[-1] == pytest.approx(expected.rotation)
            assert probe.classes.split(",") == offline.class_names

            # a malformed image, then states without the wrist: the node logs, and stays up
            count = len(probe.rotations)
            probe.send(image, 0.0, stamp + 10**9, data=b"\x00" * 10)
            probe.send(image, 0.0, stamp + 2 * 10**9, joints=("elbow",))
            probe.spin_for(1.5)
            assert len(probe.rotations) == count and proc.poll() is None
            assert probe.call(probe.reset_client).success
            probe.send(image, 0.1, stamp + 3 * 10**9)  # a good view again is decided
            probe.spin_until(lambda: len(probe.rotations) > count)
    finally:
        probe.close()
        log = stop(proc)
    assert "image skipped" in log and "no joint state within" in log


def test_a_bad_run_leaves_the_node_up_with_one_line(tmp_path: Path) -> None:
    proc = start(str(tmp_path / "missing"))
    time.sleep(4)
    assert proc.poll() is None
    log = stop(proc)
    errors = [line for line in log.splitlines() if "ERROR" in line]
    assert len(errors) == 1 and "no such run directory" in errors[0]


@pytest.mark.slow
def test_the_simulated_robot_closes_the_loop(run: Path) -> None:
    """Two objects of `daor ros sim`, three turns each, commanded by the node: every decision
    equals the recogniser's on the same rendered views and joint angles."""
    sim = start("sim", "--preset", "tiny", "--max-moves", "3", "--seed", "4")
    node = start(str(run), "--joint", "wrist", "--command-topic", "/daor/command")
    probe = Probe()
    views: list[tuple[int, np.ndarray]] = []
    angles: dict[int, float] = {}

    def on_image(msg: Image) -> None:
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        views.append((stamp, np.frombuffer(bytes(msg.data), np.uint8).reshape(
            msg.height, msg.width, 3).copy()))

    def on_joint(msg: JointState) -> None:
        angles[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = msg.position[0]

    probe.node.create_subscription(Image, "/camera/image_raw", on_image, 50)
    probe.node.create_subscription(JointState, "/joint_states", on_joint, 50)
    next_object = probe.node.create_client(Trigger, "/daor_sim/next_object")
    try:
        graph = probe.node
        probe.spin_until(lambda: next_object.service_is_ready() and
                         probe.reset_client.service_is_ready() and
                         graph.count_subscribers("/daor/command") > 0 and
                         graph.count_publishers("/daor/command") > 0 and
                         graph.count_publishers("/camera/image_raw") > 0 and
                         graph.count_subscribers("/camera/image_raw") > 1 and  # node, probe
                         graph.count_publishers("/joint_states") > 0 and
                         graph.count_subscribers("/joint_states") > 1 and
                         graph.count_publishers("/daor/rotation") > 0)
        probe.spin_for(1.0)  # the far ends of each match, which this graph cannot see
        offline = ActiveRecognizer.load(run)
        for _ in range(2):  # two objects
            first = len(views)
            assert probe.call(probe.reset_client).success
            assert probe.call(next_object).success
            probe.spin_until(lambda f=first: len(views) >= f + 4 and len(probe.rotations) >= f + 4)
            offline.reset()
            for k, (stamp, image) in enumerate(views[first:first + 4]):
                expected = offline.observe(image, angles[stamp])
                np.testing.assert_allclose(probe.beliefs[first + k], expected.belief, atol=1e-5)
                assert probe.rotations[first + k] == pytest.approx(expected.rotation)
                if k < 3:  # the sim turned where the node said
                    following = views[first + k + 1][0]
                    assert angles[following] == pytest.approx(
                        np.clip(angles[stamp] + expected.rotation, -np.pi, np.pi), abs=1e-6)
    finally:
        probe.close()
        print("node:", stop(node), "sim:", stop(sim), sep="\n")  # shown should it fail
