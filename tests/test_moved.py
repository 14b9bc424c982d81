"""Runs and experiments record their store relative to themselves, so that a folder moved
with its store still evaluates and reports; `daor evaluate --data` points a run at a store
that moved alone, and refuses one that does not fit."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from daor.cli import main
from daor.data.sim.toy import make_toy
from daor.data.store.tracks import write_store
from daor.experiments.reproduce import reproduce
from daor.run.directory import eval_path, resolve_store, store_reference


def test_store_references_by_hand(tmp_path: Path) -> None:
    run = tmp_path / "exp" / "runs" / "DN-left-s0"
    assert store_reference(tmp_path / "exp" / "s.h5", run) == "../../s.h5"  # above
    assert store_reference(run / "s.h5", run) == "s.h5"  # inside
    assert store_reference(tmp_path / "exp" / "data" / "s.h5", run, tmp_path / "exp") == (
        "../../data/s.h5")  # inside the experiment
    elsewhere = tmp_path / "other" / "s.h5"
    assert store_reference(elsewhere, run, tmp_path / "exp") == str(elsewhere.resolve())
    assert resolve_store("../../s.h5", run) == str((tmp_path / "exp" / "s.h5").resolve())
    assert resolve_store(str(elsewhere), run) == str(elsewhere)


@pytest.mark.slow
def test_a_moved_experiment_still_evaluates_and_reports(tmp_path: Path, capsys) -> None:
    exp = tmp_path / "exp"
    (exp / "data").mkdir(parents=True)
    store = write_store(exp / "data" / "toy.h5", make_toy(num_objects=3, frames_per_track=8,
                                                         image_size=24))
    reproduce(str(store), str(exp), seeds=1, arms=["left"], variants=("DN",),
              overrides={"trunk_epochs": 1, "head_iterations": 1, "head_batch": 4})
    run = exp / "runs" / "DN-left-s0"
    assert json.loads((run / "config.json").read_text())["data"] == "../../data/toy.h5"
    assert json.loads((exp / "experiment.json").read_text())["data"] == "data/toy.h5"
    def random_turns(run: Path) -> list[float]:
        """The accuracy `daor evaluate --policy random --horizon 2` gives the run."""
        assert main(["evaluate", str(run), "--policy", "random", "--horizon", "2"]) == 0
        assert "policy random" in capsys.readouterr().out
        return json.loads(eval_path(run, "random", True, "test", 2).read_text())["accuracy"]

    before = random_turns(run)
    moved = tmp_path / "exp2"
    shutil.move(exp, moved)
    run = moved / "runs" / "DN-left-s0"
    capsys.readouterr()
    assert random_turns(run) == before  # the moved run reads the same store
    assert main(["report", str(moved)]) == 0
    assert 'id="views-left"' in (moved / "report.html").read_text()  # strips found the store

    # the store moves alone: --data points the run at it
    alone = tmp_path / "stores" / "toy.h5"
    alone.parent.mkdir()
    shutil.move(moved / "data" / "toy.h5", alone)
    assert main(["evaluate", str(run), "--horizon", "1"]) == 2
    assert "toy.h5: no such file" in capsys.readouterr().err
    assert main(["evaluate", str(run), "--horizon", "1", "--data", str(alone)]) == 0
    other = write_store(tmp_path / "other.h5", make_toy(num_objects=4, frames_per_track=8,
                                                        image_size=24))
    assert main(["evaluate", str(run), "--horizon", "1", "--data", str(other)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "classes are not the run's" in err[0]
