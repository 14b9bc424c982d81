"""The contact sheet: a PNG of a few tracks at evenly spaced angles."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from daor.cli import main
from daor.common.errors import InputError
from daor.data.analyses.sheet import make_sheet, pick_tracks, track_columns
from daor.data.store.tracks import TrackArrays, TrackStore, write_store


def test_sheet_is_a_png_with_a_cell_per_track_and_frame(toy_path: Path, tmp_path: Path) -> None:
    out = make_sheet(toy_path, tmp_path / "sheet.png", tracks=3, frames=5, seed=1)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(out) as img:
        width, height = img.size
    assert width > height  # 5 columns, 3 rows
    assert [p.name for p in tmp_path.iterdir()] == ["sheet.png"]  # no temporary left behind


def test_picks_distinct_classes_first_and_depends_on_seed(toy_store: TrackStore) -> None:
    picked = pick_tracks(toy_store, 4, seed=0)
    labels = toy_store.arrays.track_label[picked]
    assert len(set(labels.tolist())) == 4 and np.all(np.diff(labels) >= 0)
    assert np.array_equal(picked, pick_tracks(toy_store, 4, seed=0))
    assert not np.array_equal(pick_tracks(toy_store, 8, seed=0), pick_tracks(toy_store, 8, seed=1))


def test_columns_span_the_rotation_in_order(toy_store: TrackStore) -> None:
    a = toy_store.arrays
    cols = track_columns(toy_store, 2, 5)
    angles = a.frame_angle[cols]
    track = a.frame_angle[a.frame_track == 2]
    assert np.all(a.frame_track[cols] == 2) and np.all(np.diff(angles) > 0)
    assert angles[0] == track.min() and angles[-1] == track.max()


def test_belief_store_and_bad_counts_are_input_errors(tmp_path: Path, toy_path: Path) -> None:
    beliefs = write_store(tmp_path / "b.h5", TrackArrays(
        class_names=["a", "b"], frame_track=np.array([0, 0], np.int32),
        frame_angle=np.array([0.0, 1.0], np.float32), track_label=np.array([0], np.int32),
        track_arm=np.array(["left"]), track_session=np.array(["day1"]),
        track_split=np.array(["train"]), beliefs=np.ones((2, 2), np.float32)))
    with pytest.raises(InputError, match="belief"):
        make_sheet(beliefs, tmp_path / "x.png")
    with pytest.raises(InputError):
        make_sheet(toy_path, tmp_path / "x.png", tracks=0)
    assert not (tmp_path / "x.png").exists()


def test_cli_sheet(toy_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "s.png"
    assert main(["data", "sheet", str(toy_path), "--out", str(out), "--tracks", "2",
                 "--frames", "3"]) == 0
    assert out.exists() and "wrote" in capsys.readouterr().out
