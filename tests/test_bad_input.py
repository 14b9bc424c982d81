"""Bad input: one line on stderr naming the problem, exit code 2, no traceback, nothing written.

Every case is a row of a table: how to make the bad input, the command line, and words the
error line must contain. Each case runs through `daor.cli.main` (and a few through a real
`python -m daor.cli` subprocess); afterwards the whole working folder must be byte for byte
as it was before, so nothing was written or half-written (no output, no hidden temp file).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from PIL import Image
from safetensors.torch import save_file

from daor.cli import main
from daor.data.sim.toy import make_toy
from daor.data.store.tracks import TrackStore, write_store
from daor.run.config import preset
from daor.run.directory import CHECKPOINT_NAME, WEIGHTS_NAME

REPO = Path(__file__).resolve().parents[1]

# ---------------------------------------------------------------- stores written with h5py


def _valid_fields() -> dict[str, np.ndarray]:
    """A small valid belief store: 2 classes, 4 tracks (left arm), 3 frames each."""
    track = np.repeat(np.arange(4), 3).astype(np.int32)
    angle = np.tile(np.array([0.0, 0.5, 1.0]), 4).astype(np.float32)
    belief = np.full((12, 2), 0.5, dtype=np.float32)
    return {
        "frames/track": track,
        "frames/angle": angle,
        "frames/belief": belief,
        "tracks/label": np.array([0, 1, 0, 1], dtype=np.int32),
        "tracks/arm": np.array(["left"] * 4, dtype=object),
        "tracks/session": np.array(["day1"] * 4, dtype=object),
        "tracks/split": np.array(["train", "train", "test", "test"], dtype=object),
    }


def write_h5(path: Path, change: Callable[[dict[str, np.ndarray]], None] | None = None) -> Path:
    """Write a store with h5py alone, after `change` edited its fields (in place)."""
    fields = _valid_fields()
    if change is not None:
        change(fields)
    strings = h5py.string_dtype("utf-8")
    with h5py.File(path, "w") as f:
        f.attrs["format"] = "daor-tracks"
        f.attrs["version"] = 1
        f.attrs.create("class_names", np.array(["a", "b"], dtype=object), dtype=strings)
        f.attrs["source"] = "{}"
        for name, value in fields.items():
            if value.dtype == object:
                f.create_dataset(name, data=value, dtype=strings)
            else:
                f.create_dataset(name, data=value)
    return path


def _set(name: str, value: object) -> Callable[[dict[str, np.ndarray]], None]:
    def change(fields: dict[str, np.ndarray]) -> None:
        fields[name] = np.asarray(value, dtype=object if isinstance(value[0], str) else None)

    return change


def _nan_angle(fields: dict[str, np.ndarray]) -> None:
    fields["frames/angle"][4] = np.nan


def _duplicate_angle(fields: dict[str, np.ndarray]) -> None:
    fields["frames/angle"][4] = fields["frames/angle"][3]


def _empty_track(fields: dict[str, np.ndarray]) -> None:
    fields["frames/track"][fields["frames/track"] == 2] = 1  # track 2 loses its frames
    fields["frames/angle"][6:9] += 2.0  # keep track 1's angles distinct


def _truncated(path: Path) -> Path:
    write_store(path, make_toy(seed=0, num_objects=2, frames_per_track=4, image_size=16))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def _chopped_tail(path: Path) -> Path:
    """Only the last few bytes missing: the superblock promises more than the file holds."""
    write_store(path, make_toy(seed=0, num_objects=2, frames_per_track=4, image_size=16))
    data = path.read_bytes()
    path.write_bytes(data[:-100])
    return path


def _overwritten_node(path: Path) -> Path:
    """120 bytes zeroed at the first symbol table node: h5py raises RuntimeError, not
    OSError, on the group it indexes."""
    write_store(path, make_toy(seed=0, num_objects=2, frames_per_track=4, image_size=16))
    data = bytearray(path.read_bytes())
    at = data.find(b"SNOD")
    data[at : at + 120] = bytes(120)
    path.write_bytes(bytes(data))
    return path


def _not_hdf5(path: Path) -> Path:
    path.write_text("track,angle\n0,0.5\n")
    return path


def _unreadable(path: Path) -> Path:
    write_h5(path)
    path.chmod(0)
    return path


STORE_CASES: dict[str, tuple[Callable[[Path], Path | None], tuple[str, ...]]] = {
    # name: (make the store at the path (None: leave it missing), words the error names)
    "missing": (lambda p: None, ("no such file",)),
    "unreadable": (_unreadable, ("permission denied",)),
    "truncated": (_truncated, ("store.h5",)),
    "chopped-tail": (_chopped_tail, ("store.h5",)),
    "overwritten-node": (_overwritten_node, ("store.h5", "damaged")),
    "not-hdf5": (_not_hdf5, ("HDF5",)),
    "directory": (lambda p: p.mkdir(), ("directory",)),
    "wrong-dtype": (lambda p: write_h5(p, _set("frames/track", np.repeat(np.arange(4.0), 3))),
                    ("/frames/track", "dtype float64")),
    "wrong-shape": (lambda p: write_h5(p, _set("frames/angle", np.zeros(7, np.float32))),
                    ("/frames/angle", "length 7")),
    "wrong-belief-shape": (
        lambda p: write_h5(p, _set("frames/belief", np.full((12, 3), 1 / 3, np.float32))),
        ("/frames/belief", "shape"),
    ),
    "missing-dataset": (lambda p: write_h5(p, lambda f: f.pop("tracks/label")),
                        ("/tracks/label", "missing")),
    "empty-track": (lambda p: write_h5(p, _empty_track), ("track 2 has no frames",)),
    "nan-angle": (lambda p: write_h5(p, _nan_angle), ("/frames/angle", "not finite")),
    "duplicate-angle": (lambda p: write_h5(p, _duplicate_angle), ("same angle",)),
    "label-outside-classes": (
        lambda p: write_h5(p, _set("tracks/label", np.array([0, 1, 2, 1], np.int32))),
        ("/tracks/label", "label 2 outside"),
    ),
    "unknown-arm": (lambda p: write_h5(p, _set("tracks/arm", ["left", "middle", "left", "left"])),
                    ("/tracks/arm", "'middle'")),
    "unknown-split": (
        lambda p: write_h5(p, _set("tracks/split", ["train", "valid", "test", "test"])),
        ("/tracks/split", "'valid'"),
    ),
}

# ---------------------------------------------------------------- running a case


def snapshot(root: Path) -> dict[str, str]:
    """Every entry under `root` with a digest of its bytes (folders as 'dir')."""
    out = {}
    for path in sorted(root.rglob("*")):
        rel = str(path.relative_to(root))
        if path.is_dir():
            out[rel] = "dir"
        elif os.access(path, os.R_OK):
            out[rel] = hashlib.sha256(path.read_bytes()).hexdigest()
        else:
            out[rel] = "unreadable"
    return out


def assert_bad_input(
    argv: list[str], words: tuple[str, ...], capsys: pytest.CaptureFixture[str], root: Path
) -> str:
    """Run `daor ARGV` in this process: exit 2, one stderr line with `words`, nothing written."""
    before = snapshot(root)
    capsys.readouterr()
    try:
        code = main(argv)
    except SystemExit as exit_:  # argparse usage errors
        code = exit_.code
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert code == 2, f"exit code {code}; stderr:\n{captured.err}"
    assert "Traceback" not in captured.err
    assert len(lines) == 1, f"expected one line on stderr, got:\n{captured.err}"
    for word in words:
        assert word.lower() in lines[0].lower(), f"{word!r} not in {lines[0]!r}"
    assert snapshot(root) == before, "the command wrote something"
    return lines[0]


@dataclass
class Workspace:
    """A temporary folder with a valid toy store and a finished-looking run folder."""

    root: Path

    @property
    def toy(self) -> Path:
        return self.root / "toy.h5"

    @property
    def out(self) -> Path:
        return self.root / "out"


@pytest.fixture()
def ws(tmp_path: Path) -> Workspace:
    w = Workspace(tmp_path)
    write_store(w.toy, make_toy(seed=0, num_objects=2, frames_per_track=6, image_size=24))
    return w


# ---------------------------------------------------------------- stores


@pytest.mark.parametrize("command", ["info", "train", "evaluate-data", "reproduce"])
@pytest.mark.parametrize("case", sorted(STORE_CASES))
def test_bad_store(case: str, command: str, ws: Workspace,
                   capsys: pytest.CaptureFixture[str]) -> None:
    if case == "unreadable" and os.geteuid() == 0:
        pytest.skip("runs as root: chmod 000 does not stop root from reading")
    make, words = STORE_CASES[case]
    store = ws.root / "store.h5"
    make(store)
    argv = {
        "info": ["data", "info", str(store)],
        "train": ["train", "--data", str(store), "--out", str(ws.out), "--trunk-epochs", "1",
                  "--no-progress"],
        "reproduce": ["reproduce", "--data", str(store), "--out", str(ws.out), "--arms", "left",
                      "--set", "trunk_epochs=1", "--no-progress"],
    }.get(command)
    if command == "evaluate-data":  # a run whose store went bad after training
        run = _fake_run(ws, data=store)
        argv = ["evaluate", str(run), "--horizon", "1"]
    try:
        assert_bad_input(argv, words, capsys, ws.root)
    finally:
        if store.exists():
            store.chmod(0o644)


def test_store_with_mixed_string_kinds_is_still_read(tmp_path: Path) -> None:
    """Fixed-length byte strings (as other HDF5 writers make them) are valid too."""
    path = write_h5(tmp_path / "s.h5")
    with h5py.File(path, "a") as f:
        del f["tracks/arm"]
        f.create_dataset("tracks/arm", data=np.array([b"left"] * 4, dtype="S5"))
    with TrackStore(path) as store:
        assert list(store.arrays.track_arm) == ["left"] * 4


# ---------------------------------------------------------------- image folders (COIL-100)


def _coil_folder(folder: Path, sizes: dict[int, tuple[int, int]] | None = None) -> Path:
    """2 objects x 4 views (0, 5, 60, 65 degrees), 20x20 unless `sizes[obj]` says otherwise."""
    folder.mkdir()
    rng = np.random.default_rng(0)
    for obj in (1, 2):
        w, h = (sizes or {}).get(obj, (20, 20))
        for deg in (0, 5, 60, 65):
            pixels = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
            Image.fromarray(pixels).save(folder / f"obj{obj}__{deg}.png")
    return folder


def test_coil100_corrupt_png(ws: Workspace, capsys: pytest.CaptureFixture[str]) -> None:
    folder = _coil_folder(ws.root / "coil")
    good = (folder / "obj2__5.png").read_bytes()
    (folder / "obj2__5.png").write_bytes(good[: len(good) // 3])  # a truncated PNG
    out = ws.root / "coil.h5"
    assert_bad_input(["data", "coil100", str(folder), str(out), "--image-size", "8",
                      "--workers", "1"], ("obj2__5.png",), capsys, ws.root)


def test_coil100_not_a_png(ws: Workspace, capsys: pytest.CaptureFixture[str]) -> None:
    folder = _coil_folder(ws.root / "coil")
    (folder / "obj1__60.png").write_bytes(b"not an image at all")
    assert_bad_input(["data", "coil100", str(folder), str(ws.root / "coil.h5"), "--workers", "1"],
                     ("obj1__60.png", "not a readable image"), capsys, ws.root)


def test_coil100_no_images(ws: Workspace, capsys: pytest.CaptureFixture[str]) -> None:
    folder = ws.root / "coil"
    folder.mkdir()
    (folder / "README.txt").write_text("nothing here")
    assert_bad_input(["data", "coil100", str(folder), str(ws.root / "coil.h5")],
                     ("no COIL-100 views",), capsys, ws.root)


def test_coil100_missing_folder(ws: Workspace, capsys: pytest.CaptureFixture[str]) -> None:
    assert_bad_input(["data", "coil100", str(ws.root / "nope"), str(ws.root / "coil.h5")],
                     ("nope", "no such folder"), capsys, ws.root)


def test_coil100_mixed_sizes_are_resized(ws: Workspace,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    """Views of different sizes (and aspect ratios) are not an error: all are resized."""
    folder = _coil_folder(ws.root / "coil", sizes={1: (20, 20), 2: (33, 17)})
    out = ws.root / "coil.h5"
    code = main(["data", "coil100", str(folder), str(out), "--image-size", "12",
                 "--workers", "1"])
    assert code == 0, capsys.readouterr().err
    with TrackStore(out, in_memory=True) as store:
        assert store.image_shape == (12, 12, 3)
        assert store.arrays.num_frames == 8


# ---------------------------------------------------------------- run folders


def _train_argv(ws: Workspace, *more: str) -> list[str]:
    return ["train", "--data", str(ws.toy), "--out", str(ws.out), "--trunk-epochs", "1",
            "--head-iterations", "1", "--head-batch", "4", "--no-progress", *more]


def _write_config(ws: Workspace, data: Path | None = None) -> None:
    """The config.json `daor train` would write for `_train_argv(ws)`."""
    config = preset("quick", data=str(data or ws.toy), out=str(ws.out), trunk_epochs=1,
                    head_iterations=1, head_batch=4)
    ws.out.mkdir(exist_ok=True)
    (ws.out / "config.json").write_text(config.to_json())


def _fake_run(ws: Workspace, data: Path | None = None, version: str | None = "1") -> Path:
    """A run folder as `daor train` leaves it, with freshly initialised weights."""
    from daor.env.rotation import RotationEnv
    from daor.train.context import build_network

    _write_config(ws, data)
    env = RotationEnv(str(ws.toy), "train", "left")
    net = build_network(preset("quick"), env)
    meta = None if version is None else {"format": "daor-weights", "version": version}
    save_file({k: v.contiguous() for k, v in net.state_dict().items()},
              str(ws.out / WEIGHTS_NAME), metadata=meta)
    return ws.out


def _trained_run(ws: Workspace) -> Path:
    """A run `daor train` finished, in seconds: one trunk epoch, one head iteration."""
    from daor.train import train

    return train(preset("quick", data=str(ws.toy), out=str(ws.out), trunk_epochs=1,
                        head_iterations=1, head_batch=4, head_members=1), tensorboard=False)


def _damaged_plan(ws: Workspace) -> None:
    from daor.bts.policy import BTS_WEIGHTS
    from daor.run.directory import bts_dir

    _trained_run(ws)
    bts_dir(ws.out).mkdir(parents=True)
    (bts_dir(ws.out) / BTS_WEIGHTS).write_bytes(b"\x00 not a plan")


def _checkpoint(ws: Workspace, version: int) -> None:
    _write_config(ws)
    torch.save({"format": "daor-checkpoint", "version": version, "iteration": 1},
               ws.out / CHECKPOINT_NAME)


RUN_CASES: dict[str, tuple[Callable[[Workspace], object], str, tuple[str, ...]]] = {
    # name: (make the run folder, command, words)
    "evaluate-missing-run": (lambda w: None, "evaluate", ("no such run directory",)),
    "evaluate-empty-folder": (lambda w: w.out.mkdir(), "evaluate", ("config.json",)),
    "evaluate-no-weights": (_write_config, "evaluate", ("no trained weights",)),
    "evaluate-other-version": (lambda w: _fake_run(w, version="2"), "evaluate",
                               ("version '2'",)),
    "evaluate-not-weights": (
        lambda w: (_write_config(w), (w.out / WEIGHTS_NAME).write_text("junk")),
        "evaluate", ("unreadable weights",),
    ),
    # refused before the frame cache (RUN/frame_outputs.safetensors) is written
    "evaluate-bts-no-plan": (lambda w: _trained_run(w), "evaluate-bts",
                             ("no BTS policy", "daor plan")),
    "evaluate-bts-damaged-plan": (_damaged_plan, "evaluate-bts", ("unreadable BTS policy",)),
    "resume-missing-run": (lambda w: None, "resume", ("no such run directory",)),
    "resume-empty-folder": (lambda w: w.out.mkdir(), "resume", ("no run to resume",)),
    "resume-other-version": (lambda w: _checkpoint(w, 1), "resume", ("version 1",)),
    "resume-not-a-checkpoint": (
        lambda w: (_write_config(w), (w.out / CHECKPOINT_NAME).write_bytes(b"\x00junk")),
        "resume", ("not a readable daor checkpoint",),
    ),
    "resume-other-options": (_write_config, "resume-other", ("other options",)),
    "train-over-finished-run": (lambda w: _checkpoint(w, 1), "train", ("--resume",)),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(RUN_CASES))
def test_bad_run_folder(case: str, ws: Workspace, capsys: pytest.CaptureFixture[str]) -> None:
    make, command, words = RUN_CASES[case]
    make(ws)
    argv = {
        "evaluate": ["evaluate", str(ws.out), "--horizon", "1"],
        "evaluate-bts": ["evaluate", str(ws.out), "--horizon", "1", "--policy", "bts"],
        "resume": _train_argv(ws, "--resume"),
        "resume-other": _train_argv(ws, "--resume", "--gamma", "0.5"),
        "train": _train_argv(ws),
    }[command]
    assert_bad_input(argv, words, capsys, ws.root)


# ---------------------------------------------------------------- impossible options


def _left_only_store(ws: Workspace) -> Path:
    return write_h5(ws.root / "left.h5")


OPTION_CASES: dict[str, tuple[Callable[[Workspace], list[str]], tuple[str, ...]]] = {
    "batch-0": (lambda w: _train_argv(w, "--trunk-batch", "0"), ("--trunk-batch",)),
    "negative-epochs": (lambda w: _train_argv(w, "--trunk-epochs", "-3"), ("--trunk-epochs",)),
    "other-recipes-option": (lambda w: _train_argv(w, "--iterations", "3"),
                             ("iterations", "two-phase")),
    "checkpoint-every-0": (lambda w: ["train", "--data", str(w.toy), "--out", str(w.out),
                                      "--preset", "paper", "--iterations", "2",
                                      "--checkpoint-every", "0", "--no-progress"],
                           ("--checkpoint-every",)),
    "gamma-above-1": (lambda w: _train_argv(w, "--gamma", "1.5"), ("gamma",)),
    "dropout-1": (lambda w: _train_argv(w, "--dropout", "1"), ("dropout",)),
    "unknown-encoding": (lambda w: _train_argv(w, "--encoding", "bayes"),
                         ("--encoding", "invalid choice")),
    "not-an-int": (lambda w: _train_argv(w, "--trunk-batch", "four"), ("--trunk-batch",)),
    "no-tracks-for-arm": (
        lambda w: ["train", "--data", str(_left_only_store(w)), "--out", str(w.out),
                   "--arm", "right", "--no-progress"],
        ("no tracks", "'right'"),
    ),
    "cuda-without-cuda": (lambda w: _train_argv(w, "--device", "cuda"), ("cuda",)),
    "evaluate-negative-horizon": (lambda w: ["evaluate", str(w.out), "--horizon", "-1"],
                                ("--horizon",)),
    "evaluate-episodes-0": (lambda w: ["evaluate", str(w.out), "--episodes", "0"],
                            ("--episodes",)),
    "evaluate-unknown-policy": (lambda w: ["evaluate", str(w.out), "--policy", "psychic"],
                                ("--policy", "invalid choice")),
    "reproduce-seeds-0": (
        lambda w: ["reproduce", "--data", str(w.toy), "--out", str(w.out), "--seeds", "0"],
        ("--seeds",),
    ),
    "reproduce-no-tracks-for-arm": (
        lambda w: ["reproduce", "--data", str(_left_only_store(w)), "--out", str(w.out),
                   "--arms", "right"],
        ("no train tracks", "right"),
    ),
    "reproduce-unknown-arm": (
        lambda w: ["reproduce", "--data", str(w.toy), "--out", str(w.out), "--arms", "middle"],
        ("--arms", "invalid choice"),
    ),
    "reproduce-batch-0": (
        lambda w: ["reproduce", "--data", str(w.toy), "--out", str(w.out),
                   "--set", "trunk_batch=0"],
        ("--trunk-batch",),
    ),
    "set-unknown-key": (
        lambda w: ["reproduce", "--data", str(w.toy), "--out", str(w.out), "--set", "colour=1"],
        ("--set", "colour=1"),
    ),
    "set-no-value": (
        lambda w: ["reproduce", "--data", str(w.toy), "--out", str(w.out), "--set", "gamma"],
        ("--set", "gamma"),
    ),
    "set-bad-value": (
        lambda w: ["reproduce", "--data", str(w.toy), "--out", str(w.out),
                   "--set", "gamma=high"],
        ("--set", "'high'"),
    ),
    "set-impossible-value": (
        lambda w: ["reproduce", "--data", str(w.toy), "--out", str(w.out), "--set", "gamma=7"],
        ("gamma",),
    ),
    "set-fixed-key": (
        lambda w: ["reproduce", "--data", str(w.toy), "--out", str(w.out), "--set", "seed=3"],
        ("--set", "seed=3"),
    ),
    "toy-objects-0": (lambda w: ["data", "toy", str(w.root / "t.h5"), "--objects", "0"],
                      ("--objects",)),
    "sim-objects-0": (lambda w: ["data", "sim", str(w.root / "s.h5"), "--objects", "0",
                                 "--no-progress"], ("objects",)),
    "sim-workers-0": (lambda w: ["data", "sim", str(w.root / "s.h5"), "--preset", "tiny",
                                 "--workers", "0", "--no-progress"], ("--workers",)),
    "coil100-train-every-0": (
        lambda w: ["data", "coil100", str(_coil_folder(w.root / "coil")),
                   str(w.root / "c.h5"), "--train-every", "0"],
        ("--train-every",),
    ),
    "ros-sim-negative-repeat": (lambda w: ["ros", "sim", "--repeat", "-1"], ("repeat",)),
    "ros-infinite-tolerance": (lambda w: ["ros", "node", str(w.out), "--tolerance", "inf"],
                               ("--tolerance", "finite")),
    "ros-negative-settle": (lambda w: ["ros", "node", str(w.out), "--settle", "-1"], ("settle",)),
    "ros-joint-range-reversed": (lambda w: ["ros", "node", str(w.out), "--joint-range", "1",
                                            "0"], ("--joint-range", "LOW < HIGH")),
    "ros-sim-unknown-preset": (lambda w: ["ros", "sim", "--preset", "huge"],
                               ("--preset", "invalid choice")),
    "ros-a-run-without-node": (lambda w: ["ros", str(w.out)], ("node", "sim")),
    "output-is-a-folder": (
        lambda w: ["data", "coil100", str(_coil_folder(w.root / "coil")), str(w.root)],
        ("is a folder",),
    ),
}


@pytest.mark.parametrize("case", sorted(OPTION_CASES))
def test_impossible_option(case: str, ws: Workspace,
                           capsys: pytest.CaptureFixture[str]) -> None:
    make, words = OPTION_CASES[case]
    if case == "cuda-without-cuda" and torch.cuda.is_available():
        pytest.skip("a CUDA device is available")
    argv = make(ws)
    assert_bad_input(argv, words, capsys, ws.root)


def test_each_ros_command_shows_its_own_flags(capsys: pytest.CaptureFixture[str]) -> None:
    """`daor ros node --help` and `daor ros sim --help` list their node's options, each
    default as the options declare it."""
    from daor.cli import main
    from daor.ros.options import NodeOptions, SimOptions

    for command, options, own, other in (("node", NodeOptions(), "--tolerance", "--horizon"),
                                         ("sim", SimOptions(), "--horizon", "--tolerance")):
        with pytest.raises(SystemExit) as exit_:
            main(["ros", command, "--help"])
        shown = " ".join(capsys.readouterr().out.split())
        assert exit_.value.code == 0 and own in shown and other not in shown
        assert f"(default: {options.image_topic})" in shown


# ---------------------------------------------------------------- through a real process


@pytest.mark.parametrize(
    ("case", "argv", "words"),
    [
        ("missing-store", ["data", "info", "{root}/missing.h5"], ("no such file",)),
        ("bad-store", ["train", "--data", "{root}/bad.h5", "--out", "{root}/out"],
         ("/tracks/split",)),
        ("unknown-encoding", ["train", "--data", "{root}/bad.h5", "--out", "{root}/out",
                              "--encoding", "x"], ("invalid choice",)),
    ],
)
def test_subprocess(case: str, argv: list[str], words: tuple[str, ...], tmp_path: Path) -> None:
    """The same contract seen from outside: `python -m daor.cli` exits 2 with one line."""
    write_h5(tmp_path / "bad.h5", _set("tracks/split", ["train", "valid", "test", "test"]))
    before = snapshot(tmp_path)
    cmd = [sys.executable, "-m", "daor.cli", *(a.format(root=tmp_path) for a in argv)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    for word in words:
        assert word in lines[0]
    assert snapshot(tmp_path) == before


def test_newline_in_a_name_still_gives_one_line(ws: Workspace,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """A file name with a line break in it is escaped, so the error stays one line."""
    folder = ws.root / "odd\nname"
    line = assert_bad_input(["data", "coil100", str(folder), str(ws.root / "c.h5")],
                            ("no such folder",), capsys, ws.root)
    assert "odd\\nname" in line


def test_folder_path_with_a_nul_byte(ws: Workspace, capsys: pytest.CaptureFixture[str]) -> None:
    """A NUL byte in a path of frames.csv: one line naming the line, not `embedded null
    byte` from the operating system."""
    folder = ws.root / "folder"
    folder.mkdir()
    Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(folder / "a.png")
    (folder / "frames.csv").write_text("path,track,label,arm,session,split,angle\n"
                                       "a\0.png,t1,duck,left,day1,train,0.0\n")
    assert_bad_input(["data", "folder", str(folder), str(ws.root / "f.h5")],
                     ("frames.csv line 2", "NUL byte"), capsys, ws.root)
