"""Out-of-fold beliefs: folds by tracks or by arcs, tables from trunks that never saw the
frame, resume inside the fold loop, and the options that read the table."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from same_tensors import assert_same_tensors

from daor.bts.plan import PlanConfig, plan
from daor.common.errors import InputError
from daor.data.sim.toy import make_toy
from daor.data.store.folds import NO_FOLD, frame_folds
from daor.data.store.tracks import TrackArrays, open_store, write_store
from daor.evaluation.trained_run import TrainedRun
from daor.run.config import TrainConfig
from daor.train import preset, train


def quick(data: Path, out: Path, **kw) -> TrainConfig:
    base = dict(data=str(data), out=str(out), trunk_epochs=3, trunk_batch=32,
                head_iterations=3, head_batch=16, head_members=2, folds=2,
                head_beliefs="out_of_fold")
    base.update(kw)
    return preset("quick", **base)


def arrays(tracks: list[tuple[int, str, str, list[float]]]) -> TrackArrays:
    """A belief-free store layout: one (label, arm, split, angles) per track."""
    frame_track = np.concatenate([np.full(len(a), i) for i, (*_, a) in enumerate(tracks)])
    return TrackArrays(
        class_names=["a", "b"],
        frame_track=frame_track.astype(np.int32),
        frame_angle=np.concatenate([np.asarray(a, np.float32) for *_, a in tracks]),
        track_label=np.asarray([t[0] for t in tracks], np.int32),
        track_arm=np.asarray([t[1] for t in tracks]),
        track_session=np.asarray(["s"] * len(tracks)),
        track_split=np.asarray([t[2] for t in tracks]),
    )


def test_folds_deal_whole_tracks_or_cut_one_track_into_arcs() -> None:
    a = arrays([(0, "left", "train", [0.0, 0.1])] * 4               # tracks 0-3: object a
               + [(1, "left", "train", [0.5, 0.1, 0.3, 0.2, 0.6, 0.4]),  # 4: object b, one track
                  (0, "left", "test", [0.0, 0.1]), (0, "right", "train", [0.0, 0.1])])
    fold = frame_folds(a, "left", 2, seed=3)
    by_track = [set(fold[a.frame_track == t].tolist()) for t in range(4)]
    assert all(len(s) == 1 for s in by_track)  # a whole track is in one fold
    assert sorted(s.pop() for s in by_track) == [0, 0, 1, 1]  # two tracks per fold
    arcs = fold[a.frame_track == 4]  # angles 0.5 0.1 0.3 0.2 0.6 0.4: lower half is arc 0
    assert arcs.tolist() == [1, 0, 0, 0, 1, 1]
    assert (fold[a.frame_track >= 5] == NO_FOLD).all()  # test split, other arm
    assert np.array_equal(fold, frame_folds(a, "left", 2, seed=3))
    excluded = frame_folds(a, "left", 2, seed=3, exclude_tracks=np.array([0]))
    assert (excluded[a.frame_track == 0] == NO_FOLD).all()
    with pytest.raises(InputError, match="at least 2 folds"):
        frame_folds(a, "left", 1, seed=0)


@pytest.mark.slow
def test_table_rows_come_from_the_trunk_that_never_saw_them(toy_path: Path, tmp_path: Path,
                                                            monkeypatch) -> None:
    """Each fold trunk's training frames are recorded; every row of the table equals the
    scores of the trunk whose training frames exclude that frame (or, for the validation
    tracks, of the final trunk, which never trained on them)."""
    from daor.train import out_of_fold

    trained: list[tuple[set[int], dict[str, torch.Tensor]]] = []
    real = out_of_fold.train_trunk

    def spy(net, frames, *args, **kwargs):
        out = real(net, frames, *args, **kwargs)
        trained.append((set(frames.global_frame.tolist()),
                        {k: v.clone() for k, v in net.trunk.state_dict().items()}))
        return out

    monkeypatch.setattr(out_of_fold, "train_trunk", spy)
    run = train(quick(toy_path, tmp_path / "r"), tensorboard=False)
    table = load_file(str(run / "out_of_fold.safetensors"))
    summary = json.loads((run / "summary.json").read_text())
    assert len(trained) == 2 and summary["fitted"]["action heads"].startswith("out-of-fold")
    store = open_store(toy_path, in_memory=True)
    frames = table["global_frame"].numpy()
    images = torch.as_tensor(store.observations(frames))
    net = TrainedRun.load(run).net
    _, expected, _ = net.perceive_frames(images)  # the final trunk: the validation tracks' rows
    on_validation = np.isin(store.arrays.frame_track[frames], summary["validation_tracks"])
    assert on_validation.any() and not on_validation.all()
    unseen_by = np.zeros(len(frames), dtype=int)
    for seen, weights in trained:
        assert not (set(frames[on_validation].tolist()) & seen)  # selection only
        unseen = ~np.isin(frames, list(seen)) & ~on_validation
        unseen_by += unseen
        net.trunk.load_state_dict(weights)
        _, scores, _ = net.perceive_frames(images[unseen])
        expected[torch.as_tensor(unseen)] = scores
    assert (unseen_by[~on_validation] == 1).all()  # exactly one fold trunk never saw each frame
    torch.testing.assert_close(table["scores"], expected, rtol=1e-4, atol=1e-4)


@pytest.mark.slow
def test_killed_in_the_fold_loop_resumes_to_the_same_run(toy_path: Path,
                                                          tmp_path: Path) -> None:
    full = train(quick(toy_path, tmp_path / "full"), tensorboard=False)

    def stop_in_fold_1(phase: str, done: int, total: int, metrics: dict) -> None:
        # 6 steps of fold 0, then fold 1's second epoch begins
        if phase == "out_of_fold" and done == 6 + 3:
            raise KeyboardInterrupt

    config = quick(toy_path, tmp_path / "cut", checkpoint_seconds=0.0)  # every epoch
    with pytest.raises(KeyboardInterrupt):
        train(config, progress=stop_in_fold_1, tensorboard=False)
    assert not (tmp_path / "cut" / "out_of_fold.safetensors").exists()
    ckpt = torch.load(tmp_path / "cut" / "checkpoint.pt", weights_only=True)
    assert ckpt["phase"] == "out_of_fold" and list(ckpt["results"]) == ["trunk"]
    state = ckpt["state"]
    assert list(state["scores"]) == [0] and (state["current"]["fold"],
                                             state["current"]["epoch"]) == (1, 1)
    resumed = train(config, resume=True, tensorboard=False)
    for name in ("model.safetensors", "out_of_fold.safetensors"):
        a, b = (load_file(str(r / name)) for r in (full, resumed))
        assert_same_tensors(a, b)


@pytest.mark.slow
def test_one_track_per_object_fits_on_out_of_fold_beliefs(tmp_path: Path, caplog) -> None:
    """A turntable-like store (one training track per object) has no validation tracks: the
    temperature and α are fitted on the out-of-fold table instead of silently skipped."""
    store = write_store(tmp_path / "one.h5", make_toy(seed=1, tracks_per_arm_split=1))
    run = train(quick(store, tmp_path / "r"), tensorboard=False)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["validation_tracks"] == []
    assert summary["out_of_fold"]["objects_by_arcs"] == 4
    assert summary["fitted"]["temperature"] == "out-of-fold beliefs of the training tracks"
    assert summary["fitted"]["alpha"] == "out-of-fold beliefs of the training tracks"
    without = train(quick(store, tmp_path / "plain", folds=0, head_beliefs="in_fold"),
                    tensorboard=False)
    fitted = json.loads((without / "summary.json").read_text())["fitted"]
    assert fitted["temperature"].startswith("not fitted: no validation tracks and no folds")
    assert "daor: value phase: temperature not fitted" in caplog.text


@pytest.mark.slow
def test_plan_on_out_of_fold_beliefs_needs_the_table(toy_path: Path, tmp_path: Path) -> None:
    run = train(quick(toy_path, tmp_path / "r", folds=0, head_beliefs="in_fold"),
                tensorboard=False)
    with pytest.raises(InputError, match="no out-of-fold beliefs"):
        plan(run, PlanConfig(beliefs="out_of_fold", iterations=2))
    assert not (run / "policies").exists()  # refused before anything is written


@pytest.mark.parametrize(("options", "message"), [
    ({"folds": 1}, "folds must be 0"),
    ({"folds": 0, "head_beliefs": "out_of_fold"}, "needs folds"),
    ({"head_beliefs": "both"}, "unknown `head_beliefs`"),
])
def test_fold_options_are_checked(options: dict, message: str) -> None:
    with pytest.raises(InputError, match=message):
        TrainConfig(**options).validate()
    with pytest.raises(InputError, match="recipe two-phase"):
        TrainConfig(recipe="algorithm1", alpha_fit="online", folds=2).validate()
