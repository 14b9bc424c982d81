"""Safety: nothing runs code from a file without an explicit opt-in, and paths stay inside.

* Belief pickles are unpickled only with --trust-pickle; without it the payload never runs.
* Checkpoints load with ``torch.load(weights_only=True)``: a checkpoint.pt holding a pickle
  that would run code is refused (RunError, exit 2) and its payload never runs.
* Paths in a GERMS manifest or frames.csv cannot reach outside the dataset folder: absolute
  paths, '..' and symbolic links that lead out are refused.
"""

from __future__ import annotations

import builtins
import os
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from daor.cli import main
from daor.common.errors import InputError, RunError
from daor.data.importers.germs_beliefs import read_belief_pickle
from daor.data.importers.germs_frames import import_germs_frames, safe_join
from daor.data.sim.toy import make_toy
from daor.data.store.tracks import write_store
from daor.run.checkpoint import CHECKPOINT_NAME, CHECKPOINT_VERSION, load_checkpoint
from daor.run.config import preset


class Payload:
    """Unpickling this creates `marker` (by calling builtins.open): proof that code ran."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple:
        return (builtins.open, (str(self.marker), "w"))


def _one_line_error(capsys: pytest.CaptureFixture[str], code: int, *words: str) -> str:
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def test_payload_really_runs_when_unpickled(tmp_path: Path) -> None:
    """The payload used below works: plain pickle.loads does create the marker."""
    marker = tmp_path / "ran"
    pickle.loads(pickle.dumps(Payload(marker)))
    assert marker.exists()


# ---------------------------------------------------------------- belief pickles


def test_germs_beliefs_refuses_pickles_without_trust(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    marker = tmp_path / "ran"
    path = tmp_path / "train-left.pickle"
    path.write_bytes(pickle.dumps(Payload(marker)))
    out = tmp_path / "beliefs.h5"
    code = main(["data", "germs-beliefs", str(path), str(out)])
    _one_line_error(capsys, code, "refusing to unpickle", "--trust-pickle")
    assert not marker.exists(), "the pickle's code ran without --trust-pickle"
    assert not out.exists()
    with pytest.raises(InputError, match="refusing"):
        read_belief_pickle(path)
    assert not marker.exists()


def test_germs_beliefs_with_trust_runs_the_pickle_and_reports_bad_content(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """With the opt-in the pickle is loaded (here: its payload runs), and its content —
    not the expected tuple — is still refused as bad input."""
    marker = tmp_path / "ran"
    path = tmp_path / "train-left.pickle"
    path.write_bytes(pickle.dumps(Payload(marker)))
    code = main(["data", "germs-beliefs", str(path), str(tmp_path / "b.h5"), "--trust-pickle"])
    _one_line_error(capsys, code, "expected a tuple")
    assert marker.exists()
    assert not (tmp_path / "b.h5").exists()


# ---------------------------------------------------------------- checkpoints


def _run_folder(tmp_path: Path) -> tuple[Path, Path, list[str]]:
    """A toy store, a run folder with the config `daor train ARGV` would write, and ARGV."""
    store = write_store(tmp_path / "toy.h5",
                        make_toy(seed=0, num_objects=2, frames_per_track=6, image_size=24))
    run = tmp_path / "run"
    run.mkdir()
    config = preset("quick", data=str(store), out=str(run), trunk_epochs=1, head_iterations=1,
                    head_batch=4)
    (run / "config.json").write_text(config.to_json())
    argv = ["train", "--data", str(store), "--out", str(run), "--trunk-epochs", "1",
            "--head-iterations", "1", "--head-batch", "4", "--no-progress", "--resume"]
    return store, run, argv


@pytest.mark.parametrize("where", ["top", "nested"])
def test_malicious_checkpoint_is_refused(tmp_path: Path, where: str,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    _, run, argv = _run_folder(tmp_path)
    marker = tmp_path / "ran"
    payload: object = Payload(marker)
    if where == "nested":  # hidden inside an otherwise well-formed checkpoint
        payload = {"format": "daor-checkpoint", "version": CHECKPOINT_VERSION, "iteration": 1,
                   "model": {"w": torch.zeros(2)}, "rng": {"x": payload}}
    torch.save(payload, run / CHECKPOINT_NAME)  # torch.save pickles whatever it is given
    with pytest.raises(RunError, match="not a readable daor checkpoint"):
        load_checkpoint(run)
    assert not marker.exists(), "loading the checkpoint ran its code"
    before = sorted(p.name for p in run.iterdir())
    code = main(argv)
    _one_line_error(capsys, code, "not a readable daor checkpoint")
    assert not marker.exists(), "daor train --resume ran the checkpoint's code"
    assert sorted(p.name for p in run.iterdir()) == before


def test_plain_checkpoint_still_loads(tmp_path: Path) -> None:
    """Tensors, numbers, strings, lists and dicts (what train() saves) load fine."""
    run = tmp_path / "run"
    run.mkdir()
    payload = {"format": "daor-checkpoint", "version": CHECKPOINT_VERSION, "iteration": 3,
               "model": {"w": torch.arange(3.0)}, "optimizer": {"state": {}, "lr": [0.1]},
               "rng": {"torch": torch.get_rng_state()}}
    torch.save(payload, run / CHECKPOINT_NAME)
    loaded = load_checkpoint(run)
    assert loaded["iteration"] == 3
    assert torch.equal(loaded["model"]["w"], torch.arange(3.0))


# ---------------------------------------------------------------- GERMS paths


def _germs(root: Path, track: str = "t1", file: str = "f0.png") -> Path:
    """A frames folder with one track; frames.csv names `file` for its first frame."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "manifest.csv").write_text(f"track,object,arm,session,split\n{track},o,left,day1,"
                                       "train\n")
    folder = root / "t1"
    folder.mkdir(exist_ok=True)
    for name in ("f0.png", "f1.png"):
        Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(folder / name)
    (folder / "frames.csv").write_text(f"file,joint\n{file},0\nf1.png,512\n")
    return root


def _secret(tmp_path: Path) -> Path:
    """An image outside the dataset folder that must never be read."""
    secret = tmp_path / "outside" / "secret.png"
    secret.parent.mkdir()
    Image.fromarray(np.full((4, 4, 3), 255, np.uint8)).save(secret)
    return secret


@pytest.mark.parametrize("kind", ["absolute", "dotdot", "symlink-file", "symlink-folder"])
def test_germs_frame_paths_stay_inside(tmp_path: Path, kind: str,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    secret = _secret(tmp_path)
    root = tmp_path / "germs"
    if kind == "absolute":
        _germs(root, file=str(secret))
    elif kind == "dotdot":
        _germs(root, file="../../outside/secret.png")
    elif kind == "symlink-file":
        _germs(root, file="link.png")
        os.symlink(secret, root / "t1" / "link.png")
    else:
        _germs(root, file="out/secret.png")
        os.symlink(secret.parent, root / "t1" / "out")
    with pytest.raises(InputError, match=r"outside the dataset folder|absolute path"):
        import_germs_frames(root, image_size=4, workers=1)
    out = tmp_path / "g.h5"
    code = main(["data", "germs-frames", str(root), str(out), "--image-size", "4",
                 "--workers", "1"])
    _one_line_error(capsys, code, "frames.csv line 2")
    assert not out.exists()


@pytest.mark.parametrize("kind", ["absolute", "dotdot", "symlink"])
def test_germs_track_paths_stay_inside(tmp_path: Path, kind: str) -> None:
    _secret(tmp_path)
    root = tmp_path / "germs"
    track = {"absolute": str(tmp_path / "outside"), "dotdot": "../outside",
             "symlink": "t2"}[kind]
    _germs(root, track=track)
    if kind == "symlink":
        os.symlink(tmp_path / "outside", root / "t2")
    with pytest.raises(InputError, match=r"manifest\.csv line 2") as err:
        import_germs_frames(root, image_size=4, workers=1)
    assert "outside" in str(err.value) or "absolute" in str(err.value)


def test_germs_links_inside_the_folder_are_fine(tmp_path: Path) -> None:
    root = _germs(tmp_path / "germs", file="same.png")
    os.symlink(root / "t1" / "f0.png", root / "t1" / "same.png")
    arrays = import_germs_frames(root, image_size=4, workers=1)
    assert arrays.num_frames == 2
    assert safe_join(root, "t1/same.png", "x") == root / "t1" / "same.png"


def test_symlink_loop_is_refused(tmp_path: Path) -> None:
    root = tmp_path / "germs"
    root.mkdir()
    os.symlink(root / "b", root / "a")
    os.symlink(root / "a", root / "b")
    try:
        safe_join(root, "a", "x")
    except InputError:
        return
    # Some Python versions resolve a loop without error (strict=False): then the path
    # resolves inside `root`, and opening it fails later as a missing file.
    assert safe_join(root, "a", "x") == root / "a"
