"""One trunk per arm and seed, and every frame through it once per trunk.

The grid's NB, DR and DN models of one seed share their trunk: the same weights, trained once,
and a model that takes the shared trunk ends as it would have had it trained its own. The
trunk's outputs are kept per run (daor/run/frame_cache.py): evaluating a model puts its test
frames through the trunk at most once, and a model of a shared trunk not even that.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file
from same_tensors import assert_same_tensors

from daor.common.errors import RunError
from daor.env.rotation import RotationEnv
from daor.evaluation.accuracy import evaluate
from daor.evaluation.trained_run import TrainedRun
from daor.experiments.reproduce import reproduce
from daor.model.trunk import VisualTrunk
from daor.run.frame_cache import read_frame_outputs, trunk_digest
from daor.train import preset, train
from daor.train.shared_trunk import trunk_run_config

SMALL = {"trunk_epochs": 2, "trunk_batch": 16, "head_iterations": 3, "head_batch": 16,
         "head_members": 2}


def config(toy_path: Path, out: Path, **kw):
    return preset("quick", data=str(toy_path), out=str(out), **{**SMALL, **kw})


def trunk_weights(run: Path) -> dict[str, torch.Tensor]:
    return {k: v for k, v in load_file(str(run / "model.safetensors")).items()
            if k.startswith("trunk.")}


def without_timings(value: object) -> object:
    """A summary with every key that holds seconds left out, at any depth."""
    if isinstance(value, dict):
        return {k: without_timings(v) for k, v in value.items() if "seconds" not in k}
    if isinstance(value, list):
        return [without_timings(v) for v in value]
    return value


class TrunkCounter:
    """Counts the images that go through any VisualTrunk while it is installed."""

    def __init__(self, monkeypatch) -> None:
        self.images = 0
        forward = VisualTrunk.forward

        def counted(trunk, x):
            self.images += int(x.shape[0])
            return forward(trunk, x)

        monkeypatch.setattr(VisualTrunk, "forward", counted)


@pytest.mark.slow
def test_a_run_on_a_shared_trunk_equals_one_that_trains_its_own(toy_path: Path,
                                                                tmp_path: Path) -> None:
    own = train(config(toy_path, tmp_path / "own", encoding="dirichlet", no_revisit=True),
                tensorboard=False)
    trunk = train(trunk_run_config(config(toy_path, tmp_path / "x"), tmp_path / "trunk"),
                  tensorboard=False)
    shared = train(config(toy_path, tmp_path / "shared", encoding="dirichlet",
                          no_revisit=True), tensorboard=False, trunk_from=trunk)
    assert_same_tensors(load_file(str(own / "model.safetensors")),
                load_file(str(shared / "model.safetensors")))
    assert (own / "metrics.csv").read_text() == (shared / "metrics.csv").read_text()
    a, b = (json.loads((r / "summary.json").read_text()) for r in (own, shared))
    assert b["trunk"].pop("shared_from") == "../trunk"
    assert without_timings(a) == without_timings(b)  # the whole summary, timings aside


@pytest.mark.slow
def test_a_trunk_of_other_options_is_refused(toy_path: Path, tmp_path: Path) -> None:
    trunk = train(trunk_run_config(config(toy_path, tmp_path / "x"), tmp_path / "trunk"),
                  tensorboard=False)
    with pytest.raises(RunError, match="other options than this run's \\(trunk_lr\\)"):
        train(config(toy_path, tmp_path / "run", trunk_lr=0.01), trunk_from=trunk)
    assert not (tmp_path / "run" / "model.safetensors").exists()
    with pytest.raises(RunError, match="not a finished trunk run"):
        train(config(toy_path, tmp_path / "run2"), trunk_from=tmp_path / "run")


@pytest.mark.slow
def test_the_grid_trains_one_trunk_per_arm_and_seed(toy_path: Path, tmp_path: Path,
                                                    monkeypatch) -> None:
    counter = TrunkCounter(monkeypatch)
    reproduce(str(toy_path), str(tmp_path / "exp"), seeds=2, arms=["left"],
              overrides=SMALL, variants=("NB", "DR", "DN"), threads=1)
    exp = tmp_path / "exp"
    assert sorted(p.name for p in (exp / "trunks").iterdir()) == ["left-s0", "left-s1"]
    manifest = json.loads((exp / "experiment.json").read_text())
    assert manifest["trunks"] == ["left-s0", "left-s1"]
    for seed in (0, 1):
        runs = [exp / "runs" / f"{v}-left-s{seed}" for v in ("NB", "DR", "DN")]
        for run in runs[1:]:
            assert_same_tensors(trunk_weights(runs[0]), trunk_weights(run))
        for run in runs:
            summary = json.loads((run / "summary.json").read_text())
            assert summary["trunk"]["shared_from"] == f"../../trunks/left-s{seed}"
            assert "trunk" not in json.loads((run / "timings.json").read_text())
        timings = json.loads((exp / "trunks" / f"left-s{seed}" / "timings.json").read_text())
        assert timings["trunk"] > 0
    assert not torch.equal(trunk_weights(exp / "runs/NB-left-s0")["trunk.softmax.weight"],
                           trunk_weights(exp / "runs/NB-left-s1")["trunk.softmax.weight"])
    # every frame of the arm through each trunk once, in training and evaluation together:
    # 2 trunks × (2 epochs of the training frames + validation every epoch + the frames
    # neither holds + the test frames); nothing at all per model
    train_env = RotationEnv(str(toy_path), "train", "left")
    test_env = RotationEnv(str(toy_path), "test", "left")
    per_trunk = 0
    for seed in (0, 1):
        trunk = exp / "trunks" / f"left-s{seed}"
        rows = json.loads((trunk / "summary.json").read_text())["trunk"]
        per_trunk += (rows["epochs"] * rows["train_frames"]
                      + rows["epochs"] * rows["validation_frames_scored"]
                      + train_env.num_frames - rows["validation_frames_scored"]
                      + test_env.num_frames)
    assert counter.images == per_trunk


@pytest.mark.slow
def test_evaluation_puts_each_test_frame_through_the_trunk_once(toy_path: Path, tmp_path: Path,
                                                                monkeypatch) -> None:
    run_dir = train(config(toy_path, tmp_path / "run"), tensorboard=False)
    run = TrainedRun.load(run_dir)
    digest = trunk_digest(run.net)
    kept = read_frame_outputs(run_dir, digest)
    train_env = RotationEnv(str(toy_path), "train", "left")
    test_env = RotationEnv(str(toy_path), "test", "left")
    assert torch.equal(kept.global_frame, train_env.global_frame.sort().values)
    counter = TrunkCounter(monkeypatch)
    evaluate(run, ["daor", "random", "infogain"], False, 3, "test")
    assert counter.images == test_env.num_frames  # the training frames' are kept
    evaluate(TrainedRun.load(run_dir), ["daor", "random"], False, 3, "test")
    assert counter.images == test_env.num_frames  # and now the test frames' too
    kept = read_frame_outputs(run_dir, digest)
    assert len(kept.global_frame) == train_env.num_frames + test_env.num_frames
    # what is kept is what the trunk gives
    _, scores, features = run.net.perceive_frames(test_env.observations)
    rows = kept.rows(test_env.global_frame)
    assert torch.allclose(kept.scores[rows], scores, atol=1e-5)
    assert torch.allclose(kept.features[rows], features, atol=1e-5)


@pytest.mark.slow
def test_outputs_of_another_trunk_are_not_read(toy_path: Path, tmp_path: Path,
                                               monkeypatch) -> None:
    run_dir = train(config(toy_path, tmp_path / "run"), tensorboard=False)
    run = TrainedRun.load(run_dir)
    before = [r.accuracy for r in evaluate(run, ["daor", "random"], False, 3, "test")[0]]
    other = train(config(toy_path, tmp_path / "other", seed=1), tensorboard=False)
    (run_dir / "frame_outputs.safetensors").unlink()
    (run_dir / "frame_outputs.safetensors").hardlink_to(other / "frame_outputs.safetensors")
    assert read_frame_outputs(run_dir, trunk_digest(run.net)) is None
    counter = TrunkCounter(monkeypatch)
    again = [r.accuracy for r in evaluate(TrainedRun.load(run_dir), ["daor", "random"], False,
                                          3, "test")[0]]
    assert again == before
    assert counter.images == RotationEnv(str(toy_path), "test", "left").num_frames
    (run_dir / "frame_outputs.safetensors").write_bytes(b"not safetensors")
    assert read_frame_outputs(run_dir, trunk_digest(run.net)) is None
