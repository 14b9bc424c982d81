"""Accuracy against the number of actions, on a hand-made case with known answers."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from daor.cli import main
from daor.data.store.tracks import TrackArrays, write_store
from daor.evaluation.accuracy import POLICIES, evaluate
from daor.evaluation.trained_run import TrainedRun
from daor.train import preset, train

# Two test tracks (labels a=0, b=1) whose per-frame beliefs are given; one action (+1 rad),
# so every policy moves the same way: one frame on, staying put at the track's end.
TEST_BELIEFS = {0: [[0.4, 0.6], [0.9, 0.1], [0.45, 0.55]], 1: [[0.2, 0.8], [0.7, 0.3]]}
# Naive Bayes by hand, one episode per test frame (f0, f1, f2, g0, g1), after 0, 1, 2 actions:
#   f0: [.4,.6] wrong; ×[.9,.1] right; ×[.45,.55] right     f1: right, right, right
#   f2: wrong, and stays at the track's end                 g1: wrong, wrong, wrong
#   g0: [.2,.8] right; ×[.7,.3] right; ×[.7,.3] again wrong
EXPECTED = [2 / 5, 3 / 5, 2 / 5]


def belief_store(path: Path) -> Path:
    beliefs, track, angle, labels, splits = [], [], [], [], []
    tracks = [(0, "test", TEST_BELIEFS[0]), (1, "test", TEST_BELIEFS[1]),
              (0, "train", [[0.6, 0.4], [0.7, 0.3]]), (1, "train", [[0.3, 0.7], [0.1, 0.9]])]
    for t, (label, split, rows) in enumerate(tracks):
        labels.append(label)
        splits.append(split)
        for i, row in enumerate(rows):
            beliefs.append(row)
            track.append(t)
            angle.append(float(i))
    arrays = TrackArrays(
        class_names=["a", "b"], frame_track=np.array(track, dtype=np.int32),
        frame_angle=np.array(angle, dtype=np.float32),
        track_label=np.array(labels, dtype=np.int32), track_arm=np.array(["left"] * 4),
        track_session=np.array(["day1"] * 4), track_split=np.array(splits),
        beliefs=np.array(beliefs, dtype=np.float32))
    return write_store(path, arrays)


def test_known_accuracy_for_every_policy(tmp_path: Path) -> None:
    store = belief_store(tmp_path / "beliefs.h5")
    run_dir = train(preset("quick", data=str(store), out=str(tmp_path / "run"), encoding="nb",
                           trunk_epochs=1, head_iterations=1, head_batch=4, horizon=2,
                           actions=(1.0,)),
                    tensorboard=False)
    run = TrainedRun.load(run_dir)
    results, _ = evaluate(run, list(POLICIES), no_revisit=False, horizon=2)
    for r in results:
        assert r.episodes == 5
        np.testing.assert_allclose(r.accuracy, EXPECTED, rtol=0, atol=1e-7, err_msg=r.policy)
        assert r.record.frames[:, 0].tolist() == [0, 1, 2, 3, 4]
    no_revisit, _ = evaluate(run, ["daor"], no_revisit=True, horizon=2)
    np.testing.assert_allclose(no_revisit[0].accuracy, EXPECTED, rtol=0, atol=1e-7)


@pytest.mark.slow
def test_cli_evaluate_json_and_files(toy_path: Path, tmp_path: Path, capsys) -> None:
    run = train(preset("quick", data=str(toy_path), out=str(tmp_path / "r"), trunk_epochs=1,
                       head_iterations=1, head_batch=4), tensorboard=False)
    assert main(["evaluate", str(run), "--policy", "random", "--horizon", "3", "--json",
                 "--episodes", "40"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["policy"] == "random" and out["horizon"] == 3 and out["episodes"] == 40
    assert out["no_revisit"] is False and len(out["accuracy"]) == 4
    assert all(0.0 <= a <= 1.0 for a in out["accuracy"])
    saved = json.loads((run / "eval" / "random-h3-test.json").read_text())  # not Table 3's 5
    assert saved["accuracy"] == out["accuracy"]
    assert (run / "eval" / "random-h3-test.csv").read_text().startswith("actions,accuracy\n0,")
    assert set(POLICIES) == {"daor", "random", "sequential", "infogain", "oracle"}


def test_ceilings_of_one_move_known_answer() -> None:
    from daor.evaluation.ceilings import ceilings_of_one_move

    right = torch.tensor([[0, 0, 1], [1, 0, 1], [0, 1, 0], [1, 0, 0]])
    allowed = torch.ones(4, 3, dtype=torch.bool)
    allowed[0, 2] = False  # the right frame of start 0 cannot be reached
    got = ceilings_of_one_move(right, allowed, torch.tensor([0, 0, 1, 1]),
                               torch.tensor([0, 2, 1, 0]), torch.tensor([1, 0, 1, 1]))
    # random: (0 + 2/3 + 1/3 + 1/3) / 4; fixed: action 0 (2 of 4); per class: action 0 or 2
    # for class 0 (1 of its 2), 0 or 1 for class 1 (1 of 2); the oracle's actions: 2 of 4
    assert got == pytest.approx({"random": 1 / 3, "chosen": 0.75, "best_fixed": 0.5,
                                 "best_per_class": 0.5, "oracle": 0.5})


def test_cross_fitted_best_chooses_on_the_other_half() -> None:
    from daor.evaluation.ceilings import cross_fitted_best

    # one group of 4 rows: even rows (0, 2) prefer action 0, odd rows (1, 3) action 1, so
    # each half is scored with the other's choice: 0 everywhere, where in hindsight it is 1
    value = torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
    assert cross_fitted_best(value, torch.zeros(4, dtype=torch.long)) == 0.0
    # two groups of one row each: no other half to learn from, so the mean over actions
    assert cross_fitted_best(value[:2], torch.tensor([0, 1])) == 0.5
    # agreeing halves keep their choice
    agree = torch.tensor([[1.0, 0.0], [1.0, 0.0], [0.0, 0.0], [1.0, 0.0]])
    assert cross_fitted_best(agree, torch.zeros(4, dtype=torch.long)) == 0.75


def test_alternate_tracks_split_every_class_by_track() -> None:
    from daor.evaluation.ceilings import alternate_tracks

    # tracks 3, 7, 9 show class 1 and tracks 5, 8 class 0: the 1st and 3rd track of a class
    # go to one fold, the 2nd to the other; every frame goes with its track
    frame_track = torch.tensor([3, 3, 5, 5, 7, 8, 8, 9])
    labels = torch.tensor([1, 1, 0, 0, 1, 0, 0, 1])
    fold = alternate_tracks(frame_track, labels)
    assert fold.tolist() == [True, True, True, True, False, False, False, True]


def test_cross_fitted_best_across_folds() -> None:
    from daor.evaluation.ceilings import ceilings_of_one_move, cross_fitted_best

    # fold A (rows 0, 1) prefers action 0, fold B (rows 2, 3) action 1: each is scored with
    # the other's choice; split by group instead, each group's fold learns from the other
    value = torch.tensor([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])
    fold = torch.tensor([True, True, False, False])
    assert cross_fitted_best(value, torch.zeros(4, dtype=torch.long), fold) == 0.0
    assert cross_fitted_best(value, torch.tensor([0, 1, 0, 1]), fold) == 0.0
    both = torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
    assert cross_fitted_best(both, torch.tensor([0, 1, 0, 1]), fold) == 1.0
    got = ceilings_of_one_move(both.long(), torch.ones(4, 2, dtype=torch.bool),
                               torch.tensor([0, 1, 0, 1]), torch.zeros(4, dtype=torch.long),
                               torch.zeros(4, dtype=torch.long),
                               across={"by_class": torch.tensor([0, 1, 0, 1])}, fold=fold)
    assert got["across_tracks_by_class"] == 1.0 and got["best_fixed"] == 0.5
    # one track per class: one fold is empty, nothing can be carried across tracks
    one = ceilings_of_one_move(both.long(), torch.ones(4, 2, dtype=torch.bool),
                               torch.tensor([0, 1, 0, 1]), torch.zeros(4, dtype=torch.long),
                               torch.zeros(4, dtype=torch.long),
                               across={"by_class": torch.tensor([0, 1, 0, 1])},
                               fold=torch.ones(4, dtype=torch.bool))
    assert math.isnan(one["across_tracks_by_class"])


@pytest.mark.slow
def test_model_ceilings_agree_with_the_evaluation(toy_path: Path, tmp_path: Path) -> None:
    """The head's and the oracle's one-move accuracy are the evaluator's after one action;
    the ceilings are ordered: random and fixed ≤ per class."""
    from daor.env.rotation import RotationEnv
    from daor.evaluation.ceilings import model_ceilings
    from daor.evaluation.trained_run import per_frame_outputs

    run_dir = train(preset("quick", data=str(toy_path), out=str(tmp_path / "r"), trunk_epochs=2,
                           no_revisit=True, head_iterations=2, head_batch=16), tensorboard=False)
    run = TrainedRun.load(run_dir)
    results, _ = evaluate(run, ["daor", "oracle"], no_revisit=True, horizon=1)
    env = RotationEnv(toy_path, "test", "left", run.config.actions, no_revisit=True)
    got = model_ceilings(run.net, env, *per_frame_outputs(run.net, env))
    assert got["single"] == pytest.approx(results[0].accuracy[0])
    assert got["chosen"] == pytest.approx(results[0].accuracy[1])
    assert got["oracle"] == pytest.approx(results[1].accuracy[1])
    assert got["random"] <= got["best_per_class"]
    assert got["best_fixed"] <= got["best_per_class"]
    assert 0.0 <= got["best_per_place"] <= 1.0
    across = [k for k in got if k.startswith("across_tracks_")]
    assert len(across) == 4 and all(0.0 <= got[k] <= 1.0 for k in across)
