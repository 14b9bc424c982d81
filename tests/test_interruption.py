"""Interruption: kill -9 at seeded random moments, rerun, and get what an uninterrupted run gets.

Each command runs as a real subprocess on a tiny job. It is killed (SIGKILL: no clean-up code
runs) a few times, each time after it has visibly started working (metrics rows written,
progress drawn, a temporary file opened) plus a seeded random delay. Rerunning it (with
--resume for `daor train`; plainly for `daor data sim` and `daor reproduce`) must finish,
and the outputs must equal those of an uninterrupted run with the same seed: the trained
weights (model.safetensors) and metrics.csv, the sim store's bytes. A store cut short while
being written never opens as a valid store.
"""

from __future__ import annotations

import os
import random
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from safetensors.torch import load_file
from same_tensors import assert_same_tensors

from daor.common.errors import StoreError
from daor.data.store.tracks import TrackStore

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
TIMEOUT = 240  # seconds any one command may take (2 shared CPU cores)
ENV = {**os.environ, "PYTHONPATH": str(REPO), "PYTHONUNBUFFERED": "1"}


def daor(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run `daor ARGS` to the end; fail the test on a non-zero exit."""
    proc = subprocess.run([sys.executable, "-m", "daor.cli", *args], cwd=cwd, env=ENV,
                          capture_output=True, text=True, timeout=TIMEOUT)
    assert proc.returncode == 0, f"daor {' '.join(args)} exited {proc.returncode}:\n{proc.stderr}"
    return proc


def kill_when(args: list[str], cwd: Path, ready: Callable[[Path], bool], delay: float,
              sig: int = signal.SIGKILL, seen: list[int] | None = None) -> bool:
    """Start `daor ARGS`, wait until `ready(stderr file)`, sleep `delay`, then send it `sig`
    (SIGKILL: no clean-up runs; SIGINT, SIGTERM: it must stop with 128 + the signal and
    one line). `seen` gets the pids of its child processes just before the signal.

    Returns True if it was stopped, False if it finished first (that is allowed).
    """
    err_path = cwd / f".stderr-{time.monotonic_ns()}"
    with open(err_path, "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "daor.cli", *args], cwd=cwd, env=ENV,
                                stdout=subprocess.DEVNULL, stderr=err,
                                preexec_fn=default_sigint)
        deadline = time.monotonic() + TIMEOUT
        try:
            while proc.poll() is None and not ready(err_path):
                assert time.monotonic() < deadline, "the command never got to work"
                time.sleep(0.02)
            if proc.poll() is None and delay > 0:
                time.sleep(delay)
            finished = proc.poll() is not None
            if not finished:
                if seen is not None:
                    seen += children(proc.pid)
                proc.send_signal(sig)
            proc.wait(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    if finished:
        assert proc.returncode == 0, err_path.read_text()
    elif sig == signal.SIGKILL:
        assert proc.returncode == -9
    else:
        said = err_path.read_text()
        assert proc.returncode == 128 + sig, said
        assert said.rstrip().endswith("daor: terminated" if sig == signal.SIGTERM
                                      else "daor: interrupted"), said
        assert "Traceback" not in said, said
    err_path.unlink()
    return not finished


def default_sigint() -> None:
    """In the child, before it starts: Ctrl-C as in a terminal, even where this test runs in
    the background (a shell's background job inherits SIGINT ignored, and so would daor)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def children(pid: int) -> list[int]:
    """The pids of the child processes of `pid` (Linux)."""
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        out += [int(c) for c in (task / "children").read_text().split()]
    return out


def alive(pid: int) -> bool:
    """Whether `pid` is a process that has not exited (a zombie has)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def metrics_rows(path: Path) -> int:
    """Complete data rows in a metrics.csv (0 if it does not exist yet)."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        return 0
    return max(0, text.count("\n") - 1)


def _mtime(path: Path) -> int | None:
    try:
        return path.stat().st_mtime_ns
    except FileNotFoundError:
        return None


def assert_same_weights(a: Path, b: Path) -> None:
    assert_same_tensors(load_file(str(a)), load_file(str(b)))


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with a tiny toy store made by `daor data toy` (24x24 images: fast to train)."""
    root = tmp_path_factory.mktemp("interrupt")
    daor("data", "toy", "toy.h5", "--objects", "3", "--frames", "8", "--image-size", "24",
         cwd=root)
    return root


# ---------------------------------------------------------------- daor train

TRAIN = ["train", "--data", "toy.h5", "--trunk-epochs", "20", "--trunk-batch", "16",
         "--checkpoint-seconds", "0",
         "--head-iterations", "2", "--head-batch", "16", "--no-progress"]


@pytest.mark.slow
def test_train_killed_and_resumed_equals_uninterrupted(work: Path) -> None:
    rng = random.Random(7)
    daor(*TRAIN, "--out", "train-ref", cwd=work)
    out = work / "train-cut"
    kills = 0
    # kill 1: somewhere after the first metrics row (maybe before its checkpoint); kill 2 and
    # 3: after later rows, in resumed runs, which carry on from the epoch last checkpointed
    # (every epoch is). Each lands in the trunk phase (20 epochs): a run resumed past it has
    # no sign of work to wait for (metrics.csv is done)
    for k, resume in ((1, False), (3, True), (5, True)):
        args = [*TRAIN, "--out", str(out), *(["--resume"] if resume else [])]
        before = _mtime(out / "metrics.csv")

        def working(_: Path, k: int = k, before: int | None = before) -> bool:
            """This process has rewritten metrics.csv (on resume) and logged row k."""
            return _mtime(out / "metrics.csv") != before and metrics_rows(out / "metrics.csv") >= k

        kills += kill_when(args, work, working, delay=rng.uniform(0.0, 0.3))
    assert kills >= 2, "the runs finished before they could be killed"
    daor(*TRAIN, "--out", str(out), "--resume", cwd=work)
    ref = work / "train-ref"
    assert_same_weights(ref / "model.safetensors", out / "model.safetensors")
    assert (out / "metrics.csv").read_text() == (ref / "metrics.csv").read_text()
    assert metrics_rows(out / "metrics.csv") == 20
    assert not list(out.glob(".*.tmp")), "a temporary file was left behind"  # hidden tmp files


@pytest.mark.slow
def test_train_stopped_by_sigint_and_resumed_equals_uninterrupted(work: Path) -> None:
    """Ctrl-C (as a launch system sends it) mid-run: exit 130, one line, no temporary; then
    `--resume` gives the uninterrupted run's weights and metrics."""
    longer = [*TRAIN, "--trunk-epochs", "40"]  # so that the signal lands mid-run
    daor(*longer, "--out", "train-ref-long", cwd=work)
    out = work / "train-int"

    def working(_: Path) -> bool:
        return metrics_rows(out / "metrics.csv") >= 2

    assert kill_when([*longer, "--out", str(out)], work, working, 0.0, signal.SIGINT)
    assert not list(out.glob(".*.tmp")) and not (out / "model.safetensors").exists()
    daor(*longer, "--out", str(out), "--resume", cwd=work)
    ref = work / "train-ref-long"
    assert_same_weights(ref / "model.safetensors", out / "model.safetensors")
    assert (out / "metrics.csv").read_text() == (ref / "metrics.csv").read_text()


# ---------------------------------------------------------------- daor data sim

SIM = ["data", "sim", "--preset", "tiny", "--objects", "3", "--frames", "8", "--workers", "1"]


def _sim_tmp_files(folder: Path, name: str) -> list[Path]:
    return sorted(folder.glob(f".{name}.*.tmp"))


@pytest.mark.slow
def test_sim_killed_and_rerun_gives_the_same_bytes(work: Path) -> None:
    rng = random.Random(11)
    daor(*SIM, "--no-progress", "sim-ref.h5", cwd=work)
    target = work / "sim-cut.h5"

    def rendering(err: Path) -> bool:  # the progress bar is drawn: frames are being rendered
        return "daor data sim" in err.read_text()

    def writing(err: Path) -> bool:  # the store's temporary file exists: mid-write
        return bool(_sim_tmp_files(work, target.name))

    kills = kill_when([*SIM, target.name], work, rendering, delay=rng.uniform(0.0, 0.8))
    assert not target.exists() or kills == 0
    kills += kill_when([*SIM, target.name], work, writing, delay=0.0)
    # whatever was cut short never opens as a valid store (or is already the complete one)
    if target.exists():
        assert target.read_bytes() == (work / "sim-ref.h5").read_bytes()
    for tmp in _sim_tmp_files(work, target.name):
        try:
            with TrackStore(tmp, in_memory=True) as store:
                complete = store.arrays.num_frames
        except StoreError:
            continue
        assert tmp.read_bytes() == (work / "sim-ref.h5").read_bytes(), (
            f"{tmp.name} opens as a store ({complete} frames) but is not the complete one"
        )
    assert kills >= 1
    daor(*SIM, "--no-progress", target.name, cwd=work)
    assert target.read_bytes() == (work / "sim-ref.h5").read_bytes()


@pytest.mark.slow
def test_sim_stopped_by_sigterm_leaves_no_store_and_no_worker(work: Path) -> None:
    target = work / "sim-term.h5"
    workers: list[int] = []

    def rendering(err: Path) -> bool:  # the first tracks are in: the workers are up
        return re.search(r"\| *[1-9]\d*/\d+", err.read_text()) is not None

    args = ["data", "sim", "--preset", "tiny", "--objects", "3", "--frames", "60", "--workers",
            "2", target.name]  # two worker processes, long enough to be stopped mid-way
    assert kill_when(args, work, rendering, 0.0, signal.SIGTERM, workers)
    assert not target.exists() and _sim_tmp_files(work, target.name) == []
    assert workers, "no worker processes were started"
    deadline = time.monotonic() + 5
    while any(alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(alive(w) for w in workers), "a worker outlived the command"


def test_store_cut_short_never_validates(work: Path, tmp_path: Path) -> None:
    """Every prefix of a store file (as a crash mid-write leaves it) fails to open."""
    data = (work / "toy.h5").read_bytes()
    cut = tmp_path / "cut.h5"
    fractions = [0.0, 0.01, 0.1, 0.3, 0.5, 0.7, 0.9, 0.99, 0.999]
    for fraction in fractions:
        cut.write_bytes(data[: int(len(data) * fraction)])
        with pytest.raises(StoreError):
            TrackStore(cut, in_memory=True)
    cut.write_bytes(data[:-1])
    with pytest.raises(StoreError):
        TrackStore(cut, in_memory=True)


# ---------------------------------------------------------------- daor reproduce

REPRODUCE = ["reproduce", "--data", "toy.h5", "--arms", "left", "--seeds", "1",
             "--set", "trunk_epochs=2", "--set", "head_iterations=2", "--set", "head_batch=16",
             "--variants", "NB", "DN", "--no-progress"]


@pytest.mark.slow
def test_reproduce_killed_and_rerun_equals_uninterrupted(work: Path) -> None:
    """Killed while it trains the shared trunk, while it evaluates the first model, and while
    it fits the second's value phase: the rerun ends with the same weights, logs, evaluations
    and tables as a run never stopped."""
    rng = random.Random(13)
    daor(*REPRODUCE, "--out", "exp-ref", cwd=work)
    out = work / "exp-cut"
    trunk, first, second = (out / "trunks" / "left-s0", out / "runs" / "NB-left-s0",
                            out / "runs" / "DN-left-s0")

    def training(_: Path) -> bool:
        return metrics_rows(trunk / "metrics.csv") >= 1

    def evaluating(_: Path) -> bool:
        return (first / "eval").is_dir()

    def second_model(_: Path) -> bool:
        return (second / "config.json").exists()

    kills = kill_when([*REPRODUCE, "--out", str(out)], work, training, rng.uniform(0.0, 0.5))
    kills += kill_when([*REPRODUCE, "--out", str(out)], work, evaluating, rng.uniform(0.0, 0.3))
    kills += kill_when([*REPRODUCE, "--out", str(out)], work, second_model,
                       rng.uniform(0.0, 0.3))
    assert kills >= 2, "the runs finished before they could be killed"
    daor(*REPRODUCE, "--out", str(out), cwd=work)
    for run in (first, second):
        ref_run = work / "exp-ref" / "runs" / run.name
        assert_same_weights(ref_run / "model.safetensors", run / "model.safetensors")
        assert (run / "metrics.csv").read_text() == (ref_run / "metrics.csv").read_text()
        for ref_eval in sorted((ref_run / "eval").glob("*.csv")):
            assert (run / "eval" / ref_eval.name).read_text() == ref_eval.read_text(), (
                run.name, ref_eval.name)
    assert_same_weights(work / "exp-ref" / "trunks" / "left-s0" / "model.safetensors",
                        trunk / "model.safetensors")
    for name in ("results.csv", "table.md"):
        assert (out / name).read_text() == (work / "exp-ref" / name).read_text(), name
