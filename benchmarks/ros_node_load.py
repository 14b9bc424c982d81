"""The ROS 2 node under a camera's load: decisions a second, log lines a minute, memory.

`python benchmarks/ros_node_load.py RUN [--seconds 60] [--rate 30] [--joint-rate 100]
[--size 640x480] [--threads N] [--json OUT]` starts `daor ros node RUN` as its own process
and, from this one, publishes `--size` rgb8 images at `--rate` Hz and joint states at
`--joint-rate` Hz (each stamped now, so every image has a state within 10 ms), on the
loopback. It counts the node's decisions (``~/rotation``) and the lines it logs, samples its
resident memory every second, and prints one JSON object. `tests/test_ros.py` runs it for a
few seconds to check what does not depend on the machine's speed (no line per image, the
drops counted with their cause, memory bounded); docs/robot.md tables its numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

#: Loopback only, and a domain of this process's own.
ROS_ENV = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "ROS_DOMAIN_ID": str(30 + os.getpid() % 60)}


def rss_mb(pid: int) -> float:
    """Resident memory of process `pid` in MB (from /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def load(run: str, seconds: float = 60.0, rate: float = 30.0, joint_rate: float = 100.0,
         size: tuple[int, int] = (640, 480), threads: int = 0) -> dict:
    """Run the node under the load for `seconds` (after it is ready); what it did."""
    os.environ.update(ROS_ENV)
    import numpy as np
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image, JointState
    from std_msgs.msg import Float64

    argv = [sys.executable, "-m", "daor.cli", "ros", "node", run, "--joint", "wrist"]
    if threads:
        argv += ["--threads", str(threads)]
    node_proc = subprocess.Popen(argv, env={**os.environ, **ROS_ENV}, stdout=subprocess.PIPE,
                                 stderr=subprocess.STDOUT, text=True)
    lines: list[tuple[float, str]] = []
    reader = threading.Thread(target=lambda: [lines.append((time.time(), x.rstrip()))
                                              for x in node_proc.stdout], daemon=True)
    reader.start()
    rclpy.init()
    probe = rclpy.create_node("daor_load_probe")
    width, height = size
    pixels = np.random.default_rng(0).integers(0, 256, (height, width, 3), np.uint8).tobytes()
    image_pub = probe.create_publisher(Image, "/camera/image_raw", 10)
    joint_pub = probe.create_publisher(JointState, "/joint_states", 100)
    decisions: list[float] = []
    probe.create_subscription(Float64, "/daor/rotation",
                              lambda m: decisions.append(time.time()), 100)
    counts = {"images": 0, "states": 0}
    angle = [0.0]

    # one message of each, built once: converting 900 KB of pixels into a new message at
    # every publish kept this publisher under 30 Hz on 2 cores
    image_msg = Image(height=height, width=width, encoding="rgb8", is_bigendian=0,
                      step=width * 3, data=pixels)
    state_msg = JointState(name=["wrist"], position=[0.0])

    def publish_image() -> None:
        image_msg.header.stamp = probe.get_clock().now().to_msg()
        image_pub.publish(image_msg)
        counts["images"] += 1

    def publish_state() -> None:
        angle[0] = (angle[0] + 0.002) % 1.5
        state_msg.position = [angle[0]]
        state_msg.header.stamp = probe.get_clock().now().to_msg()
        joint_pub.publish(state_msg)
        counts["states"] += 1

    # The decisions are counted by an executor of their own; the images and states are sent
    # by two paced threads, not by executor timers: timers of a Python executor fall behind
    # under a 900 KB image at 30 Hz, and a state published late leaves images with no state
    # near their stamp, which the node would rightly drop.
    executor = SingleThreadedExecutor()
    executor.add_node(probe)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    stop = threading.Event()

    def paced(hz: float, send: Callable[[], None]) -> None:
        due = time.perf_counter()
        while not stop.is_set():
            send()
            due += 1.0 / hz
            stop.wait(max(0.0, due - time.perf_counter()))

    try:
        deadline = time.time() + 60
        while not any("ready" in x for _, x in lines):
            if time.time() > deadline or node_proc.poll() is not None:
                raise RuntimeError("the node did not come up:\n" + "\n".join(x for _, x in lines))
            time.sleep(0.1)
        while image_pub.get_subscription_count() == 0 and time.time() < deadline:
            time.sleep(0.1)
        senders = [threading.Thread(target=paced, args=(joint_rate, publish_state), daemon=True)]
        senders[0].start()
        began = time.time()
        first_logs = len(lines)
        senders.append(threading.Thread(target=paced, args=(rate, publish_image), daemon=True))
        senders[1].start()
        memory = []
        while time.time() - began < seconds:
            time.sleep(1.0)
            memory.append(rss_mb(node_proc.pid))
        stop.set()
        for sender in senders:
            sender.join(timeout=5)
        elapsed = time.time() - began
        time.sleep(0.5)
        images = counts["images"]
    finally:
        stop.set()
        node_proc.terminate()
        node_proc.wait(timeout=20)
        reader.join(timeout=5)
        executor.shutdown()
        probe.destroy_node()
        rclpy.shutdown()
    logged = [x for t, x in lines[first_logs:] if "daor:" in x]
    return {
        "seconds": round(elapsed, 1), "images_per_s": round(images / elapsed, 1),
        "states_per_s": round(counts["states"] / elapsed, 1),
        "decisions_per_s": round(sum(began <= t <= began + elapsed for t in decisions)
                                 / elapsed, 1),
        "log_lines_per_minute": round(len(logged) * 60 / elapsed, 1), "log_lines": logged,
        "rss_mb": {"first": round(memory[0], 1), "last": round(memory[-1], 1),
                   "max": round(max(memory), 1)},
        "size": f"{width}x{height}", "threads": threads,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run")
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--rate", type=float, default=30.0)
    p.add_argument("--joint-rate", type=float, default=100.0)
    p.add_argument("--size", default="640x480")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    width, height = (int(x) for x in args.size.split("x"))
    result = load(args.run, args.seconds, args.rate, args.joint_rate, (width, height),
                  args.threads)
    text = json.dumps(result, indent=1)
    print(text)
    if args.json:
        Path(args.json).write_text(text)


if __name__ == "__main__":
    main()
