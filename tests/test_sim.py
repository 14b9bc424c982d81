"""The GERMS-like simulator: protocol counts, determinism by bytes, families, CLI."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from daor.cli import main
from daor.common.errors import InputError
from daor.data.sim.config import PRESETS, config_from
from daor.data.sim.meshes import decimate, load_mesh
from daor.data.sim.renderer import Renderer
from daor.data.sim.scene import PALETTE
from daor.data.sim.simulate import simulate
from daor.data.sim.tracks import draw_tracks, make_objects
from daor.data.store.tracks import TrackStore, validate_arrays

TINY = PRESETS["tiny"]
FAST = replace(TINY, num_objects=3, num_families=1, frames=4, frames_std=0.0, image_size=32)


@pytest.fixture(scope="module")
def tiny():
    return simulate(TINY, seed=3, preset="tiny")


@pytest.mark.slow
def test_tiny_store_validates_and_is_described(tiny) -> None:
    validate_arrays(tiny)
    assert tiny.images.shape[1:] == (64, 64, 3)
    assert tiny.num_tracks == 6 * 10
    assert tiny.source["generator"] == "daor.data.sim.simulate"
    assert tiny.source["preset"] == "tiny" and tiny.source["seed"] == 3
    assert tiny.source["config"]["frames"] == 16
    assert set(tiny.source["meshes"]) == set(tiny.class_names)


def test_protocol_counts_per_object(tiny) -> None:
    for label in range(len(tiny.class_names)):
        mine = tiny.track_label == label
        day1, day2 = mine & (tiny.track_session == "day1"), mine & (tiny.track_session == "day2")
        assert day1.sum() == 6 and day2.sum() >= 4
        assert Counter(tiny.track_arm[day1].tolist()) == {"left": 3, "right": 3}
        assert set(tiny.track_arm[day2].tolist()) == {"left", "right"}
        assert (tiny.track_split[day1] == "train").sum() == 3
        assert (tiny.track_split[day2] == "train").sum() == 2
        for arm in ("left", "right"):  # every arm trains on 1-2 day-1 and 1 day-2 track
            mine_arm = tiny.track_arm == arm
            assert 1 <= (day1 & mine_arm & (tiny.track_split == "train")).sum() <= 2
            assert (day2 & mine_arm & (tiny.track_split == "train")).sum() == 1


def test_splits_are_random_within_each_arm() -> None:
    picks = Counter()
    for seed in range(40):
        for t in draw_tracks(TINY, seed):
            if t.label == 0 and t.session == "day1" and t.split == "train":
                picks[(t.scene.arm, t.scene.grasp)] += 1
    assert len(picks) == 6 and min(picks.values()) > 10  # every day-1 grasp trains sometimes


def test_angles_sweep_pi_distinct_float32(tiny) -> None:
    assert tiny.frame_angle.dtype == np.float32
    for t in range(tiny.num_tracks):
        angles = tiny.frame_angle[tiny.frame_track == t]
        assert np.all(np.diff(angles) > 0)
        assert angles[-1] - angles[0] == pytest.approx(math.pi, abs=1e-5)
    lengths = np.bincount(tiny.frame_track)
    assert lengths.min() >= 2 and abs(lengths.mean() - 16) < 2


@pytest.mark.slow
def test_same_seed_same_bytes_other_seed_differs(tiny) -> None:
    again = simulate(TINY, seed=3)
    assert np.array_equal(again.images, tiny.images)
    assert np.array_equal(again.frame_angle, tiny.frame_angle)
    assert again.track_split.tolist() == tiny.track_split.tolist()
    other = simulate(FAST, seed=4)
    assert not np.array_equal(other.images, simulate(FAST, seed=5).images)


@pytest.mark.slow
def test_bytes_do_not_depend_on_workers() -> None:
    one = simulate(FAST, seed=1, workers=1)
    two = simulate(FAST, seed=1, workers=2)
    assert np.array_equal(one.images, two.images)
    assert np.array_equal(one.frame_angle, two.frame_angle)


def test_splits_differ_by_seed_but_not_the_objects() -> None:
    a, b = draw_tracks(TINY, 0), draw_tracks(TINY, 1)
    assert [t.split for t in a] != [t.split for t in b]
    assert make_objects(TINY) == make_objects(replace(TINY))


def test_shared_palette_and_families() -> None:
    objects = make_objects(PRESETS["small"])
    assert len(objects) == 20 and len({o.name for o in objects}) == 20
    assert {o.colour for o in objects} == set(PALETTE)
    families = Counter(o.mesh for o in objects)
    assert sorted(families.values()) == [4] * 5  # 5 families of 4, no single objects
    for mesh in families:
        members = [o for o in objects if o.mesh == mesh]
        assert len({o.colour for o in members}) == 1
        assert sum(o.mark is None for o in members) == 1
        marks = [o.mark for o in members if o.mark is not None]
        assert len({m.spot for m in marks}) == 3 and len({m.colour for m in marks}) == 3
        assert all(m.colour != members[0].colour for m in marks)
    assert {"duck-plain", "duck-mark-green-front", "duck-mark-blue-left"} <= {
        o.name for o in objects
    }
    assert len(make_objects(PRESETS["paper"])) == 136


def test_each_mark_shows_over_its_own_part_of_the_sweep() -> None:
    """Same scene, plain vs each marked member: the marks show at different angles."""
    objects = make_objects(TINY)
    plain, marked = objects[0], objects[1:3]
    assert all(o.mesh == plain.mesh and o.mark is not None for o in marked)
    assert plain.mark is None
    scene = replace(draw_tracks(TINY, 0)[0].scene, frames=24, tv_seed=None, occlusion=0.0)
    renderer = Renderer(TINY.camera())
    try:
        a, _ = renderer.render_track(plain, scene)
        shown = []
        for obj in marked:
            b, _ = renderer.render_track(obj, scene)
            shown.append((a != b).any(axis=3).sum(axis=(1, 2)))  # pixels that differ per frame
    finally:
        renderer.close()
    front, left = shown  # tiny's families have the front and the left mark
    for pixels in shown:
        assert pixels.max() > 60  # a clear mark somewhere in the sweep...
        assert (pixels < 0.2 * pixels.max()).sum() >= 5  # ...and hidden or nearly so elsewhere
        assert pixels.sum() < 0.08 * a[..., 0].size  # only ever a small part of the image
    assert np.argmax(left) < np.argmax(front)  # the left mark faces the camera first


def test_the_screen_behind_changes_from_frame_to_frame() -> None:
    scene = draw_tracks(TINY, 0)[0].scene
    colours = scene.tv_colours()
    assert colours.shape == (scene.frames, 24, 3) and 0 <= colours.min() <= colours.max() <= 1
    assert np.abs(np.diff(colours, axis=0)).mean() > 0.01  # the "video" moves
    assert np.array_equal(colours, replace(scene).tv_colours())  # and is fixed by its seed


def test_occluders_pass_in_front_of_some_frames_only() -> None:
    """The occluder covers part of the object in the frames drawn for it, and in no others;
    with `occlusion=0` the images are those of a scene without it, pixel for pixel."""
    scene = replace(draw_tracks(TINY, 0)[0].scene, frames=12, tv_seed=None, clutter=(),
                    occlusion=0.0)
    occluded = replace(scene, occlusion=0.5)
    present = occluded.occluders()[:, 0].astype(bool)
    assert 0 < present.sum() < scene.frames
    assert np.array_equal(occluded.occluders(), replace(occluded).occluders())
    assert not replace(scene, occlusion=0.0).occluders()[:, 0].any()
    obj = make_objects(TINY)[0]
    renderer = Renderer(TINY.camera())
    try:
        bare, _ = renderer.render_track(obj, scene)
        covered, _ = renderer.render_track(obj, occluded)
    finally:
        renderer.close()
    changed = (bare != covered).any(axis=3).sum(axis=(1, 2))
    assert (changed[~present] == 0).all()
    assert (changed[present] > 20).all()


def test_lasting_occluders_hold_over_runs_of_frames() -> None:
    """With `occlusion_frames` L an occluder, or its absence, lasts L frames on average: runs
    of identical rows, each starting at a per-frame draw; L = 1 is the per-frame draw."""
    scene = replace(draw_tracks(TINY, 0)[0].scene, frames=4000, occlusion=0.8)
    per_frame = scene.occluders()
    lasting = replace(scene, occlusion_frames=6.0).occluders()
    assert np.array_equal(replace(scene, occlusion_frames=1.0).occluders(), per_frame)
    starts = np.flatnonzero(np.r_[True, (lasting[1:] != lasting[:-1]).any(axis=1)])
    assert 5.0 < len(lasting) / len(starts) < 7.0  # mean run length about 6
    assert np.array_equal(lasting[starts], per_frame[starts])  # a run is that frame's draw
    assert abs(lasting[:, 0].mean() - 0.8) < 0.05


def test_decimate_keeps_meshes_small_and_unit() -> None:
    soup, normals = load_mesh("duck")
    assert len(soup) // 3 <= 1200 and soup.shape == normals.shape
    assert np.linalg.norm(soup, axis=1).max() == pytest.approx(1.0, abs=0.05)
    verts = np.random.default_rng(0).normal(size=(300, 3))
    tris = np.random.default_rng(1).integers(0, 300, size=(5000, 3))
    _, small = decimate(verts, tris, max_triangles=500)
    assert len(small) <= 500


def test_config_checks() -> None:
    with pytest.raises(InputError, match="families"):
        config_from("tiny", num_objects=2)
    with pytest.raises(InputError, match="preset"):
        config_from("huge")
    with pytest.raises(InputError, match="frames"):
        config_from("tiny", frames=1)
    assert config_from("small", frames=None) == PRESETS["small"]
    paper = PRESETS["paper"]  # GERMS-sized (Table 1): 136 objects, 10 tracks of ~150 frames
    assert (paper.num_objects, paper.tracks_per_object, paper.frames) == (136, 10, 150)


def test_cli_sim_writes_a_store(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sim.h5"
    code = main(["data", "sim", str(out), "--preset", "tiny", "--objects", "2", "--frames", "3",
                 "--frames-std", "0", "--image-size", "24", "--workers", "1", "--no-progress",
                 "--seed", "7"])
    assert code == 0 and "wrote" in capsys.readouterr().out
    with TrackStore(out) as store:
        assert store.num_classes == 2 and store.image_shape == (24, 24, 3)
        assert store.arrays.source["seed"] == 7
        assert np.bincount(store.arrays.frame_track).tolist() == [3] * 20


def test_cli_sim_bad_input_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["data", "sim", str(tmp_path / "x.h5"), "--frames", "1"]) == 2
    assert "frames" in capsys.readouterr().err
    assert main(["data", "sim", str(tmp_path / "x.h5"), "--workers", "0", "--objects", "2"]) == 2
    assert not (tmp_path / "x.h5").exists()


def test_interrupted_run_leaves_no_store(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []

    def boom(self, obj, scene):
        calls.append(1)
        if len(calls) > 2:
            raise KeyboardInterrupt
        return np.zeros((scene.frames, 24, 24, 3), np.uint8), scene.angles()

    monkeypatch.setattr(Renderer, "render_track", boom)
    out = tmp_path / "cut.h5"
    code = main(["data", "sim", str(out), "--preset", "tiny", "--objects", "2", "--frames", "3",
                 "--image-size", "24", "--workers", "1", "--no-progress"])
    assert code == 130 and not out.exists() and list(tmp_path.iterdir()) == []
