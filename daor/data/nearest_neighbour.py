"""The single-view nearest-neighbour classifier that measures how hard a store is.

Used for COIL-100's single-view accuracy (`daor.data.coil100`) and for the per-angle
informativeness of any store (`daor.data.informativeness`).
"""

from __future__ import annotations

import numpy as np


def nearest_neighbour_labels(
    train: np.ndarray, train_labels: np.ndarray, test: np.ndarray, batch: int = 1024
) -> np.ndarray:
    """Label of each `test` row's nearest `train` row (squared Euclidean distance, vectorised)."""
    train = np.asarray(train).reshape(len(train), -1).astype(np.float64)
    test = np.asarray(test).reshape(len(test), -1).astype(np.float64)
    labels = np.asarray(train_labels)
    train_sq = (train**2).sum(axis=1)
    out = np.empty(len(test), dtype=labels.dtype)
    for start in range(0, len(test), batch):
        block = test[start : start + batch]
        dist = train_sq[None, :] - 2.0 * block @ train.T  # |x|^2 is the same along a row
        out[start : start + batch] = labels[dist.argmin(axis=1)]
    return out
