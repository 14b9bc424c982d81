"""The README works as written: every `daor ...` line of its fenced shell blocks and every
fenced Python block, taken in the README's order and run one after another in an empty
folder, exits 0; the first run prints an accuracy table and the Python example a decision."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.MULTILINE | re.DOTALL)


def readme_steps(text: str) -> list[tuple[str, str]]:
    """("daor", line) for each `daor` line of a bash block and ("python", code) for each
    Python block, in order. Other shell lines (pip, venv) set up an environment, and the
    tests run in the one they are in."""
    steps = []
    for language, body in FENCE.findall(text):
        if language == "bash":
            steps += [("daor", line.strip()) for line in body.splitlines()
                      if line.strip().startswith("daor ")]
        elif language == "python":
            steps.append(("python", body))
    return steps


def test_the_blocks_are_found() -> None:
    text = "x\n```bash\npip install .\ndaor data toy t.h5\n```\n```python\nprint(1)\n```\n"
    assert readme_steps(text) == [("daor", "daor data toy t.h5"), ("python", "print(1)\n")]
    kinds = [kind for kind, _ in readme_steps(README.read_text())]
    assert kinds.count("daor") >= 3 and kinds.count("python") >= 1


@pytest.mark.slow
def test_every_readme_command_and_python_block_runs_as_written(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(README.parent)}
    outputs = []
    for kind, step in readme_steps(README.read_text()):
        argv = (["-m", "daor.cli", *shlex.split(step)[1:]] if kind == "daor" else ["-c", step])
        done = subprocess.run([sys.executable, *argv], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, f"{step}:\n{done.stderr}"
        outputs.append((kind, done.stdout))
    last_daor = [out for kind, out in outputs if kind == "daor"][-1]
    assert "accuracy" in last_daor
    name, sure, turn = [out for kind, out in outputs if kind == "python"][-1].split()
    assert name and 0.0 < float(sure) <= 1.0 and abs(float(turn)) <= 3.2
