"""COIL-100 import: protocol, odd folders, CLI; the real folder where it is present."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from daor.cli import main
from daor.common.errors import InputError
from daor.data.analyses.nearest_neighbour import nearest_neighbour_labels
from daor.data.importers.coil100 import (
    import_coil100,
    is_train_view,
    scan_coil100,
    single_view_nn_accuracy,
)
from daor.data.importers.image_occluder import DISC_SPREAD, draw_discs, paint_discs
from daor.data.store.images import load_image, load_images
from daor.data.store.tracks import TrackStore, write_store

_DEFAULT_REAL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "coil-100"
REAL = Path(os.environ.get("DAOR_COIL100", _DEFAULT_REAL))
needs_real = pytest.mark.skipif(
    not REAL.is_dir(), reason=f"COIL-100 not found at {REAL} (set DAOR_COIL100 to its folder)"
)


def _view(obj: int, deg: int, size: int = 16) -> np.ndarray:
    """A view that depends on object (colour) and angle (a bright column that moves)."""
    img = np.zeros((size, size, 3), dtype=np.uint8)
    img[...] = (40 * obj % 256, 255 - 30 * obj % 256, 90)
    img[:, (deg // 30) % size] = 255
    return img


def _write_coil(folder: Path, objects: int = 3, step: int = 30) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for obj in range(1, objects + 1):
        for deg in range(0, 360, step):
            Image.fromarray(_view(obj, deg)).save(folder / f"obj{obj}__{deg}.png")
    return folder


def _quiet(message: str) -> None:
    pass


def test_protocol_tracks_angles_and_source(tmp_path: Path) -> None:
    arrays = import_coil100(_write_coil(tmp_path / "c"), train_every_deg=90, image_size=8,
                            warn=_quiet)
    assert arrays.class_names == ["obj1", "obj2", "obj3"]
    assert arrays.images.shape == (36, 8, 8, 3)
    assert arrays.track_split.tolist() == ["train", "test"] * 3
    assert arrays.track_label.tolist() == [0, 0, 1, 1, 2, 2]
    assert set(arrays.track_arm) == {"left"} and set(arrays.track_session) == {"turntable"}
    assert np.bincount(arrays.frame_track).tolist() == [4, 8] * 3
    train_deg = np.rad2deg(arrays.frame_angle[arrays.frame_track == 0])
    test_deg = np.rad2deg(arrays.frame_angle[arrays.frame_track == 1])
    np.testing.assert_allclose(train_deg, [0, 90, 180, 270], atol=1e-4)
    np.testing.assert_allclose(test_deg, [30, 60, 120, 150, 210, 240, 300, 330], atol=1e-4)
    assert arrays.source["importer"] == "coil100"
    assert arrays.source["train_every_deg"] == 90 and arrays.source["ignored_files"] == 0
    path = write_store(tmp_path / "c.h5", arrays)
    with TrackStore(path) as store:
        assert store.num_classes == 3 and store.image_shape == (8, 8, 3)


def test_offset_and_single_training_view(tmp_path: Path) -> None:
    folder = _write_coil(tmp_path / "c", objects=1)
    arrays = import_coil100(folder, train_every_deg=360, train_offset_deg=90, image_size=4)
    assert np.rad2deg(arrays.frame_angle[arrays.frame_track == 0]).round().tolist() == [90]
    assert is_train_view(np.array([0, 5, 60, 65, 120]), 60).tolist() == [1, 0, 1, 0, 1]
    assert is_train_view(np.array([10, 70]), 60, 10).tolist() == [1, 1]


def test_grey_odd_sized_and_rgba_images_become_rgb_of_store_size(tmp_path: Path) -> None:
    folder = _write_coil(tmp_path / "c", objects=2)
    Image.fromarray(np.full((13, 20), 77, dtype=np.uint8)).save(folder / "obj1__0.png")
    Image.fromarray(np.full((40, 40, 4), 200, dtype=np.uint8)).save(folder / "obj1__30.png")
    Image.fromarray(np.full((9, 9), 1000, dtype=np.uint16)).save(folder / "obj2__0.png")
    arrays = import_coil100(folder, train_every_deg=60, image_size=8)
    assert arrays.images.shape == (24, 8, 8, 3) and arrays.images.dtype == np.uint8
    assert (arrays.images[0] == 77).all()  # obj1 at 0 degrees: grey, channels equal
    assert (arrays.images[6] == 200).all()  # obj1 at 30 degrees: first test view, alpha gone
    assert (arrays.images[12] == 1000 // 257).all()  # 16-bit grey scaled to 8 bits


def test_other_files_are_ignored_and_counted(tmp_path: Path) -> None:
    folder = _write_coil(tmp_path / "c", objects=2)
    (folder / "README.txt").write_text("hello")
    (folder / "obj1__400.png").write_bytes(b"")
    (folder / "sub").mkdir()
    warnings: list[str] = []
    arrays = import_coil100(folder, image_size=4, warn=warnings.append)
    assert arrays.source["ignored_files"] == 3 and arrays.num_frames == 24
    assert any("ignored 3 entries" in w and "README.txt" in w for w in warnings)


def test_missing_views_skip_an_object_with_a_warning(tmp_path: Path) -> None:
    folder = _write_coil(tmp_path / "c", objects=3)
    for deg in (0, 60, 120, 180, 240, 300):  # obj2 loses all its training views
        (folder / f"obj2__{deg}.png").unlink()
    (folder / "obj3__30.png").unlink()  # obj3 loses one test view: fine
    warnings: list[str] = []
    arrays = import_coil100(folder, train_every_deg=60, image_size=4, warn=warnings.append)
    assert arrays.class_names == ["obj1", "obj3"]
    assert np.bincount(arrays.frame_track).tolist() == [6, 6, 6, 5]
    assert arrays.source["skipped_objects"] == ["obj2"]
    assert any(w.startswith("obj2: skipped: no training view") for w in warnings)


def test_no_usable_object_is_an_error(tmp_path: Path) -> None:
    folder = _write_coil(tmp_path / "c", objects=2, step=60)
    with pytest.raises(InputError, match="no object has both"):
        import_coil100(folder, train_every_deg=60, warn=_quiet)


def test_corrupt_png_names_the_file(tmp_path: Path) -> None:
    folder = _write_coil(tmp_path / "c", objects=2)
    data = (folder / "obj2__90.png").read_bytes()
    (folder / "obj2__90.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match=r"obj2__90\.png: not a readable image"):
        import_coil100(folder, image_size=4)
    (folder / "obj2__90.png").write_bytes(b"not a png at all")
    with pytest.raises(InputError, match=r"obj2__90\.png"):
        import_coil100(folder, image_size=4)


def test_empty_missing_and_wrong_folders(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no COIL-100 views"):
        scan_coil100(tmp_path / "empty")
    with pytest.raises(InputError, match="no such folder"):
        scan_coil100(tmp_path / "nothing")
    (tmp_path / "file.png").write_bytes(b"x")
    with pytest.raises(InputError, match="not a folder"):
        scan_coil100(tmp_path / "file.png")


def test_two_files_for_one_view_is_an_error(tmp_path: Path) -> None:
    folder = _write_coil(tmp_path / "c", objects=1)
    Image.fromarray(_view(1, 0)).save(folder / "obj01__0.png")
    with pytest.raises(InputError, match="two files for object 1 at 0"):
        scan_coil100(folder)


def test_bad_protocol_options() -> None:
    for kwargs, match in (({"train_every_deg": 0}, "train_every_deg"),
                          ({"train_offset_deg": 360}, "train_offset_deg"),
                          ({"image_size": 0}, "image_size"), ({"arm": "middle"}, "arm")):
        with pytest.raises(InputError, match=match):
            import_coil100("/nonexistent", **kwargs)


def test_nearest_neighbour() -> None:
    train = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    test = np.array([[1.0, 1.0], [9.0, 2.0], [2.0, 7.0], [6.0, 0.0]])
    assert nearest_neighbour_labels(train, np.array([5, 6, 7]), test, batch=3).tolist() == [
        5, 6, 7, 6]


def test_single_view_accuracy_on_synthetic_views(tmp_path: Path) -> None:
    arrays = import_coil100(_write_coil(tmp_path / "c", objects=3), train_every_deg=90,
                            image_size=16)
    assert single_view_nn_accuracy(arrays, size=8) == 1.0  # the colour tells the object


def test_pool_and_serial_loading_agree(tmp_path: Path) -> None:
    paths = []
    for i in range(150):
        paths.append(tmp_path / f"{i}.png")
        Image.fromarray(np.full((4, 4, 3), i, dtype=np.uint8)).save(paths[-1])
    pooled = load_images(paths, 2, workers=2)
    assert np.array_equal(pooled, load_images(paths, 2, workers=1))
    assert pooled[:, 0, 0, 0].tolist() == list(range(150))
    with pytest.raises(InputError, match="no such image file"):
        load_image(tmp_path / "missing.png", 4)


def test_cli_writes_a_store_and_errors_write_nothing(tmp_path: Path, capsys) -> None:
    folder = _write_coil(tmp_path / "c", objects=2)
    out = tmp_path / "coil.h5"
    assert main(["data", "coil100", str(folder), str(out), "--train-every", "90",
                 "--image-size", "8"]) == 0
    assert "2 classes, 4 tracks" in capsys.readouterr().out
    assert main(["data", "info", str(out)]) == 0
    (folder / "obj1__30.png").write_bytes(b"broken")
    bad_out = tmp_path / "bad.h5"
    assert main(["data", "coil100", str(folder), str(bad_out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "obj1__30.png" in err
    assert not bad_out.exists() and not list(tmp_path.glob(".bad.h5*"))
    assert main(["data", "coil100", str(tmp_path / "none"), str(bad_out)]) == 2
    assert main(["data", "coil100", str(folder), str(tmp_path)]) == 2  # OUT is a folder
    assert not bad_out.exists()


@needs_real
def test_real_folder_holds_100_objects_of_72_views() -> None:
    found = scan_coil100(REAL)
    assert len(found.views) == 100 and found.num_views == 7200
    assert all(sorted(v) == list(range(0, 360, 5)) for v in found.views.values())


@needs_real
def test_real_subset_import(tmp_path: Path) -> None:
    subset = tmp_path / "subset"
    subset.mkdir()
    for obj in (1, 2, 3):
        for deg in range(0, 360, 5):
            (subset / f"obj{obj}__{deg}.png").symlink_to(REAL / f"obj{obj}__{deg}.png")
    arrays = import_coil100(subset)
    assert arrays.images.shape == (216, 64, 64, 3)
    assert np.bincount(arrays.frame_track).tolist() == [6, 66] * 3
    assert float(arrays.frame_angle.max()) == pytest.approx(np.deg2rad(355), abs=1e-5)


@needs_real
@pytest.mark.slow
def test_real_single_view_accuracy_of_the_default_protocol() -> None:
    arrays = import_coil100(REAL)
    assert arrays.num_frames == 7200 and arrays.num_tracks == 200
    assert single_view_nn_accuracy(arrays) == pytest.approx(0.891, abs=0.005)


def test_second_training_track_for_validation(tmp_path: Path) -> None:
    from daor.data.store.validation import validation_tracks

    arrays = import_coil100(_write_coil(tmp_path / "c"), train_every_deg=90, image_size=8,
                            warn=_quiet, second_train_offset_deg=30)
    assert arrays.track_split.tolist() == ["train", "train", "test"] * 3
    assert np.bincount(arrays.frame_track).tolist() == [4, 4, 4] * 3
    np.testing.assert_allclose(np.rad2deg(arrays.frame_angle[arrays.frame_track == 1]),
                               [30, 120, 210, 300], atol=1e-4)
    np.testing.assert_allclose(np.rad2deg(arrays.frame_angle[arrays.frame_track == 2]),
                               [60, 150, 240, 330], atol=1e-4)
    assert arrays.source["second_train_offset_deg"] == 30
    held = validation_tracks(arrays, "left", 1, seed=0)
    assert len(held) == 3 and set(arrays.track_split[held]) == {"train"}
    with pytest.raises(InputError, match="second-train-offset"):
        import_coil100(tmp_path / "c", second_train_offset_deg=400, warn=_quiet)


def test_painted_disc_covers_the_pixels_whose_centres_it_holds() -> None:
    images = np.zeros((2, 4, 4, 3), dtype=np.uint8)
    # frame 0: a disc at the centre, radius 0.25: pixel centres 0.125..0.875, so the four
    # middle pixels (distance 0.177) are inside and the rest (>= 0.395) outside
    discs = np.array([[1, 0.5, 0.5, 0.25, 0.5], [0, 0.5, 0.5, 0.25, 0.5]])
    out = paint_discs(images, discs)
    painted = out[0, :, :, 0] == 128
    assert painted.tolist() == [[False] * 4, [False, True, True, False],
                                [False, True, True, False], [False] * 4]
    assert (out[0, painted] == 128).all() and (out[0, ~painted] == 0).all()
    assert not out[1].any() and not images.any()  # no disc, and the input is untouched


def test_discs_are_drawn_per_frame_by_the_seed() -> None:
    discs = draw_discs(4000, 0.8, 0.3, seed=5)
    assert abs(discs[:, 0].mean() - 0.8) < 0.03
    assert np.abs(discs[:, 1:3] - 0.5).max() <= DISC_SPREAD and (discs[:, 3] == 0.3).all()
    assert np.array_equal(discs, draw_discs(4000, 0.8, 0.3, seed=5))
    assert not np.array_equal(discs, draw_discs(4000, 0.8, 0.3, seed=6))
    assert not draw_discs(50, 0.0, 0.3, seed=5)[:, 0].any()
    for chance, radius in ((1.5, 0.3), (-0.1, 0.3), (0.5, 0.0), (0.5, 1.2)):
        with pytest.raises(InputError, match="occlu"):
            draw_discs(10, chance, radius, seed=0)


def test_occlusion_changes_the_drawn_frames_only(tmp_path: Path) -> None:
    folder = _write_coil(tmp_path / "c", objects=3)
    plain = import_coil100(folder, train_every_deg=90, image_size=16, warn=_quiet)
    occluded = import_coil100(folder, train_every_deg=90, image_size=16, warn=_quiet,
                              occlusion=0.5, occluder_radius=0.3, seed=1)
    drawn = draw_discs(plain.num_frames, 0.5, 0.3, seed=1)[:, 0].astype(bool)
    changed = (plain.images != occluded.images).any(axis=(1, 2, 3))
    assert changed.sum() > 0 and np.array_equal(changed, drawn)
    assert occluded.source["occlusion"] == 0.5 and occluded.source["occluder_seed"] == 1
    assert plain.source["occlusion"] == 0.0
    with pytest.raises(InputError, match="occlusion"):
        import_coil100(folder, occlusion=2.0)
