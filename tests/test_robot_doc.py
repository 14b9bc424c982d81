"""docs/robot.md's walk-through, run as written: from bags of two objects to a node that is
ready to turn the wrist."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
import threading
from pathlib import Path

import pytest

pytest.importorskip("rclpy", reason="the ros extra (rclpy) is not installed")
pytest.importorskip("onnxruntime", reason="the onnx extra (onnxruntime) is not installed")

from test_robot_data import write_bag

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(REPO), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
       "ROS_DOMAIN_ID": str(30 + (os.getpid() + 7) % 60)}


def walkthrough() -> list[list[str]]:
    text = (REPO / "docs" / "robot.md").read_text()
    block = re.search(r"<!-- robot-walkthrough -->\s*```bash\n(.*?)```", text, re.S)
    assert block, "docs/robot.md has no walk-through block"
    return [shlex.split(line) for line in block.group(1).splitlines() if line.strip()]


@pytest.mark.slow
def test_the_robot_walkthrough_runs_as_written(tmp_path: Path) -> None:
    rows = ["bag,label,arm,session,split"]
    for obj, base in (("cup", 5), ("ball", 130)):
        for k in (1, 2, 3):
            write_bag(tmp_path / f"{obj}-{k}", "sqlite3", frames=6, base=base + 3 * k)
            rows.append(f"{obj}-{k},{obj},left,day{k},{'test' if k == 3 else 'train'}")
    (tmp_path / "labels.csv").write_text("\n".join(rows) + "\n")
    *commands, node = walkthrough()
    for argv in commands:
        assert argv[0] == "daor"
        done = subprocess.run([sys.executable, "-m", "daor.cli", *argv[1:]], cwd=tmp_path,
                              env=ENV, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, f"{' '.join(argv)}:\n{done.stderr}"
    assert node[:3] == ["daor", "ros", "node"]
    proc = subprocess.Popen([sys.executable, "-m", "daor.cli", *node[1:]], cwd=tmp_path, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    timer = threading.Timer(120, proc.kill)
    timer.start()
    try:
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if "daor: ready" in line:
                break
        assert any("daor: ready, 2 classes" in line for line in lines), "".join(lines)
    finally:
        timer.cancel()
        proc.terminate()
        proc.wait(timeout=30)
