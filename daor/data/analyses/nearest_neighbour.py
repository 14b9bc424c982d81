"""The single-view nearest-neighbour classifier that measures how hard a store is.

Used for COIL-100's single-view accuracy (`daor.data.importers.coil100`) and for the per-angle
informativeness of any store (`daor.data.analyses.informativeness`).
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


def class_distances(
    train: np.ndarray, train_labels: np.ndarray, test: np.ndarray, num_classes: int,
    batch: int = 1024,
) -> np.ndarray:
    """(N_test, C): each `test` row's squared distance to its nearest `train` row of each class
    (inf for a class with no training rows). Its row-wise arg-min is the 1-NN label."""
    train = np.asarray(train).reshape(len(train), -1).astype(np.float64)
    test = np.asarray(test).reshape(len(test), -1).astype(np.float64)
    labels = np.asarray(train_labels)
    order = np.argsort(labels, kind="stable")
    train, labels = train[order], labels[order]
    present, starts = np.unique(labels, return_index=True)
    train_sq = (train**2).sum(axis=1)
    out = np.full((len(test), num_classes), np.inf)
    for start in range(0, len(test), batch):
        block = test[start : start + batch]
        dist = train_sq[None, :] - 2.0 * block @ train.T + (block**2).sum(axis=1)[:, None]
        out[start : start + batch, present] = np.minimum.reduceat(dist, starts, axis=1)
    return np.maximum(out, 0.0)
