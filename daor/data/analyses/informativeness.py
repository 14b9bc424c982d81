"""How informative is each view? Nearest-neighbour accuracy per angle bin: `daor data views`.

A deliberately simple classifier: every test frame takes the label of its nearest training
frame (Euclidean distance between small, per-image standardised thumbnails; beliefs for a
belief store). Its accuracy, grouped by the frame's angle relative to its track's first
frame, shows which parts of the rotation tell the objects apart. If some bins are much
better than others, an agent that chooses where to look can beat one that looks anywhere.

Beside it, the fusion gain (`daor/data/analyses/fusion_gain.py`): the same classifier's accuracy
after the votes of 1, 2, ... random views of the test track are summed. A flat curve means
that a track's views err together, and no policy can gain by looking again.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
import torch

from daor.common.errors import InputError
from daor.common.vocabulary import ARMS
from daor.data.analyses.fusion_gain import (
    fusion_curve,
    random_view_sets,
    random_walk_view_sets,
    vote_log_beliefs,
)
from daor.data.analyses.nearest_neighbour import class_distances
from daor.data.store.tracks import TrackStore, open_store

THUMBNAIL = 16  # thumbnails are THUMBNAIL x THUMBNAIL x 3
FUSION_VIEWS = 6  # the fusion gain is reported for 1 .. FUSION_VIEWS random views


def _features(store: TrackStore, frames: np.ndarray) -> torch.Tensor:
    """Per-frame feature rows: standardised area-downsampled thumbnails, or beliefs."""
    if not store.is_image_store:
        x = torch.from_numpy(np.asarray(store.arrays.beliefs[frames], dtype=np.float32))
        return x / x.sum(dim=1, keepdim=True)
    images = torch.from_numpy(store.images(frames)).permute(0, 3, 1, 2).float() / 255.0
    size = min(THUMBNAIL, images.shape[2], images.shape[3])
    small = torch.nn.functional.adaptive_avg_pool2d(images, size)
    small = (small / small.sum(dim=1, keepdim=True).clamp_min(1e-3)).flatten(1)  # chromaticity
    small = small - small.mean(dim=1, keepdim=True)
    return small / small.norm(dim=1, keepdim=True).clamp_min(1e-6)


def relative_angles(frame_track: np.ndarray, frame_angle: np.ndarray) -> np.ndarray:
    """Each frame's |angle - angle of its track's first frame (lowest index)|, radians."""
    num_tracks = int(frame_track.max()) + 1
    first = np.full(num_tracks, len(frame_track), dtype=np.int64)
    np.minimum.at(first, frame_track, np.arange(len(frame_track)))
    return np.abs(frame_angle.astype(np.float64) - frame_angle[first[frame_track]])


def _accuracy(correct: np.ndarray) -> float | None:
    return float(correct.mean()) if correct.size else None


def view_informativeness(store: str | os.PathLike[str] | TrackStore, arm: str | None = None,
                         bins: int = 12, turns: Any = None) -> dict[str, Any]:
    """Nearest-neighbour test accuracy (train frames -> test frames) per angle bin; JSON-ready.

    Bins split [0, 180] degrees of angle relative to each track's first frame (angles beyond
    go to the last bin). `arm` keeps only that arm's tracks. Returns overall accuracy, chance,
    the accuracy per bin, and per class. `turns`, a function (frame_track, frame_angle) of
    the test frames → their transition table (N, H), adds the fusion gain along random turns
    of that action set.
    """
    if bins < 1:
        raise InputError(f"bins must be at least 1, got {bins}")
    if arm is not None and arm not in ARMS:
        raise InputError(f"arm must be one of {list(ARMS)}, got {arm!r}")
    opened = not isinstance(store, TrackStore)
    store = open_store(store)
    try:
        return _measure(store, arm, bins, turns)
    finally:
        if opened:
            store.close()


def _measure(store: TrackStore, arm: str | None, bins: int, turns: Any) -> dict[str, Any]:
    a = store.arrays
    keep_track = np.ones(a.num_tracks, dtype=bool) if arm is None else a.track_arm == arm
    split = a.track_split[a.frame_track]
    keep = keep_track[a.frame_track]
    train = np.flatnonzero(keep & (split == "train"))
    test = np.flatnonzero(keep & (split == "test"))
    if train.size == 0 or test.size == 0:
        raise InputError(f"{store.path}: needs train and test frames"
                         + ("" if arm is None else f" of the {arm} arm"))
    labels = a.track_label[a.frame_track]
    distances = class_distances(
        _features(store, train).numpy(), labels[train], _features(store, test).numpy(),
        store.num_classes,
    )
    predicted = distances.argmin(axis=1)
    correct = predicted == labels[test]
    shortest = int(np.bincount(a.frame_track[test])[np.unique(a.frame_track[test])].min())
    views = random_view_sets(a.frame_track[test], min(FUSION_VIEWS, shortest) - 1, seed=0)
    votes = vote_log_beliefs(distances)
    fused = fusion_curve(votes, labels[test], views)
    walk = None
    if turns is not None:
        table = turns(a.frame_track[test], a.frame_angle[test])
        walked = fusion_curve(votes, labels[test], random_walk_view_sets(table, FUSION_VIEWS - 1))
        walk = {"views": list(range(1, len(walked) + 1)), "accuracy": walked,
                "gain": walked[-1] - walked[0]}
    width = math.pi / bins
    rel = relative_angles(a.frame_track, a.frame_angle)[test]
    which = np.minimum((rel / width).astype(np.int64), bins - 1)
    per_bin = [
        {"lo_deg": round(math.degrees(b * width), 3),
         "hi_deg": round(math.degrees((b + 1) * width), 3),
         "test_frames": int((which == b).sum()), "accuracy": _accuracy(correct[which == b])}
        for b in range(bins)
    ]
    test_labels = labels[test]
    per_class = {
        name: {"accuracy": _accuracy(correct[test_labels == c]),
               "bins": [_accuracy(correct[(test_labels == c) & (which == b)]) for b in range(bins)]}
        for c, name in enumerate(store.class_names)
    }
    known = [b["accuracy"] for b in per_bin if b["accuracy"] is not None]
    return {
        "store": str(store.path),
        "arm": arm,
        "classifier": "1-NN on 16x16 chromaticity thumbnails" if store.is_image_store
        else "1-NN on normalised beliefs",
        "train_frames": int(train.size),
        "test_frames": int(test.size),
        "classes": store.num_classes,
        "chance": 1.0 / store.num_classes,
        "accuracy": float(correct.mean()),
        "best_bin_accuracy": max(known),
        "worst_bin_accuracy": min(known),
        "bins": per_bin,
        "per_class": per_class,
        "fusion": {"views": list(range(1, len(fused) + 1)), "accuracy": fused,
                   "gain": fused[-1] - fused[0]},
        "fusion_random_turns": walk,
    }


def _curve_lines(title: str, curve: dict[str, Any]) -> list[str]:
    """A fusion curve for the terminal: its title, views, accuracy and gain."""
    return [
        title,
        "   views " + " ".join(f"{v:>6d}" for v in curve["views"]),
        "accuracy " + " ".join(f"{x:>6.3f}" for x in curve["accuracy"]),
        f"gain {100 * curve['gain']:+.1f} points from 1 to {curve['views'][-1]} views",
    ]


def format_informativeness(result: dict[str, Any]) -> str:
    """The per-bin table for the terminal."""
    arm = "both arms" if result["arm"] is None else f"{result['arm']} arm"
    lines = [
        f"{result['store']} ({arm}): {result['classifier']}, {result['train_frames']} train -> "
        f"{result['test_frames']} test frames, {result['classes']} classes "
        f"(chance {result['chance']:.3f})",
        "",
        f"{'angle (deg)':>13} {'frames':>7} {'accuracy':>9}",
    ]
    for b in result["bins"]:
        acc = "-" if b["accuracy"] is None else f"{b['accuracy']:.3f}"
        bar = "" if b["accuracy"] is None else "#" * round(40 * b["accuracy"])
        span = f"{b['lo_deg']:>5.0f} - {b['hi_deg']:<5.0f}"
        lines.append(f"{span} {b['test_frames']:>7} {acc:>9}  {bar}")
    fusion = result["fusion"]
    lines += [
        "",
        f"overall {result['accuracy']:.3f}; best bin {result['best_bin_accuracy']:.3f}, "
        f"worst bin {result['worst_bin_accuracy']:.3f}",
        "",
        *_curve_lines("fusion gain: accuracy after the votes of 1.."
                      f"{fusion['views'][-1]} random views of each test track", fusion),
    ]
    walk = result.get("fusion_random_turns")
    if walk:
        lines += ["", *_curve_lines(
            "along random turns (the paper's 10 actions, revisits allowed): the first view, "
            f"then {walk['views'][-1] - 1} turns", walk)]
    return "\n".join(lines)
