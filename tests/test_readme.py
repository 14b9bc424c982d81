"""The README works as written: every `daor ...` line of its fenced shell blocks and every
fenced Python block, taken in the README's order and run one after another in an empty
folder, exits 0; the first run prints the accuracy table of the run it trained, after 0-5
rotations, and says that its trunk reads little; the Python example prints a decision."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
FIRST_EVALUATION = "daor evaluate runs/toy"  # a no-revisit run, played without revisits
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
        outputs.append((kind, step, done.stdout + (done.stderr if kind == "daor" else "")))
    assert_first_run_as_described(tmp_path, {step: out for kind, step, out in outputs
                                             if kind == "daor"})
    name, sure, turn = [out for kind, _, out in outputs if kind == "python"][-1].split()
    assert name and 0.0 < float(sure) <= 1.0 and abs(float(turn)) <= 3.2


def assert_first_run_as_described(folder: Path, daor_outputs: dict[str, str]) -> None:
    """The README's first run: `runs/toy`'s test accuracy after 0-5 rotations of the DAOR
    policy without revisits, printed as the library computes it, and the train step's one
    line on how little the toy trunk reads."""
    from daor.evaluation.accuracy import evaluate
    from daor.evaluation.trained_run import TrainedRun

    said = "".join(daor_outputs.values()).splitlines()
    assert sum("the trunk reads" in line for line in said) == 1
    printed = next(line for line in daor_outputs[FIRST_EVALUATION].splitlines()
                   if line.startswith("accuracy"))
    results, _ = evaluate(TrainedRun.load(folder / "runs" / "toy"), ["daor"], no_revisit=True)
    assert printed.split()[1:] == [f"{100 * a:.1f}%" for a in results[0].accuracy]
    assert len(results[0].accuracy) == 6
