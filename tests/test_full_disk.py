"""A full disk: a store, a run, a checkpoint, an export or a contact sheet that cannot be
written gives one line and exit code 2, never a traceback or a crash; it leaves no file under
its final name and no temporary behind, and a run stopped so carries on with `--resume` to
the weights of a run that never ran short.

The disks are small tmpfs mounts (root only, as in CI; skipped elsewhere)."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from safetensors.numpy import load_file

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
SIZED = ["--trunk-epochs", "2", "--head-iterations", "5", "--head-batch", "8",
         "--no-revisit", "--no-progress"]


class Disk:
    """A tmpfs mounted at `path`, of `size` (e.g. "2m"), resizable."""

    def __init__(self, path: Path, size: str) -> None:
        self.path = path
        path.mkdir()
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs",
                               str(path)], capture_output=True, text=True)
        if done.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here ({done.stderr.strip()})")

    def resize(self, size: str) -> None:
        subprocess.run(["mount", "-o", f"remount,size={size}", str(self.path)], check=True)

    def unmount(self) -> None:
        subprocess.run(["umount", str(self.path)], check=True)


@pytest.fixture()
def disk(tmp_path: Path) -> Iterator[Disk]:
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    small = Disk(tmp_path / "disk", "2m")
    yield small
    small.unmount()


def daor(*argv: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "daor.cli", *argv], cwd=cwd, env=ENV,
                          capture_output=True, text=True, timeout=600)


def one_line(done: subprocess.CompletedProcess, *words: str) -> None:
    assert done.returncode == 2, done.stderr
    lines = [ln for ln in done.stderr.splitlines() if ln.startswith("daor: error")]
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert all(w in lines[0] for w in words), lines[0]


def leftovers(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob(".*.tmp"))


@pytest.mark.slow
def test_a_full_disk_is_one_line_and_a_run_resumes_to_the_same_weights(
        disk: Disk, toy_path: Path, tmp_path: Path) -> None:
    one_line(daor("data", "toy", str(disk.path / "toy.h5"), cwd=tmp_path), "no room")
    assert list(disk.path.iterdir()) == []

    run = disk.path / "run"
    one_line(daor("train", "--data", str(toy_path), "--out", str(run), *SIZED, cwd=tmp_path),
             "no space left on the disk writing", "checkpoint.pt")
    assert not (run / "checkpoint.pt").exists() and not (run / "model.safetensors").exists()
    assert leftovers(disk.path) == []
    disk.resize("400m")
    done = daor("train", "--data", str(toy_path), "--out", str(run), *SIZED, "--resume",
                cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    whole = tmp_path / "whole"
    done = daor("train", "--data", str(toy_path), "--out", str(whole), *SIZED, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    resumed, uninterrupted = (load_file(str(r / "model.safetensors")) for r in (run, whole))
    assert resumed.keys() == uninterrupted.keys()
    assert all((resumed[k] == uninterrupted[k]).all() for k in resumed)

    tiny = Disk(tmp_path / "tiny", "256k")
    try:
        fill(tiny.path / "filler")
        pytest.importorskip("onnxscript", reason="the onnx extra is not installed")
        one_line(daor("export", str(whole), "--out", str(tiny.path / "model.onnx"),
                      cwd=tmp_path), "no space left on the disk writing",
                 str(tiny.path / "model.onnx"))
        one_line(daor("data", "sheet", str(toy_path), "--out", str(tiny.path / "sheet.png"),
                      cwd=tmp_path), "no space left on the disk writing",
                 str(tiny.path / "sheet.png"))
        exp = tmp_path / "exp"  # an experiment of results.csv alone, its page on the full disk
        exp.mkdir()
        (exp / "results.csv").write_text(RESULTS)
        one_line(daor("report", str(exp), "--out", str(tiny.path / "report.html"), cwd=tmp_path),
                 "no space left on the disk writing", str(tiny.path / "report.html"))
        assert sorted(p.name for p in tiny.path.iterdir()) == ["filler"]
    finally:
        tiny.unmount()


#: A results table of one run, two policies, 0-1 actions.
RESULTS = ("arm,variant,policy,row,seed,actions,accuracy\n"
           "left,DN,random,DN-Rnd,0,0,0.5\nleft,DN,random,DN-Rnd,0,1,0.6\n"
           "left,DN,daor,DN-DAOR,0,0,0.5\nleft,DN,daor,DN-DAOR,0,1,0.7\n")


def fill(path: Path) -> None:
    """Write zeros to `path` until its disk is full (unbuffered: closing it writes nothing)."""
    with open(path, "wb", buffering=0) as f:
        try:
            while True:
                f.write(b"\0" * 4096)
                f.flush()
        except OSError:
            pass
