"""Shared fixtures: every test makes the data it needs."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from daor.data.sim.toy import make_toy
from daor.data.store.tracks import TrackStore, write_store

REPO = Path(__file__).resolve().parents[1]

# ROS 2 tests (and the nodes they start, which inherit this) talk over the loopback only.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


@pytest.fixture(scope="session")
def toy_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A toy store on disk (4 objects, both arms and splits, 24 frames per track)."""
    return write_store(tmp_path_factory.mktemp("toy") / "toy.h5", make_toy(seed=0))


@pytest.fixture()
def toy_store(toy_path: Path) -> TrackStore:
    with TrackStore(toy_path, in_memory=True) as store:
        yield store
