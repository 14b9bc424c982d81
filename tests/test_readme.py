"""The README's first run works as written: its commands, run one after another in an empty
folder, each exit 0, and the last prints an accuracy table; then its Python example runs as
written in the same folder."""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
MARKER = "<!-- first-run -->"
PYTHON_MARKER = "<!-- python-example -->"


def first_run_commands() -> list[list[str]]:
    """The lines of the fenced block that follows the marker, each split as a shell would."""
    text = README.read_text()
    assert MARKER in text, "README.md has no first-run block"
    block = text.split(MARKER, 1)[1].split("```", 2)[1]
    lines = [line.strip() for line in block.splitlines()[1:] if line.strip()]
    return [shlex.split(line) for line in lines]


def python_example() -> str:
    """The fenced Python block that follows its marker."""
    text = README.read_text()
    assert PYTHON_MARKER in text, "README.md has no Python example"
    block = text.split(PYTHON_MARKER, 1)[1].split("```", 2)[1]
    assert block.startswith("python\n")
    return block.removeprefix("python\n")


@pytest.mark.slow
def test_the_readme_first_run_and_python_example_run_as_written(tmp_path: Path) -> None:
    commands = first_run_commands()
    assert commands and all(c[0] == "daor" for c in commands)
    env = {**os.environ, "PYTHONPATH": str(README.parent)}
    out = ""
    for command in commands:
        done = subprocess.run([sys.executable, "-m", "daor.cli", *command[1:]], cwd=tmp_path,
                              env=env, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, f"{shlex.join(command)}:\n{done.stderr}"
        out = done.stdout
    assert "accuracy" in out
    done = subprocess.run([sys.executable, "-c", python_example()], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    name, sure, turn = done.stdout.split()
    assert name and 0.0 < float(sure) <= 1.0 and abs(float(turn)) <= 3.2
