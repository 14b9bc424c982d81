"""The joint phase (daor/train/joint_phase.py): it lowers the paper's objective against its
warm start, trains the trunk and the heads but not α, fits the heads again as the value phase
does, is in config.json and summary.json, and a run killed inside it resumes to the same
weights."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file
from same_tensors import assert_same_tensors

from daor.common.errors import InputError
from daor.env.rotation import RotationEnv
from daor.evaluation.trained_run import TrainedRun
from daor.run.checkpoint import load_checkpoint
from daor.run.config import TrainConfig
from daor.train import preset, train
from daor.train.joint_phase import joint_loss
from daor.train.random_state import RandomState
from daor.train.summary import summary_problems
from daor.train.value_phase import fit_action_heads


def config(toy_path: Path, out: Path, **kw):
    base = dict(data=str(toy_path), out=str(out), trunk_epochs=3, trunk_batch=32,
                head_iterations=3, head_batch=16, head_members=2, joint_batch=16)
    base.update(kw)
    return preset("quick", **base)


def objective(run: Path, seed: int = 123) -> float:
    """The joint objective of `run`'s network on fixed episodes (dropout off, no
    augmentation): the yardstick both networks are measured on."""
    trained = TrainedRun.load(run)
    c = trained.config
    env = RotationEnv(c.data, "train", c.arm, c.actions, no_revisit=c.no_revisit)
    with torch.no_grad():
        loss, _ = joint_loss(trained.net, env, c, RandomState.from_seed(seed, seed_global=False),
                             train=False)
    return float(loss)


@pytest.mark.slow
@pytest.mark.parametrize("encoding", ["nb", "dirichlet"])
def test_the_joint_phase_lowers_the_papers_loss_against_its_warm_start(
        toy_path: Path, tmp_path: Path, encoding: str) -> None:
    """The same seed, the same trunk and value phase: 40 joint iterations lower the objective
    on episodes neither saw, change the trunk and the heads, and leave α where the value
    phase fitted it."""
    warm = train(config(toy_path, tmp_path / "warm", encoding=encoding), tensorboard=False)
    joint = train(config(toy_path, tmp_path / "joint", encoding=encoding,
                         joint_iterations=40, joint_refit_heads=False), tensorboard=False)
    before, after = objective(warm), objective(joint)
    assert after < 0.9 * before
    w, j = load_file(str(warm / "model.safetensors")), load_file(str(joint / "model.safetensors"))
    for part in ("trunk.", "head."):  # the first layer of each
        first = next(k for k in w if k.startswith(part))
        assert not torch.equal(w[first], j[first]), first
    if encoding == "dirichlet":
        assert torch.equal(w["fusion.log_alpha"], j["fusion.log_alpha"])
    summary = json.loads((joint / "summary.json").read_text())
    assert summary_problems(summary) == []
    assert summary["joint"]["iterations"] == 40 and summary["seconds"]["joint"] > 0
    assert summary["joint"]["last"]["joint/loss"] < summary["joint"]["first"]["joint/loss"]
    assert summary["joint"]["calibration"]["temperature"] > 0
    saved = json.loads((joint / "config.json").read_text())
    assert saved["joint_iterations"] == 40 and saved["joint_fused_weight"] == 1.0
    assert "joint" not in json.loads((warm / "summary.json").read_text())


@pytest.mark.slow
@pytest.mark.parametrize("where", [("joint", 7), ("joint heads", 2)])
def test_killed_in_the_joint_phase_resumes_to_the_same_run(toy_path: Path, tmp_path: Path,
                                                           where: tuple[str, int]) -> None:
    """Cut after joint iteration 7 of 12 of a run checkpointed after every iteration, or in
    the heads' fit after it, resumed: the same weights and summary results as an
    uninterrupted run's."""
    full = train(config(toy_path, tmp_path / "full", joint_iterations=12), tensorboard=False)

    def stop(phase: str, done: int, total: int, metrics: dict) -> None:
        if (phase, done) == where:
            raise KeyboardInterrupt

    cut = config(toy_path, tmp_path / "cut", joint_iterations=12, checkpoint_seconds=0.0)
    with pytest.raises(KeyboardInterrupt):
        train(cut, progress=stop, tensorboard=False)
    ckpt = load_checkpoint(tmp_path / "cut")  # the heads' fit saves no state of its own
    assert (ckpt["phase"], ckpt["state"]["iteration"]) == ("joint", 7 if where[1] == 7 else 11)
    resumed = train(cut, resume=True, tensorboard=False)
    assert_same_tensors(load_file(str(full / "model.safetensors")),
                        load_file(str(resumed / "model.safetensors")))
    a, b = (json.loads((r / "summary.json").read_text())["joint"] for r in (full, resumed))
    assert (a["first"], a["last"], a["calibration"]) == (b["first"], b["last"], b["calibration"])
    assert {k: v for k, v in a["head"].items() if k != "seconds"} == {
        k: v for k, v in b["head"].items() if k != "seconds"}


def test_the_joint_phase_belongs_to_the_two_phase_recipe(toy_path: Path,
                                                         tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"joint_iterations.*belongs to the joint phase"):
        preset("paper", data=str(toy_path), out=str(tmp_path / "r"),
               joint_iterations=5).validate()


@pytest.mark.slow
def test_the_heads_fitted_again_are_the_value_phases_on_the_trunk_the_joint_phase_leaves(
        toy_path: Path, tmp_path: Path) -> None:
    """`joint_refit_heads` changes the heads alone: the same trunk and α as without it, and
    heads equal to those the value phase's fit gives on that trunk's outputs."""
    stale = train(config(toy_path, tmp_path / "stale", joint_iterations=6,
                         joint_refit_heads=False), tensorboard=False)
    again = train(config(toy_path, tmp_path / "again", joint_iterations=6), tensorboard=False)
    s, a = (load_file(str(r / "model.safetensors")) for r in (stale, again))
    assert s.keys() == a.keys()
    for key in s:
        assert torch.equal(s[key], a[key]) != key.startswith("head."), key
    run = TrainedRun.load(stale)
    c, net = run.config, run.net
    env = RotationEnv(c.data, "train", c.arm, c.actions, no_revisit=c.no_revisit)
    scores, features = net.perceive_frames(env.observations)[1:]
    fitted: dict[str, str] = {}
    head = fit_action_heads(net, c, env, None, None, net.log_beliefs(scores), None, features,
                            fitted, None)
    assert_same_tensors({k: v for k, v in net.state_dict().items() if k.startswith("head.")},
                        {k: v for k, v in a.items() if k.startswith("head.")})
    summary = json.loads((again / "summary.json").read_text())
    assert summary_problems(summary) == []
    assert summary["joint"]["head"]["iterations"] == head["iterations"] == 3
    assert "head" not in json.loads((stale / "summary.json").read_text())["joint"]
    assert json.loads((again / "config.json").read_text())["joint_refit_heads"] is True


def test_an_older_runs_joint_phase_reads_as_keeping_its_heads(toy_path: Path,
                                                                tmp_path: Path) -> None:
    """A config.json of a daor before `joint_refit_heads` reads as what that daor did."""
    saved = dataclasses.asdict(config(toy_path, tmp_path / "r", joint_iterations=5))
    del saved["joint_refit_heads"]
    assert TrainConfig.from_dict(saved).joint_refit_heads is False
    assert TrainConfig.from_dict({**saved, "joint_iterations": 0}).joint_refit_heads is True
