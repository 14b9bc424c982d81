"""How much do more views help? Accuracy against the number of random views of a track.

The measure is policy-free: every test frame starts an episode, `k` other frames of the same
track are drawn uniformly without replacement, and the per-view log beliefs are summed
(Naive Bayes fusion). If errors were a property of the whole track (its light, grasp,
scene), the curve would be flat whatever the classifier; where views carry complementary
evidence, as on GERMS, it rises. `daor data views` prints it for a 1-NN classifier, and the
training loop for the network's own beliefs.
"""

from __future__ import annotations

import numpy as np


def random_view_sets(frame_track: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """(N, k + 1) frame indices: each frame first, then `k` other random frames of its track.

    `frame_track` (N,) gives each frame's track; frames are indexed 0..N-1 in that array.
    Vectorised: one random key per (frame, track position), the k smallest keys win.
    """
    frame_track = np.asarray(frame_track)
    n = len(frame_track)
    order = np.argsort(frame_track, kind="stable")
    tracks, first, length = np.unique(frame_track[order], return_index=True, return_counts=True)
    if k < 0:
        raise ValueError(f"k must be non-negative, got {k}")
    if n and k > int(length.min()) - 1:
        raise ValueError(f"a track has {int(length.min())} frames: cannot draw {k} other views")
    which = np.searchsorted(tracks, frame_track)  # each frame's track, as an index into tracks
    pos_of = np.empty(n, dtype=np.int64)
    pos_of[order] = np.arange(n) - first[which[order]]  # each frame's position in its track
    rng = np.random.default_rng(seed)
    keys = rng.random((n, int(length.max()) if n else 0))
    cols = np.arange(keys.shape[1])[None, :]
    keys[cols >= length[which][:, None]] = np.inf  # past the end of the frame's track
    keys[np.arange(n), pos_of] = np.inf  # the frame itself
    picks = np.argsort(keys, axis=1, kind="stable")[:, :k]
    others = order[first[which][:, None] + picks]
    return np.concatenate([np.arange(n)[:, None], others], axis=1)


def random_walk_view_sets(next_frame: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """(N, k + 1) frame indices: each frame first, then `k` uniformly random turns from it.

    `next_frame` (N, H) is the frame each of H turns leads to (`daor.env.transition_table`
    over the same N frames). Revisits are allowed, as for DR-Rnd: what random turns of the
    action set see, where `random_view_sets` draws views anywhere on the track.
    """
    table = np.asarray(next_frame, dtype=np.int64)
    n, h = table.shape
    rng = np.random.default_rng(seed)
    path = [np.arange(n)]
    for turn in rng.integers(h, size=(k, n)):
        path.append(table[path[-1], turn])
    return np.stack(path, axis=1)


def fusion_curve(log_beliefs: np.ndarray, labels: np.ndarray, views: np.ndarray) -> list[float]:
    """Accuracy after fusing the first 1, 2, ..., k + 1 views of each row of `views`.

    `log_beliefs` (N, C) per frame, `labels` (N,), `views` (M, k + 1) frame indices whose
    first column is the episode's own frame (its label is the episode's label).
    """
    fused = np.cumsum(np.asarray(log_beliefs, dtype=np.float64)[views], axis=1)  # (M, k+1, C)
    truth = np.asarray(labels)[views[:, 0]]
    return [float(x) for x in (fused.argmax(-1) == truth[:, None]).mean(0)]


def vote_log_beliefs(distances: np.ndarray) -> np.ndarray:
    """Log beliefs of a nearest-neighbour vote from per-class distances (N, C).

    One vote for the nearest class, so that summing views counts votes; a tiny share of the
    distance breaks ties between equally many votes in favour of the closer classes.
    """
    d = np.asarray(distances, dtype=np.float64)
    vote = (d == d.min(axis=1, keepdims=True)).astype(np.float64)
    scale = np.abs(d).max() if d.size and np.isfinite(d).all() and np.abs(d).max() > 0 else 1.0
    return vote - 1e-6 * d / scale
