"""summary.json follows its schema (daor/train/summary.py) for every recipe, the check names
what breaks it, and config.json is the whole run."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
from safetensors.torch import load_file
from same_tensors import assert_same_tensors

from daor.run.config import TrainConfig
from daor.train import preset, train
from daor.train.shared_trunk import trunk_run_config
from daor.train.summary import SECONDS, summary_problems

SMALL = dict(trunk_epochs=2, trunk_batch=32, head_iterations=2, head_batch=16, head_members=2)


def summary(run: Path) -> dict:
    return json.loads((run / "summary.json").read_text())


@pytest.fixture(scope="module")
def runs(toy_path: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A two-phase run with fold trunks, a paper-preset run, and a run on a shared trunk."""
    root = tmp_path_factory.mktemp("summaries")
    folded = preset("quick", data=str(toy_path), out=str(root / "folds"), folds=2,
                    head_beliefs="out_of_fold", **SMALL)
    paper = preset("paper", data=str(toy_path), out=str(root / "paper"), iterations=2,
                   batch_size=4)
    shared = preset("quick", data=str(toy_path), out=str(root / "shared"), **SMALL)
    trunk = train(trunk_run_config(shared, root / "trunk"), tensorboard=False)
    return {"folds": train(folded, tensorboard=False), "paper": train(paper, tensorboard=False),
            "trunk": trunk, "shared": train(shared, tensorboard=False, trunk_from=trunk)}


@pytest.mark.slow
def test_every_recipe_writes_a_summary_of_the_schema(runs: dict[str, Path]) -> None:
    for run in runs.values():
        assert summary_problems(summary(run)) == [], run
    folds, paper = summary(runs["folds"]), summary(runs["paper"])
    assert {"trunk", "out_of_fold", "calibration", "alpha_fit", "head", "fitted",
            "out_of_fold_accuracy"} <= set(folds)
    assert folds["out_of_fold"]["folds"] == 2 and len(folds["out_of_fold"]["per_fold"]) == 2
    assert "trunk" not in paper and paper["algorithm1"]["iterations"] == 2
    assert "fitted" not in paper  # the paper preset fits nothing after Algorithm 1
    assert set(paper["seconds"]) == set(SECONDS) and paper["seconds"]["values"] == 0.0
    assert "fitted" not in summary(runs["trunk"])  # a trunk run fits nothing after it
    shared = summary(runs["shared"])["trunk"]
    assert shared["shared_from"] == "../trunk" and "shared_from" not in folds["trunk"]


def test_the_schema_check_names_what_breaks_it(runs: dict[str, Path]) -> None:
    good = summary(runs["folds"])
    broken = copy.deepcopy(good)
    del broken["classes"]
    broken["value_phase_seconds"] = 1.0  # timings live in `seconds` alone
    broken["trunk"]["epochs"] = "2"
    del broken["out_of_fold"]["accuracy"]
    del broken["seconds"]["folds"]
    broken["fitted"] = {"alpha": 1}
    problems = summary_problems(broken)
    assert len(problems) == 6, problems
    for words in ("no 'classes'", "unknown key 'value_phase_seconds'", "trunk: epochs: '2'",
                  "out_of_fold: no 'accuracy'", "seconds holds", "fitted: {'alpha': 1}"):
        assert any(words in p for p in problems), (words, problems)


@pytest.mark.slow
def test_config_json_alone_rebuilds_the_run(runs: dict[str, Path], tmp_path: Path) -> None:
    """The run trained from nothing but its config.json (and the same store) has the same
    weights: every hyperparameter is in it."""
    for name in ("folds", "paper"):
        values = json.loads((runs[name] / "config.json").read_text())
        values["data"] = str((runs[name] / values["data"]).resolve())
        values["out"] = str(tmp_path / name)
        again = train(TrainConfig.from_dict(values), tensorboard=False)
        assert_same_tensors(load_file(str(runs[name] / "model.safetensors")),
                            load_file(str(again / "model.safetensors")))
