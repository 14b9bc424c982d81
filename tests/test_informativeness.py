"""View informativeness: nearest-neighbour accuracy per angle bin, on made-up stores."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from daor.cli import main
from daor.common.errors import InputError
from daor.data.analyses.informativeness import (
    relative_angles,
    view_informativeness,
)
from daor.data.analyses.nearest_neighbour import nearest_neighbour_labels
from daor.data.store.tracks import TrackArrays, write_store
from daor.env.actions import PAPER_ACTIONS
from daor.env.transitions import transition_table

FRAMES = 24


def _store(path: Path, beliefs: bool = False) -> Path:
    """4 classes, 4 tracks each (2 train, 2 test, both arms); only views past 90° differ."""
    labels, splits, arms, tracks, angles, images = [], [], [], [], [], []
    rng = np.random.default_rng(0)
    for label in range(4):
        for k in range(4):
            t = len(labels)
            labels.append(label)
            splits.append("train" if k < 2 else "test")
            arms.append("left" if k % 2 == 0 else "right")
            theta = rng.uniform(-1, 1) + np.linspace(0, math.pi, FRAMES)
            img = np.full((FRAMES, 8, 8, 3), 100, dtype=np.uint8)
            img[:, :, :, 0] += rng.integers(0, 3, size=(FRAMES, 8, 8)).astype(np.uint8)
            late = np.arange(FRAMES) >= FRAMES // 2
            img[late, label * 2: label * 2 + 2, :, 1] = 250  # the telling part
            tracks.append(np.full(FRAMES, t, np.int32))
            angles.append(theta.astype(np.float32))
            images.append(img)
    images = np.concatenate(images)
    late = np.tile(np.arange(FRAMES) >= FRAMES // 2, 16)
    belief = np.ones((len(images), 4), np.float32)
    belief[late, np.repeat(labels, FRAMES)[late]] += 5.0
    return write_store(path, TrackArrays(
        class_names=[f"c{i}" for i in range(4)], frame_track=np.concatenate(tracks),
        frame_angle=np.concatenate(angles), track_label=np.array(labels, np.int32),
        track_arm=np.array(arms), track_session=np.array(["day1"] * 16),
        track_split=np.array(splits), images=None if beliefs else images,
        beliefs=belief if beliefs else None,
    ))


@pytest.fixture(scope="module")
def store_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _store(tmp_path_factory.mktemp("views") / "views.h5")


def test_late_bins_are_informative_early_ones_are_not(store_path: Path) -> None:
    result = view_informativeness(store_path, bins=12)
    accs = [b["accuracy"] for b in result["bins"]]
    assert all(a == 1.0 for a in accs[6:])
    assert all(a <= 0.5 for a in accs[:6])
    assert result["best_bin_accuracy"] == 1.0 and result["worst_bin_accuracy"] <= 0.5
    assert sum(b["test_frames"] for b in result["bins"]) == result["test_frames"] == 8 * FRAMES
    assert result["chance"] == 0.25 and result["classes"] == 4
    assert result["bins"][0]["lo_deg"] == 0 and result["bins"][-1]["hi_deg"] == 180
    assert result["per_class"]["c2"]["bins"][11] == 1.0
    json.dumps(result)


def test_one_arm_and_bin_count(store_path: Path) -> None:
    result = view_informativeness(store_path, arm="left", bins=4)
    assert result["arm"] == "left" and len(result["bins"]) == 4
    assert result["test_frames"] == 4 * FRAMES and result["train_frames"] == 4 * FRAMES
    with pytest.raises(InputError):
        view_informativeness(store_path, bins=0)
    with pytest.raises(InputError):
        view_informativeness(store_path, arm="middle")


def test_belief_store_works(tmp_path: Path) -> None:
    result = view_informativeness(_store(tmp_path / "b.h5", beliefs=True), bins=2)
    assert result["bins"][1]["accuracy"] == 1.0
    assert "beliefs" in result["classifier"]


def test_nearest_labels_matches_brute_force() -> None:
    gen = torch.Generator().manual_seed(0)
    train, test = torch.randn(50, 7, generator=gen), torch.randn(30, 7, generator=gen)
    labels = np.arange(50) % 5
    brute = labels[torch.cdist(test, train).argmin(dim=1).numpy()]
    assert np.array_equal(nearest_neighbour_labels(train, labels, test), brute)


def test_relative_angles_from_each_tracks_first_frame() -> None:
    track = np.array([1, 1, 0, 0, 1], np.int32)
    angle = np.array([2.0, 3.0, -1.0, 0.5, 1.0], np.float32)
    assert np.allclose(relative_angles(track, angle), [0.0, 1.0, 0.0, 1.5, 1.0])


def test_cli_views_table_and_json(store_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["data", "views", str(store_path), "--bins", "6"]) == 0
    out = capsys.readouterr().out
    assert "accuracy" in out and "150 - 180" in out and "overall" in out
    assert main(["data", "views", str(store_path), "--json"]) == 0
    said = json.loads(capsys.readouterr().out)
    assert len(said["bins"]) == 12

    def turns(frame_track: np.ndarray, frame_angle: np.ndarray) -> torch.Tensor:
        return transition_table(frame_track, frame_angle, PAPER_ACTIONS)

    # the JSON is the library's result, number for number (JSON round-trips its floats)
    assert said == json.loads(json.dumps(view_informativeness(store_path, turns=turns)))
    assert main(["data", "views", str(store_path.parent / "missing.h5")]) == 2


def test_fusion_gain_when_only_some_views_tell(store_path: Path) -> None:
    """Half of each track tells the classes apart: fusing random views of it must help."""
    fusion = view_informativeness(store_path)["fusion"]
    assert fusion["views"] == [1, 2, 3, 4, 5, 6]
    acc = fusion["accuracy"]
    assert 0.5 <= acc[0] <= 0.8  # the telling half right, the other half a guess among 4
    assert acc[-1] > acc[0] + 0.15 and fusion["gain"] == pytest.approx(acc[-1] - acc[0])
