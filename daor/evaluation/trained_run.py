"""Load a finished training run: its configuration and its network, ready for inference."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from daor.common.checks import check_device
from daor.data.store.tracks import TrackStore, open_store
from daor.env.rotation import RotationEnv
from daor.model.network import FORWARD_BATCH, DAORNetwork
from daor.run.config import TrainConfig
from daor.run.directory import check_store_fits, read_config
from daor.run.frame_cache import frame_beliefs
from daor.run.weights import load_network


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
        """The run, and its store checked to be the one it was trained on (its
        fingerprint); `data` points it at its store where that has moved."""
        run_dir = Path(run_dir)
        config = read_config(run_dir)
        if data is not None:
            config.data = str(Path(data).resolve())
        net = load_network(run_dir, check_device(device))
        if store is not None:
            check_store_fits(run_dir, store)
        else:
            with open_store(config.data) as opened:
                check_store_fits(run_dir, opened)
        return cls(run_dir, config, net)

    def no_revisit(self, requested: bool | None = None) -> bool:
        """The no-revisit rule an evaluation plays by: the run's own (`config.no_revisit`)
        unless `requested` says otherwise, so that a run is scored as it was trained."""
        return self.config.no_revisit if requested is None else requested


@torch.no_grad()
def per_frame_outputs(
    net: DAORNetwork, env: RotationEnv, run_dir: str | Path | None = None,
    batch: int = FORWARD_BATCH,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(log beliefs (N, C), features (N, F)) of every frame of `env`, each through the trunk
    once: read from `run_dir`'s kept outputs where they are there, else computed (and kept).

    The visual part depends only on the frame, so every policy and step can reuse these.
    """
    return frame_beliefs(net, env, run_dir, batch)
