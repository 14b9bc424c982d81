"""Load a finished training run: its configuration and its network, ready for inference."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from daor.data.store import TrackStore, open_store
from daor.env.rotation import RotationEnv
from daor.errors import InputError
from daor.model.network import FORWARD_BATCH, DAORNetwork
from daor.train.checkpoint import load_network
from daor.train.config import TrainConfig
from daor.train.run_dir import read_config, read_summary


@dataclass
class TrainedRun:
    """A run directory's config and its trained network (eval mode)."""

    path: Path
    config: TrainConfig
    net: DAORNetwork

    @classmethod
    def load(
        cls, run_dir: str | Path, store: TrackStore | None = None, device: str = "cpu",
        data: str | Path | None = None,
    ) -> TrainedRun:
        """The run; `data` points it at its store where that has moved (checked to hold
        the run's classes and image shape)."""
        run_dir = Path(run_dir)
        config = read_config(run_dir)
        net = load_network(run_dir, device)
        if data is not None:
            config.data = str(Path(data).resolve())
            check_store_fits(run_dir, store if store is not None else open_store(config.data))
        return cls(run_dir, config, net)


def check_store_fits(run_dir: Path, store: TrackStore) -> None:
    """InputError unless `store` has the classes and the image shape the run trained on."""
    summary = read_summary(run_dir)
    if list(store.class_names) != list(summary["classes"]):
        raise InputError(f"{store.path}: its classes are not the run's ({run_dir})")
    a = store.arrays
    shape = list((a.images if store.is_image_store else a.beliefs).shape[1:])
    if shape != list(summary["image_shape"]):
        raise InputError(f"{store.path}: observations of shape {shape}, the run trained on "
                         f"{summary['image_shape']} ({run_dir})")


@torch.no_grad()
def per_frame_outputs(
    net: DAORNetwork, env: RotationEnv, batch: int = FORWARD_BATCH
) -> tuple[torch.Tensor, torch.Tensor]:
    """(log beliefs (N, C), features (N, F)) of every frame of `env`, computed once.

    The visual part depends only on the frame, so every policy and step can reuse these.
    """
    log_beliefs, _, features = net.perceive_frames(env.observations, batch)
    return log_beliefs, features
