"""The ROS 2 node, started as a real process and talked to by a real rclpy node on the
loopback: its beliefs and rotations equal `ActiveRecognizer`'s on the same frames and angles,
~/reset restarts, bad messages leave it running; and the simulated robot closes the loop."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy", reason="the ros extra (rclpy) is not installed")

from sensor_msgs.msg import Image, JointState  # noqa: E402
from std_msgs.msg import Float32MultiArray, Float64, String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from daor.common.errors import InputError  # noqa: E402
from daor.data.store.images import camera_image  # noqa: E402
from daor.data.store.tracks import TrackStore  # noqa: E402
from daor.recognizer import ActiveRecognizer  # noqa: E402
from daor.ros.node import NodeOptions, RecognizerNode  # noqa: E402
from daor.ros.sim_robot import SimOptions, SimulatedRobot  # noqa: E402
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
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=default_sigint)


def default_sigint() -> None:
    """In the node's process, before it starts: Ctrl-C as in a terminal, even where the tests
    run in the background (a shell's background job inherits SIGINT ignored)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def image_message(image: np.ndarray, encoding: str = "rgb8", data: bytes | None = None) -> Image:
    """An RGB image as a `sensor_msgs/Image` of `encoding` rgb8 or bgr8 (or of raw `data`)."""
    pixels = image[..., ::-1] if encoding == "bgr8" else image
    return Image(height=image.shape[0], width=image.shape[1], encoding=encoding,
                 is_bigendian=0, step=image.shape[1] * 3,
                 data=data if data is not None else np.ascontiguousarray(pixels).tobytes())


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
        self.outputs = [  # the node's topics, as this probe hears them
            node.create_subscription(Float32MultiArray, "/daor/belief", self._belief, 50),
            node.create_subscription(Float64, "/daor/rotation",
                                     lambda m: self.rotations.append(m.data), 50),
            node.create_subscription(String, "/daor/label",
                                     lambda m: self.labels.append(m.data), 50)]
        self.reset_client = node.create_client(Trigger, "/daor/reset")

    def _belief(self, msg: Float32MultiArray) -> None:
        self.beliefs.append(np.asarray(msg.data, dtype=np.float64))
        self.classes = msg.layout.dim[0].label

    def spin_until(self, done, timeout: float = WAIT) -> None:
        assert self.wait(done, timeout), "no answer from the daor node in time"

    def wait(self, done, seconds: float) -> bool:
        """Spin until `done()` or for `seconds`; whether it is done."""
        end = time.time() + seconds
        while not done():
            if time.time() >= end:
                return False
            rclpy.spin_once(self.node, timeout_sec=0.05)
        return True

    def spin_for(self, seconds: float) -> None:
        end = time.time() + seconds
        while time.time() < end:
            rclpy.spin_once(self.node, timeout_sec=0.05)

    def connected(self) -> None:
        """Until every topic between this probe and the node has matched."""
        self.spin_until(lambda: self.image_pub.get_subscription_count() > 0 and
                        self.joint_pub.get_subscription_count() > 0 and
                        all(sub.get_publisher_count() > 0 for sub in self.outputs) and
                        self.reset_client.service_is_ready())

    def call(self, client, every: float = 5.0) -> Trigger.Response:
        """The answer of a service that may be asked twice (~/reset), asked again every
        `every` seconds: a server whose reply path to a new client has not matched yet
        drops the reply ("failed to send response"), as it drops any early message."""
        end = time.time() + WAIT
        while True:
            future = client.call_async(Trigger.Request())
            if self.wait(future.done, min(every, end - time.time())):
                return future.result()
            assert time.time() < end, "no answer from the daor node in time"

    def send(self, image: np.ndarray, angle: float, stamp_ns: int, encoding: str = "rgb8",
             joints: tuple[str, ...] = ("elbow", "wrist"), data: bytes | None = None,
             image_first: bool = False) -> None:
        """One view and its joint state, with the same stamp; the state first, or the image."""
        stamp = rclpy.time.Time(nanoseconds=stamp_ns).to_msg()
        state = JointState(name=list(joints), position=[0.3, angle][: len(joints)])
        state.header.stamp = stamp
        msg = image_message(image, encoding, data)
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


class Output:
    """The output of a process that `start` started, read line by line as it comes (in a
    thread), so that a test can wait for what the process says."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.proc = proc
        self.lines: list[str] = []
        self._said = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            with self._said:
                self.lines.append(line)
                self._said.notify_all()

    def wait_for(self, words: str, after: int = 0, seconds: float = WAIT) -> None:
        """Until a line from the `after`th on holds `words`; AssertionError (with all the
        process said) where none does within `seconds`."""
        def said() -> bool:
            return any(words in line for line in self.lines[after:])

        with self._said:
            assert self._said.wait_for(said, seconds), f"never said {words!r}: {self.text()}"

    def text(self) -> str:
        with self._said:
            return "".join(self.lines)

    def end(self) -> str:
        """All the process said, once it has ended and its output is read."""
        self._reader.join(timeout=20)
        return self.text()

    def stop(self) -> str:
        """SIGTERM (SIGKILL should it outlast 20 s); all it said."""
        self.proc.terminate()
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        return self.end()


@pytest.mark.slow
def test_the_node_decides_as_the_recognizer_does(run: Path, toy_path: Path) -> None:
    out = Output(start("node", str(run), "--joint", "wrist"))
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

            # the last view again (a repeat), and one older than it, which the node says it
            # skips (after the repeat: one topic's messages come in order); then a malformed
            # image, and a state without the wrist: the node says it skips each
            count, mark = len(probe.rotations), len(out.lines)
            probe.send(image, angle, stamp)
            probe.send(image, angle, stamp - 100_000_000)
            out.wait_for("older than the last view fused", after=mark)
            probe.send(image, 0.0, stamp + 10**9, data=b"\x00" * 10)
            out.wait_for("image skipped", after=mark)
            probe.send(image, 0.0, stamp + 2 * 10**9, joints=("elbow",))
            out.wait_for("no joint 'wrist' in the joint states", after=mark)
            # and it is still up: it answers ~/reset, and a good view is its next decision,
            # as the recogniser's (none of the skipped messages was decided)
            assert probe.call(probe.reset_client).success
            offline.reset()
            probe.send(image, 0.1, stamp + 3 * 10**9)
            probe.spin_until(lambda: len(probe.rotations) > count and len(probe.beliefs) > count)
            expected = offline.observe(image, 0.1)
            assert len(probe.rotations) == count + 1
            np.testing.assert_allclose(probe.beliefs[count], expected.belief, atol=1e-5)
            assert probe.rotations[count] == pytest.approx(expected.rotation)
    finally:
        probe.close()
        log = out.stop()
    assert "waiting at a ~/reset" in log  # the image of the state without the wrist


@pytest.fixture
def ros_context():
    rclpy.init()
    yield
    rclpy.shutdown()


def stamped(msg, ns: int):
    msg.header.stamp = rclpy.time.Time(nanoseconds=ns).to_msg()
    return msg


#: The ROS parameters (type, default) of `daor ros node` and of `daor ros sim`, as declared
#: from NodeOptions and SimOptions; beside them only rclpy's own (and, once a run is loaded,
#: the node's `classes`).
NODE_PARAMETERS = {
    "run": ("STRING", ""), "image_topic": ("STRING", "/camera/image_raw"),
    "joint_topic": ("STRING", "/joint_states"), "joint": ("STRING", ""),
    "tolerance": ("DOUBLE", 0.05), "no_revisit": ("BOOL", False),
    "joint_range": ("DOUBLE_ARRAY", [0.0, 0.0]), "command_topic": ("STRING", ""),
    "backend": ("STRING", "torch"), "threads": ("INTEGER", 0), "settle": ("DOUBLE", 0.0)}
SIM_PARAMETERS = {
    "preset": ("STRING", "tiny"), "seed": ("INTEGER", 0),
    "image_topic": ("STRING", "/camera/image_raw"), "joint_topic": ("STRING", "/joint_states"),
    "command_topic": ("STRING", "/daor/command"), "joint": ("STRING", "wrist"),
    "horizon": ("INTEGER", 5), "repeat": ("DOUBLE", 2.0)}
ROS_OWN = {"use_sim_time", "start_type_description_service"}


def parameters(node) -> dict[str, tuple[str, object]]:
    """A node's ROS parameters but rclpy's own: name → (type, value)."""
    names = set(node.list_parameters([], 0).names) - ROS_OWN
    return {n: (node.get_parameter(n).type_.name, node.get_parameter(n).value) for n in names}


def test_the_options_are_ros_parameters_of_their_fields_types(ros_context) -> None:
    """Each field of NodeOptions and SimOptions is a ROS parameter of its annotation's type
    (a double even where the value is whole; no range is two zeros, a double array), the
    options' values its default."""
    node = RecognizerNode(NodeOptions())  # no run: it logs, and stays up
    sim = SimulatedRobot(SimOptions(preset="tiny", repeat=2))
    ranged = RecognizerNode(NodeOptions(joint_range=(-1.0, 2.0), tolerance=1, threads=3),
                            name="daor_ranged")
    try:
        assert parameters(node) == NODE_PARAMETERS
        assert parameters(sim) == SIM_PARAMETERS
        assert parameters(ranged) == {**NODE_PARAMETERS, "joint_range": ("DOUBLE_ARRAY",
                                      [-1.0, 2.0]), "tolerance": ("DOUBLE", 1.0),
                                      "threads": ("INTEGER", 3)}
        assert node.opts == NodeOptions() and sim.opts == SimOptions(preset="tiny", repeat=2.0)
        assert ranged.opts.wrist_range == (-1.0, 2.0)
    finally:
        for n in (node, sim, ranged):
            n.destroy_node()


@pytest.mark.parametrize(("ros_range", "joint_range"), [("[-1.0, 1.0]", (-1.0, 1.0)),
                                                         ("[0.0, 0.0]", ()),
                                                         ("[0.5, 0.25]", None),
                                                         ("[0.5, 0.7, 0.9]", None)])
def test_ros_arguments_set_the_options(ros_range: str, joint_range: tuple | None) -> None:
    """Parameters set with --ros-args are the options, typed; a range that is not LOW < HIGH
    is refused in one line (None), as the flag is."""
    rclpy.init(args=["--ros-args", "-p", "tolerance:=0.2", "-p", f"joint_range:={ros_range}",
                     "-p", "threads:=2", "-p", "no_revisit:=true", "-p", "seed:=4",
                     "-p", "repeat:=0.5"])
    try:
        if joint_range is None:
            with pytest.raises(InputError, match="`joint_range` must be LOW HIGH"):
                RecognizerNode(NodeOptions())
            return
        node, sim = RecognizerNode(NodeOptions()), SimulatedRobot(SimOptions(preset="tiny"))
        assert node.opts == NodeOptions(tolerance=0.2, joint_range=joint_range, threads=2,
                                        no_revisit=True)
        assert sim.opts == SimOptions(preset="tiny", seed=4, repeat=0.5)
        node.destroy_node()
        sim.destroy_node()
    finally:
        rclpy.shutdown()


def test_each_kind_of_refused_message_is_one_line(run: Path, ros_context) -> None:
    """In process: one log line for each kind of joint state or image that is refused,
    however often it comes and whatever its numbers say (two stamps far ahead are one
    kind), each kept apart from the others."""
    node = RecognizerNode(NodeOptions(str(run), joint="wrist"))
    log = Log()
    node.get_logger = lambda: log
    now = node.get_clock().now().nanoseconds
    stamps = (0, now + 10 * 10**9, now + 3600 * 10**9)  # unstamped, ahead, far ahead
    image = image_message(np.zeros((8, 8, 3), np.uint8))

    def state(names: list[str], position: list[float], ns: int = now) -> JointState:
        return stamped(JointState(name=names, position=position), ns)

    try:
        for _ in range(2):
            for position in (float("nan"), float("inf"), float("-inf")):
                node.on_joints(state(["wrist"], [position]))
            for ns in stamps:
                node.on_joints(state(["wrist"], [0.1], ns))
                node.on_image(stamped(image, ns))
            node.on_joints(state(["wrist"], [0.1, 0.2]))
            node.on_joints(state(["wrist", "elbow"], [0.1]))
            node.on_joints(state(["elbow"], [0.1]))
            node.on_joints(state(["shoulder"], [0.1]))
    finally:
        node.destroy_node()
    ahead = "a stamp 10 s ahead of this node's clock"
    assert log.lines == [
        "daor: a joint state with the wrist's position nan; ignored",
        "daor: a joint state with the wrist's position inf; ignored",
        "daor: a joint state with the wrist's position -inf; ignored",
        "daor: a joint state with no stamp (0); ignored",
        "daor: an image with no stamp (0); skipped",
        f"daor: a joint state with {ahead}; ignored",
        f"daor: an image with {ahead}; skipped",
        "daor: a joint state with 1 names and 2 positions; ignored",
        "daor: a joint state with 2 names and 1 positions; ignored",
        "daor: no joint 'wrist' in the joint states (they name elbow); images wait for the "
        "wrist's angle"]


def test_a_repeated_view_is_answered_by_the_same_command(run: Path, toy_path: Path,
                                                         ros_context) -> None:
    """In process, without DDS: a view is decided once; its repeat gets the same command
    again, and a view older than the last one fused gets none."""
    node = RecognizerNode(NodeOptions(str(run), joint="wrist", command_topic="/daor/command"))
    sent: list[JointTrajectory] = []
    node.command_pub.publish = sent.append
    with TrackStore(toy_path, in_memory=True) as store:
        frames = np.flatnonzero(store.arrays.frame_track == 0)[:2]
        images, angles = store.images(frames), store.arrays.frame_angle[frames]

    def view(k: int, ns: int) -> None:
        node.on_joints(stamped(JointState(name=["wrist"], position=[float(angles[k])]), ns))
        node.on_image(stamped(image_message(images[k]), ns))

    try:
        view(0, 10**9)
        view(1, 2 * 10**9)
        assert len(sent) == 2 and len(node.recognizer.seen_angles) == 2
        view(1, 2 * 10**9)  # a repeat
        assert len(sent) == 3 and sent[2] is sent[1]
        view(0, 10**9)  # older than the last view
        assert len(sent) == 3 and len(node.recognizer.seen_angles) == 2
    finally:
        node.destroy_node()


@pytest.mark.parametrize(("latency", "joint_range", "views"), [
    (50, None, 8), (300, None, 6),  # an arm that starts 50 or 300 ms after its command
    (50, (-0.005, 0.005), 15)])  # a joint that cannot move: the turns end where they start
def test_a_streaming_camera_gives_one_view_per_pose(
        latency: int, joint_range: tuple[float, float] | None, views: int, run: Path,
        toy_path: Path, ros_context) -> None:
    """In process: a 20 Hz camera and 100 Hz joint states, and an arm that takes 0.3 s to
    reach each commanded angle. With `settle` 0.2 s, each pose the wrist reaches is one view,
    no frame taken while it moves or before it starts is one, and a turn that cannot move the
    wrist does not stall the node."""
    node = RecognizerNode(NodeOptions(str(run), joint="wrist", command_topic="/daor/command",
                                      settle=0.2, joint_range=joint_range))
    sent: list[JointTrajectory] = []
    node.command_pub.publish = sent.append
    with TrackStore(toy_path, in_memory=True) as store:
        image = store.images(np.array([0]))[0]
    frame = image_message(image)
    poses, move = [0.0], None  # the angles reached; (start ms, from, to) of the move under way
    try:
        for ms in range(0, 6000, 10):
            if len(sent) > len(poses) - 1 and move is None:  # a new command: move 50 ms later
                move = (ms + latency, poses[-1], sent[-1].points[0].positions[0])
            angle = poses[-1]
            if move is not None and ms >= move[0]:
                done = min(1.0, (ms - move[0]) / 300)
                angle = move[1] + done * (move[2] - move[1])
                if done == 1.0:
                    poses.append(move[2])
                    move = None
            ns = 10**9 + ms * 10**6
            node.on_joints(stamped(JointState(name=["wrist"], position=[angle]), ns))
            if ms % 50 == 0:
                node.on_image(stamped(frame, ns))
        seen = node.recognizer.seen_angles
        assert len(seen) >= views and len(sent) == len(seen)
        if joint_range is None:
            np.testing.assert_allclose(seen, poses[: len(seen)], atol=1e-9)  # one per pose
        else:  # views every settle seconds, or so, where the wrist stays
            assert np.all(np.abs(seen) <= 0.005)
    finally:
        node.destroy_node()


def test_the_sim_turns_once_per_command(ros_context) -> None:
    """A command is obeyed once, however often it comes; an unstamped one always; the view
    that waits for a command is kept for repeats until the episode's last turn."""
    sim = SimulatedRobot(SimOptions(preset="tiny", horizon=3, repeat=0))
    try:
        sim.on_next(Trigger.Request(), Trigger.Response())
        assert sim.view is not None

        def command(angle: float, ns: int) -> JointTrajectory:
            return stamped(JointTrajectory(joint_names=["wrist"], points=[
                JointTrajectoryPoint(positions=[angle])]), ns)

        sim.on_command(command(0.5, 10**9))
        sim.on_command(command(0.5, 10**9))  # the same command again
        assert sim.actions_taken == 1 and sim.env.angle == pytest.approx(0.5)
        sim.on_command(command(0.5, 0))  # unstamped
        sim.on_command(command(-0.5, 2 * 10**9))
        assert sim.actions_taken == 3 and sim.env.angle == pytest.approx(-0.5) and sim.view is None
    finally:
        sim.destroy_node()


@pytest.mark.parametrize("kind", ["missing", "not-a-run"])
def test_a_folder_that_is_no_run_is_one_line_and_exit_2_at_once(kind: str,
                                                                tmp_path: Path) -> None:
    folder = tmp_path / "missing" if kind == "missing" else tmp_path
    proc = start("node", str(folder))
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2, out
    words = "no such run directory" if kind == "missing" else "not a run directory"
    assert out.strip().splitlines() == [f"daor: error: {folder}: {words}" +
                                        ("" if kind == "missing" else " (no config.json)")]


@pytest.mark.parametrize("signal_name", ["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("which", ["node", "sim"])
def test_one_signal_stops_it_within_2_seconds(which: str, signal_name: str, run: Path) -> None:
    """As a launch system stops a node: one SIGINT or one SIGTERM, and it is gone within 2 s,
    with exit code 0 and no traceback."""
    import signal

    proc = start(*(["node", str(run)] if which == "node" else ["sim", "--preset", "tiny"]))
    out = Output(proc)
    try:
        out.wait_for("ready", seconds=60)
        began = time.monotonic()
        proc.send_signal(getattr(signal, signal_name))
        proc.wait(timeout=10)
        took = time.monotonic() - began
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    log = out.end()
    assert took < 2.0, f"{took:.2f} s"
    assert proc.returncode == 0, log
    assert "Traceback" not in log, log


SIGNAL_WHILE_ROS_RUNS = """
import os, signal, time
import rclpy
from daor.ros.node import signals_for_ros

def raises(signum, frame):
    raise KeyboardInterrupt
signal.signal(signal.SIGTERM, raises)
with signals_for_ros() as ros_is_up:
    try:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.1)
        print("before ROS: ignored")
    except KeyboardInterrupt:
        print("before ROS: raised")
    rclpy.init()
    ros_is_up()
    try:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.1)
        print("while ROS runs: ignored, ROS ok", rclpy.ok())
    except KeyboardInterrupt:
        print("while ROS runs: raised")
print("after:", signal.getsignal(signal.SIGTERM) is raises)
"""


@pytest.mark.slow
def test_a_signal_while_ros_runs_stops_ros_and_raises_nowhere() -> None:
    """rclpy's handler shuts ROS down and then calls Python's, which would raise wherever
    the main thread is next (in a finaliser: a traceback, and the exit code lost)."""
    out = subprocess.run([sys.executable, "-c", SIGNAL_WHILE_ROS_RUNS], capture_output=True,
                         text=True, timeout=60, env={**os.environ, **ROS_ENV,
                                                     "PYTHONPATH": str(REPO)})
    assert out.stdout.splitlines() == ["before ROS: raised",
                                       "while ROS runs: ignored, ROS ok False",
                                       "after: True"], out.stdout + out.stderr


def test_the_sim_ignores_bad_commands_and_obeys_the_next_good_one(ros_context) -> None:
    """In process: commands without the joint, without points, with fewer positions than
    joints, to a non-finite angle, or stamped far ahead are ignored with one line each; the
    sim does not move, and obeys the next good command."""
    sim = SimulatedRobot(SimOptions(preset="tiny", horizon=3, repeat=0))
    log = Log()
    sim.get_logger = lambda: log
    now = sim.get_clock().now().nanoseconds
    try:
        sim.on_next(Trigger.Request(), Trigger.Response())
        start = sim.env.angle

        def command(names, positions, ns=now - 10**9, points=True) -> JointTrajectory:
            return stamped(JointTrajectory(joint_names=list(names), points=[
                JointTrajectoryPoint(positions=list(positions))] if points else []), ns)

        for bad in (command(["elbow"], [0.5]), command(["wrist"], [0.5], points=False),
                    command(["wrist", "elbow"], [0.5]), command(["wrist"], [float("nan")]),
                    command(["wrist"], [0.5], ns=now + 3600 * 10**9)):
            sim.on_command(bad)
        assert sim.actions_taken == 0 and sim.env.angle == start
        assert len(log.lines) == 5, log.lines
        sim.on_command(command(["wrist"], [0.5]))
        assert sim.actions_taken == 1 and sim.env.angle == pytest.approx(0.5)
    finally:
        sim.destroy_node()


def test_hostile_messages_are_never_fused_and_the_next_good_view_is_answered(
        run: Path, toy_path: Path, ros_context) -> None:
    """In process: malformed images (short data, a short step, zero sizes, an unsupported
    encoding), joint states with NaN or inf, names and positions of different lengths,
    stamps at 0 or far ahead, and a flood of views without states: none is fused, the node
    keeps a bounded queue, and the next good view gets the recogniser's decision. An image
    far larger than the network's input is read as the network's input."""
    node = RecognizerNode(NodeOptions(str(run), joint="wrist", command_topic="/daor/command"))
    sent: list[JointTrajectory] = []
    node.command_pub.publish = sent.append
    log = Log()
    node.get_logger = lambda: log
    offline = ActiveRecognizer.load(run)
    with TrackStore(toy_path, in_memory=True) as store:
        frames = np.flatnonzero(store.arrays.frame_track == 0)[:3]
        images, angles = store.images(frames), store.arrays.frame_angle[frames]
    now = node.get_clock().now().nanoseconds
    ns = now - 10**10

    def state(position, names=("wrist",), at=None) -> JointState:
        return stamped(JointState(name=list(names), position=list(position)),
                       ns if at is None else at)

    def good_view(k: int) -> None:
        nonlocal ns
        ns += 10**8
        node.on_joints(state([float(angles[k])]))
        node.on_image(stamped(image_message(images[k]), ns))

    try:
        good_view(0)
        assert len(sent) == 1
        offline.observe(images[0], float(angles[0]))
        bad_images = [Image(height=64, width=64, encoding="rgb8", step=192, data=b"\0" * 10),
                      Image(height=64, width=64, encoding="rgb8", step=100,
                            data=b"\0" * 64 * 192),
                      Image(height=0, width=0, encoding="rgb8", step=0, data=b""),
                      Image(height=64, width=64, encoding="yuv422", step=128,
                            data=b"\0" * 64 * 128)]
        for bad in bad_images:
            ns += 10**8
            node.on_joints(state([0.2]))
            node.on_image(stamped(bad, ns))
        bad_states = [([float("nan")], ("wrist",), None), ([float("inf")], ("wrist",), None),
                      ([0.1, 0.2], ("wrist",), None), ([0.1], ("wrist", "x"), None),
                      ([0.1], ("wrist",), 0), ([0.1], ("wrist",), now + 3600 * 10**9)]
        for position, names, at in bad_states:
            ns += 10**8
            node.on_joints(state(position, names, at))
            node.on_image(stamped(image_message(images[1]), ns))
        node.on_image(stamped(image_message(images[1]), 0))  # unstamped
        node.on_image(stamped(image_message(images[1]), now + 3600 * 10**9))  # far ahead
        for _ in range(200):  # a flood of views whose states never come
            ns += 10**6
            node.on_image(stamped(image_message(images[1]), ns))
            assert len(node.pairing.waiting) <= 8
        assert len(sent) == 1 and len(node.recognizer.seen_angles) == 1
        assert all(np.isfinite(node.recognizer.seen_angles))
        ns += 10**9
        good_view(1)  # answered as the recogniser answers
        assert len(sent) == 2
        expected = offline.observe(images[1], float(angles[1]))
        assert sent[-1].points[0].positions[0] == pytest.approx(angles[1] + expected.rotation)
        big = np.kron(images[2], np.ones((40, 40, 1), dtype=np.uint8))  # 2560×2560
        ns += 10**8
        node.on_joints(state([float(angles[2])]))
        node.on_image(stamped(image_message(big), ns))
        assert len(sent) == 3
        view = camera_image(big.tobytes(), 2560, 2560, "rgb8", 64)  # as the importers read it
        expected = offline.observe(view, float(angles[2]))
        assert sent[-1].points[0].positions[0] == pytest.approx(angles[2] + expected.rotation)
    finally:
        node.destroy_node()
    assert sum("image skipped" in m for m in log.lines) == 4
    # the flood is one line, said when the node ends (else every REPORT_SECONDS), its cause
    # named: the images were pushed out while they waited, not left without a joint state
    counted = [m for m in log.lines if "views fused in the last" in m]
    assert len(counted) == 1
    # the 6 images of the refused states and the 200 of the flood: 198 pushed out of the
    # queue of 8, and the 8 left skipped once the next good view's state has passed them
    assert "198 dropped while they waited for their joint state" in counted[0]
    assert "8 skipped: no joint state within 0.05 s" in counted[0]
    for words in ("position nan", "position inf", "1 names and 2 positions",
                  "2 names and 1 positions", "no stamp (0)", "ahead of this node's clock"):
        assert any(words in m for m in log.lines), (words, log.lines)


class Log:
    """A node's logger, kept: what it warned of and what errors it logged."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def warning(self, message: str) -> None:
        self.lines.append(message)

    error = warning

    def info(self, message: str) -> None:
        pass


@pytest.mark.slow
def test_the_simulated_robot_closes_the_loop(run: Path) -> None:
    """`daor ros sim` commanded by the node. The first object's first view is published before
    the node runs, so only the sim's repeat of it can start the loop. On the two objects after
    it, three turns each, every decision equals the recogniser's on the same rendered views
    and joint angles, and the sim turns where the node says."""
    sim = start("sim", "--preset", "tiny", "--max-moves", "3", "--seed", "4", "--repeat", "0.5")
    probe = Probe()
    views: list[tuple[int, np.ndarray]] = []  # one per stamp: the sim repeats a waiting view
    angles: dict[int, float] = {}

    def on_image(msg: Image) -> None:
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        if not views or views[-1][0] != stamp:
            views.append((stamp, np.frombuffer(bytes(msg.data), np.uint8).reshape(
                msg.height, msg.width, 3).copy()))

    def on_joint(msg: JointState) -> None:
        angles[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = msg.position[0]

    subs = [probe.node.create_subscription(Image, "/camera/image_raw", on_image, 50),
            probe.node.create_subscription(JointState, "/joint_states", on_joint, 50)]
    next_object = probe.node.create_client(Trigger, "/daor_sim/next_object")
    node = None
    try:
        probe.spin_until(lambda: next_object.service_is_ready() and
                         all(sub.get_publisher_count() > 0 for sub in subs))
        # no node yet: this view reaches none. ~/next_object may not be asked twice, so its
        # effect, the views, is awaited rather than its reply, which may be lost (`call`)
        next_object.call_async(Trigger.Request())
        node = start("node", str(run), "--joint", "wrist", "--command-topic", "/daor/command")
        probe.spin_until(lambda: len(views) >= 4, timeout=2 * WAIT)  # the loop closed
        probe.spin_until(lambda: probe.reset_client.service_is_ready() and
                         all(sub.get_publisher_count() > 0 for sub in probe.outputs))
        probe.spin_for(1.0)  # the node's answer to the last view, before ~/reset
        offline = ActiveRecognizer.load(run)
        for _ in range(2):  # two objects
            first, decided = len(views), len(probe.rotations)
            assert probe.call(probe.reset_client).success
            next_object.call_async(Trigger.Request())
            probe.spin_until(lambda f=first, d=decided: len(views) >= f + 4 and
                             len(probe.rotations) >= d + 4)
            offline.reset()
            for k, (stamp, image) in enumerate(views[first:first + 4]):
                expected = offline.observe(image, angles[stamp])
                np.testing.assert_allclose(probe.beliefs[decided + k], expected.belief,
                                           atol=1e-5)
                assert probe.rotations[decided + k] == pytest.approx(expected.rotation)
                if k < 3:  # the sim turned where the node said
                    following = views[first + k + 1][0]
                    assert angles[following] == pytest.approx(
                        np.clip(angles[stamp] + expected.rotation, -np.pi, np.pi), abs=1e-6)
            assert len(views) == first + 4  # the sim turned once per decision
    finally:
        probe.close()
        logs = [stop(proc) for proc in (node, sim) if proc is not None]
        print(*logs, sep="\nnext process:\n")  # shown should it fail


@pytest.mark.slow
def test_under_a_cameras_load_the_node_logs_a_line_per_ten_seconds_and_memory_stays(
        run: Path) -> None:
    """60 s of 640×480 rgb8 images at 30 Hz and joint states at 100 Hz, from another
    process (benchmarks/ros_node_load.py): the node decides, the images it does not fuse are
    counted in a line every 10 s with their cause (not one line each: fewer than 10 a
    minute), and its memory does not grow. How many it decides a second depends on the
    machine: the benchmark measures it (docs/robot.md: 28.8-30.0 of 30 on a 2-core machine),
    a test does not assert it."""
    sys.path.insert(0, str(REPO / "benchmarks"))
    from ros_node_load import load

    result = load(str(run), seconds=60, rate=30, joint_rate=100, size=(640, 480))
    assert result["images_per_s"] > 0 and result["decisions_per_s"] > 0
    assert result["log_lines_per_minute"] < 10, result["log_lines"]
    assert all("views fused in the last" in line for line in result["log_lines"])
    assert result["rss_mb"]["max"] - result["rss_mb"]["first"] < 50
