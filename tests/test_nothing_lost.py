"""Nothing lost, nothing silently wrong: a run knows its store, one writer per folder, no run
written over, output paths and values checked where they enter, library warnings kept out of
error lines. Each damaged-input case leaves the files already there byte for byte as they
were (`assert_bad_input`)."""

from __future__ import annotations

import json
import math
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file
from same_tensors import assert_same_tensors
from test_bad_input import assert_bad_input

from daor.cli import main
from daor.common.checks import check_angles, check_count, check_device, check_number, check_threads
from daor.common.errors import InputError, RunError
from daor.common.folder_lock import folder_lock
from daor.common.output_paths import check_output_file, check_output_folder
from daor.data.sim.toy import make_toy
from daor.data.store.fingerprint import fingerprint_difference, store_fingerprint
from daor.data.store.tracks import TrackStore, write_store
from daor.evaluation.accuracy import evaluate
from daor.evaluation.trained_run import TrainedRun
from daor.run.directory import RUN_PARTS

REPO = Path(__file__).resolve().parents[1]


def small_store(path: Path, **kw) -> Path:
    return write_store(path, make_toy(seed=kw.pop("seed", 0), num_objects=kw.pop("objects", 2),
                                      frames_per_track=6, image_size=24, **kw))


def train_argv(store: Path, out: Path, *more: str) -> list[str]:
    return ["train", "--data", str(store), "--out", str(out), "--trunk-epochs", "1",
            "--head-iterations", "1", "--head-batch", "4", "--no-progress", *more]


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished run (folder `run` beside its store `toy.h5`), to be copied by each test."""
    root = tmp_path_factory.mktemp("finished")
    small_store(root / "toy.h5")
    assert main(train_argv(root / "toy.h5", root / "run")) == 0
    return root


@pytest.fixture()
def ws(finished: Path, tmp_path: Path) -> Path:
    """A copy of the finished run and its store; the run reads the store by a relative path."""
    import shutil

    shutil.copytree(finished, tmp_path, dirs_exist_ok=True)
    return tmp_path


# ---------------------------------------------------------------- a run knows its store


@pytest.mark.parametrize(("regenerate", "words"), [
    ({"objects": 3}, ("3 classes", "the run's 2")),
    ({"seed": 5}, ("content", "digest")),
    ({"image_size": 32}, ("shape",)),
])
@pytest.mark.parametrize("command", ["evaluate", "evaluate-data", "plan"])
def test_a_run_refuses_a_store_it_was_not_trained_on(ws: Path, regenerate: dict, words: tuple,
                                                     command: str, capsys) -> None:
    write_store(ws / "toy.h5", make_toy(seed=regenerate.get("seed", 0),
                                        num_objects=regenerate.get("objects", 2),
                                        frames_per_track=6,
                                        image_size=regenerate.get("image_size", 24)))
    argv = {"evaluate": ["evaluate", str(ws / "run"), "--horizon", "1"],
            "evaluate-data": ["evaluate", str(ws / "run"), "--data", str(ws / "toy.h5"),
                              "--horizon", "1"],
            "plan": ["plan", str(ws / "run"), "--iterations", "1"]}[command]
    assert_bad_input(argv, ("not the store", *words), capsys, ws)


def test_the_fingerprint_names_what_differs(tmp_path: Path) -> None:
    a = TrackStore(small_store(tmp_path / "a.h5"), in_memory=True)
    recorded = store_fingerprint(a)
    assert fingerprint_difference(recorded, a) is None
    assert store_fingerprint(a) == recorded  # the same bytes, the same digest
    renamed = make_toy(seed=0, num_objects=2, frames_per_track=6, image_size=24)
    renamed.class_names = ["x", "y"]
    b = TrackStore(write_store(tmp_path / "b.h5", renamed), in_memory=True)
    assert fingerprint_difference(recorded, b) == "its class names are not the run's"
    fewer = TrackStore(small_store(tmp_path / "c.h5", tracks_per_arm_split=1), in_memory=True)
    assert fingerprint_difference(recorded, fewer) == "frames 48, the run's store had 96"


# ---------------------------------------------------------------- no run written over


@pytest.mark.parametrize("part", RUN_PARTS)
def test_train_never_writes_over_any_part_of_a_run(part: str, tmp_path: Path, capsys) -> None:
    store = small_store(tmp_path / "toy.h5")
    out = tmp_path / "run"
    out.mkdir()
    if "." in part:
        (out / part).write_text("kept")
    else:
        (out / part).mkdir()
        (out / part / "x").write_text("kept")
    assert_bad_input(train_argv(store, out), ("already holds a run", part, "--resume"), capsys,
                     tmp_path)


def test_a_failed_train_removes_the_folder_it_created(ws: Path, capsys) -> None:
    write_store(ws / "tiny.h5", make_toy(seed=0, num_objects=2, frames_per_track=6,
                                         image_size=8))
    assert_bad_input(train_argv(ws / "tiny.h5", ws / "new"), ("too small", "at least"), capsys,
                     ws)
    assert not (ws / "new").exists()


def test_plan_with_its_store_gone_writes_nothing(ws: Path, capsys) -> None:
    (ws / "toy.h5").unlink()
    assert_bad_input(["plan", str(ws / "run"), "--iterations", "1"], ("toy.h5",), capsys, ws)
    assert not (ws / "run" / "policies").exists()
    small_store(ws / "toy.h5")  # the store is back: the plan is not blocked
    assert main(["plan", str(ws / "run"), "--iterations", "1", "--no-progress"]) == 0


def test_weights_without_their_metadata_are_read(ws: Path, capsys) -> None:
    """A default run (five heads) whose safetensors lost its metadata (another tool wrote it)."""
    before, _ = evaluate(TrainedRun.load(ws / "run"), ["daor", "random"], False, horizon=2)
    weights = load_file(str(ws / "run" / "model.safetensors"))
    save_file(weights, str(ws / "run" / "model.safetensors"))
    after, _ = evaluate(TrainedRun.load(ws / "run"), ["daor", "random"], False, horizon=2)
    for a, b in zip(before, after, strict=True):  # the same decisions, read the same
        assert a.accuracy == b.accuracy and torch.equal(a.record.actions, b.record.actions)
    assert main(["evaluate", str(ws / "run"), "--horizon", "1"]) == 0


# ---------------------------------------------------------------- one writer per folder


def test_a_second_writer_is_refused_and_a_killed_one_blocks_nothing(ws: Path, capsys) -> None:
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from daor.common.folder_lock import folder_lock\n"
         "with folder_lock(sys.argv[1]):\n print('held', flush=True); time.sleep(60)",
         str(ws / "run")], stdout=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONPATH": str(REPO)})
    assert holder.stdout.readline().strip() == "held"
    try:
        for argv in (["evaluate", str(ws / "run"), "--horizon", "1"],
                     ["plan", str(ws / "run"), "--iterations", "1"],
                     train_argv(ws / "toy.h5", ws / "run", "--resume")):
            assert_bad_input(argv, ("another daor command is writing here",), capsys, ws)
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert main(["evaluate", str(ws / "run"), "--horizon", "1"]) == 0  # kill -9 freed it


def test_folder_lock_is_reentrant_and_exclusive(tmp_path: Path) -> None:
    with folder_lock(tmp_path / "f"), folder_lock(tmp_path / "f"):
        code = subprocess.run(
            [sys.executable, "-c", "import sys\nfrom daor.common.folder_lock import folder_lock\n"
             "from daor.common.errors import RunError\n"
             "try:\n with folder_lock(sys.argv[1]): sys.exit(0)\n"
             "except RunError: sys.exit(3)", str(tmp_path / "f")],
            env={**os.environ, "PYTHONPATH": str(REPO)}).returncode
    assert code == 3
    with folder_lock(tmp_path / "f"):  # released
        pass


@pytest.mark.slow
def test_two_trainings_on_one_folder(tmp_path: Path) -> None:
    """Started together: one refuses in one line (exit 2), the other finishes, and the folder
    holds the run a solo training gives. Then kill -9 mid-run, and --resume finishes it with
    the weights of a run never killed."""
    store = small_store(tmp_path / "toy.h5")
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}

    def start(out: Path, *more: str) -> subprocess.Popen:
        argv = train_argv(store, out, "--trunk-epochs", "3", "--threads", "1", *more)
        return subprocess.Popen([sys.executable, "-m", "daor.cli", *argv], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    pair = [start(tmp_path / "shared"), start(tmp_path / "shared")]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in pair]
    assert sorted(code for code, _ in results) == [0, 2], results
    refused = next(err for code, err in results if code == 2).splitlines()
    assert len(refused) == 1 and ("writing here" in refused[0] or "already holds" in refused[0])
    solo = start(tmp_path / "solo")
    assert solo.wait(timeout=300) == 0
    a, b = (load_file(str(tmp_path / d / "model.safetensors")) for d in ("shared", "solo"))
    assert_same_tensors(a, b)

    killed = start(tmp_path / "killed", "--trunk-epochs", "40")
    deadline = time.time() + 120
    while not (tmp_path / "killed" / "checkpoint.pt").exists() and time.time() < deadline:
        time.sleep(0.2)
    killed.send_signal(signal.SIGKILL)
    killed.wait()
    assert killed.returncode == -signal.SIGKILL, "the run ended before the kill"
    assert not (tmp_path / "killed" / "model.safetensors").exists()  # killed mid-work
    resumed = start(tmp_path / "killed", "--trunk-epochs", "40", "--resume")
    whole = start(tmp_path / "whole", "--trunk-epochs", "40")
    assert resumed.wait(timeout=600) == 0, resumed.stderr.read()
    assert whole.wait(timeout=600) == 0, whole.stderr.read()
    assert_same_tensors(*(load_file(str(tmp_path / d / "model.safetensors"))
                          for d in ("killed", "whole")))


# ---------------------------------------------------------------- output paths


@pytest.mark.parametrize(("make_argv", "words"), [
    (lambda r: train_argv(r / "toy.h5", r / "afile"), ("--out", "is a file")),
    (lambda r: train_argv(r / "toy.h5", r / "afile" / "run"), ("--out", "which is a file")),
    (lambda r: ["reproduce", "--data", str(r / "toy.h5"), "--out", str(r / "afile")],
     ("--out", "is a file")),
    (lambda r: ["reproduce", "--data", str(r / "toy.h5"), "--out", str(r / "afile" / "e")],
     ("which is a file",)),
    (lambda r: ["data", "toy", str(r / "adir")], ("is a folder",)),
    (lambda r: ["data", "toy", str(r / "afile" / "t.h5")], ("which is a file",)),
    (lambda r: ["data", "sim", str(r / "adir"), "--preset", "tiny", "--no-progress"],
     ("is a folder",)),
    (lambda r: ["data", "sim", str(r / "afile" / "s.h5"), "--preset", "tiny", "--no-progress"],
     ("which is a file",)),
    (lambda r: ["data", "sheet", str(r / "toy.h5"), "--out", str(r / "adir")],
     ("--out", "is a folder")),
    (lambda r: ["demo", "--out", str(r / "afile")], ("--out", "is a file")),
])
def test_output_paths_are_checked_before_any_work(make_argv, words: tuple, tmp_path: Path,
                                                  capsys) -> None:
    small_store(tmp_path / "toy.h5")
    (tmp_path / "afile").write_text("a file")
    (tmp_path / "adir").mkdir()
    assert_bad_input(make_argv(tmp_path), words, capsys, tmp_path)


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_an_unwritable_folder_is_named(tmp_path: Path) -> None:
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    with pytest.raises(InputError, match="no permission"):
        check_output_file(locked / "x.h5")
    with pytest.raises(InputError, match="no permission"):
        check_output_folder(locked / "run")


# ---------------------------------------------------------------- values where they enter


@pytest.mark.parametrize(("check", "value", "words"), [
    (lambda v: check_count(v, "n"), -1, "at least 0"),
    (lambda v: check_count(v, "n"), 1.5, "whole number"),
    (lambda v: check_count(v, "n"), True, "whole number"),
    (lambda v: check_count(v, "n"), math.nan, "whole number"),
    (lambda v: check_number(v, "x", minimum=0), -0.5, "at least 0"),
    (lambda v: check_number(v, "x"), math.inf, "finite"),
    (lambda v: check_number(v, "x"), "1", "finite number"),
    (lambda v: check_angles(v, "a"), [math.nan, 0.1], "finite"),
    (lambda v: check_angles(v, "a"), [], "empty"),
    (lambda v: check_angles(v, "a"), ["left"], "numbers"),
    (lambda v: check_device(v), "bogus", "unknown"),
    (lambda v: check_device(v), "cpu:0", "unknown"),
    (lambda v: check_threads(v), -1, "at least 0"),
])
def test_each_kind_of_value_is_checked(check, value, words: str) -> None:
    with pytest.raises(InputError, match=words):
        check(value)


def test_the_checks_accept_numpy_scalars() -> None:
    assert check_count(np.int64(3), "n") == 3
    assert check_number(np.float32(0.5), "x") == 0.5
    assert check_angles(np.array([0.1, -0.2]), "a") == pytest.approx((0.1, -0.2))


@pytest.mark.skipif(torch.cuda.is_available(), reason="a CUDA device is available")
def test_cuda_without_cuda_is_refused_everywhere(ws: Path, capsys) -> None:
    from daor.recognizer import ActiveRecognizer

    assert_bad_input(["evaluate", str(ws / "run"), "--device", "cuda"], ("--device", "cuda"),
                     capsys, ws)
    assert_bad_input(["evaluate", str(ws / "run"), "--device", "bogus"], ("--device",),
                     capsys, ws)
    with pytest.raises(InputError, match="no CUDA device"):
        ActiveRecognizer.load(ws / "run", device="cuda")


@pytest.mark.parametrize(("argv", "words"), [
    (lambda r: train_argv(r / "toy.h5", r / "new", "--threads", "-1"), ("--threads",)),
    (lambda r: ["reproduce", "--data", str(r / "toy.h5"), "--out", str(r / "exp"),
                "--threads", "-1"], ("--threads",)),
    (lambda r: ["train", "--data", str(r / "toy.h5"), "--out", str(r / "new"), "--preset",
                "paper", "--momentum", "-0.5", "--no-progress"], ("--momentum",)),
])
def test_impossible_counts_and_rates(argv, words: tuple, ws: Path, capsys) -> None:
    assert_bad_input(argv(ws), words, capsys, ws)
    assert not (ws / "exp").exists() and not (ws / "new").exists()


@pytest.mark.parametrize(("edit", "words"), [
    (lambda c, s: c.update(actions=5), ("config.json", "actions")),
    (lambda c, s: c.update(trunk_epochs="four"), ("config.json", "trunk_epochs")),
    (lambda c, s: c.update(no_revisit="yes"), ("config.json", "no_revisit")),
    (lambda c, s: c.update(gamma=3.0), ("config.json", "gamma")),
    (lambda c, s: s.pop("classes"), ("summary.json", "classes")),
    (lambda c, s: s.update(image_shape="64x64"), ("summary.json", "image shape")),
])
def test_damaged_run_files_are_named(edit, words: tuple, ws: Path, capsys) -> None:
    from daor.recognizer import ActiveRecognizer

    config_path, summary_path = ws / "run" / "config.json", ws / "run" / "summary.json"
    config, summary = json.loads(config_path.read_text()), json.loads(summary_path.read_text())
    edit(config, summary)
    config_path.write_text(json.dumps(config))
    summary_path.write_text(json.dumps(summary))
    assert_bad_input(["evaluate", str(ws / "run"), "--horizon", "1"], words, capsys, ws)
    assert_bad_input(["evaluate", str(ws / "run"), "--data", str(ws / "toy.h5")], words,
                     capsys, ws)
    with pytest.raises(RunError, match=words[0]):
        ActiveRecognizer.load(ws / "run")


def test_a_pickle_for_a_checkpoint_is_one_line(ws: Path, capsys) -> None:
    (ws / "run" / "checkpoint.pt").write_bytes(pickle.dumps({"iteration": 1}))
    assert_bad_input(train_argv(ws / "toy.h5", ws / "run", "--resume"),
                     ("not a readable daor checkpoint",), capsys, ws)


def test_the_environments_refuse_impossible_arguments(ws: Path) -> None:
    import gymnasium as gym

    import daor  # noqa: F401  (registers the environments)

    store = str(ws / "toy.h5")
    with pytest.raises(InputError, match="horizon"):
        gym.make("daor/ActiveRecognition-v0", store=store, horizon=-1)
    with pytest.raises(InputError, match="actions"):
        gym.make("daor/ActiveRecognition-v0", store=store, actions=[math.nan, 0.1])
    live = gym.make("daor/LiveRotation-v0", preset="tiny", continuous=True).unwrapped
    live.reset(seed=0)
    with pytest.raises(InputError, match="action"):
        live.step(np.array([math.nan]))
    with pytest.raises(InputError, match="max_turn"):
        gym.make("daor/LiveRotation-v0", preset="tiny", max_turn=math.inf)


def test_the_recognizer_refuses_wrong_views_and_angles(ws: Path) -> None:
    from daor.recognizer import ActiveRecognizer

    rec = ActiveRecognizer.load(ws / "run")
    good = np.zeros((24, 24, 3), dtype=np.uint8)
    with pytest.raises(InputError, match="24×24×3"):
        rec.observe(np.zeros((32, 32, 3), dtype=np.uint8))
    with pytest.raises(InputError, match="uint8"):
        rec.observe(good.astype(np.float32))
    with pytest.raises(InputError, match="angle"):
        rec.observe(good, angle=math.nan)
    assert rec.seen_angles == []  # nothing half-taken in
    rec.observe(good, angle=0.25)
    assert rec.seen_angles == [0.25]


def test_library_warnings_never_lengthen_an_error(monkeypatch, capsys) -> None:
    """A warning raised during a command that fails is dropped (the error stays one line);
    during one that succeeds it is shown, once, in one line."""
    import warnings

    from daor import cli

    def command(fails: bool):
        def run(args) -> int:
            for _ in range(3):
                warnings.warn("a library's remark\nover two lines", UserWarning, stacklevel=1)
            if fails:
                raise InputError("the problem")
            return 0
        return run

    import daor.cli.report

    for fails, code, shown in ((True, 2, "the problem"), (False, 0, "a library's remark")):
        monkeypatch.setattr(daor.cli.report, "run_report", command(fails))
        assert cli.main(["report", "x"]) == code
        err = capsys.readouterr().err.splitlines()
        assert len(err) == 1 and shown in err[0], err
