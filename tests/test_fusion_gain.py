"""The fusion-gain measure: random views of the same track, summed log beliefs."""

from __future__ import annotations

import numpy as np
import pytest

from daor.data.analyses.fusion_gain import (
    fusion_curve,
    random_view_sets,
    random_walk_view_sets,
    vote_log_beliefs,
)


def test_random_views_are_other_frames_of_the_same_track() -> None:
    frame_track = np.array([3, 3, 3, 3, 7, 7, 7, 7, 7, 3])  # track 3's frames are not contiguous
    views = random_view_sets(frame_track, 3, seed=1)
    assert views.shape == (10, 4)
    assert (views[:, 0] == np.arange(10)).all()
    for row in views:
        assert len(set(row.tolist())) == 4  # distinct: no view is drawn twice
        assert (frame_track[row] == frame_track[row[0]]).all()
    assert np.array_equal(views, random_view_sets(frame_track, 3, seed=1))
    assert not np.array_equal(views, random_view_sets(frame_track, 3, seed=2))


def test_random_views_cover_the_track_uniformly() -> None:
    frame_track = np.repeat([0, 1], 5)
    views = random_view_sets(np.tile(frame_track, 1), 1, seed=0)
    many = np.concatenate([random_view_sets(frame_track, 1, seed=s)[:, 1] for s in range(400)])
    counts = np.bincount(many[np.arange(len(many)) % 10 == 0], minlength=10)  # from frame 0
    assert counts[0] == 0 and counts[5:].sum() == 0  # never itself, never the other track
    assert counts[1:5].min() > 70  # each of the 4 others about 100 times in 400
    assert views.shape == (10, 2)
    with pytest.raises(ValueError, match="cannot draw"):
        random_view_sets(frame_track, 5)


def test_fusion_curve_known_answer() -> None:
    # 2 classes, one track of 3 frames, label 0: frame 0 says 1 weakly, frames 1-2 say 0
    log_b = np.log(np.array([[0.4, 0.6], [0.8, 0.2], [0.7, 0.3]]))
    labels = np.array([0, 0, 0])
    views = np.array([[0, 1, 2], [1, 0, 2], [2, 1, 0]])
    # 1 view: frames 1 and 2 right (2/3); 2 views: 0+1 right (0.32 > 0.12), 1+0, 2+1 right;
    # 3 views: all right
    assert fusion_curve(log_b, labels, views) == pytest.approx([2 / 3, 1.0, 1.0])
    # a confidently wrong first view outvotes two weakly right ones
    log_b = np.log(np.array([[0.01, 0.99], [0.6, 0.4], [0.6, 0.4]]))
    assert fusion_curve(log_b, labels, np.array([[0, 1, 2]])) == [0.0, 0.0, 0.0]


def test_votes_count_and_ties_go_to_the_closer_class() -> None:
    d = np.array([[1.0, 2.0, 3.0], [2.0, 1.5, 3.0]])  # view 1 votes class 0, view 2 class 1
    scores = vote_log_beliefs(d)
    assert scores.argmax(1).tolist() == [0, 1]
    fused = scores.sum(0)  # one vote each: the tie goes to class 0 (total distance 3 < 3.5)
    assert fused.argmax() == 0
    assert fused[2] < fused[1] < fused[0]


def test_class_distances_match_brute_force() -> None:
    from daor.data.analyses.nearest_neighbour import class_distances, nearest_neighbour_labels

    rng = np.random.default_rng(0)
    train, test = rng.normal(size=(40, 5)), rng.normal(size=(13, 5))
    labels = rng.integers(0, 4, 40)
    labels[labels == 2] = 1  # class 2 has no training rows
    d = class_distances(train, labels, test, 4, batch=5)
    brute = ((test[:, None, :] - train[None, :, :]) ** 2).sum(-1)
    for c in (0, 1, 3):
        np.testing.assert_allclose(d[:, c], brute[:, labels == c].min(1), atol=1e-9)
    assert np.isinf(d[:, 2]).all()
    assert (d.argmin(1) == nearest_neighbour_labels(train, labels, test)).all()


def test_random_walks_follow_the_transition_table() -> None:
    """Known answer: a 4-frame track where turn 0 goes back and turn 1 forward (clipped)."""
    from daor.env.transitions import transition_table

    table = transition_table(np.zeros(4, dtype=np.int64), np.arange(4.0), [-1.0, 1.0])
    walks = random_walk_view_sets(table, 3, seed=0)
    assert walks.shape == (4, 4) and (walks[:, 0] == np.arange(4)).all()
    steps = np.diff(walks, axis=1)
    at_end = (walks[:, :-1] == 0) | (walks[:, :-1] == 3)
    assert (np.abs(steps[~at_end]) == 1).all()  # one frame back or forward inside the track
    assert set(np.unique(steps[at_end])) <= {-1, 0, 1}  # an end stop may stay put
    assert np.array_equal(walks, random_walk_view_sets(table, 3, seed=0))  # seeded
