"""Load a finished training run: its configuration and its network, ready for inference."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from daor.data.store import TrackStore, open_store
from daor.env.rotation import RotationEnv
from daor.errors import RunError
from daor.model.network import DAORNetwork
from daor.train.algorithm import build_network, read_config
from daor.train.checkpoint import load_weights
from daor.train.config import TrainConfig


@dataclass
class TrainedRun:
    """A run directory's config and its trained network (eval mode)."""

    path: Path
    config: TrainConfig
    net: DAORNetwork

    @classmethod
    def load(
        cls, run_dir: str | Path, store: TrackStore | None = None, device: str = "cpu"
    ) -> TrainedRun:
        run_dir = Path(run_dir)
        config = read_config(run_dir)
        weights = load_weights(run_dir)
        store = store if store is not None else open_store(config.data)
        env = RotationEnv(store, "train", config.arm, config.actions, device=device)
        net = build_network(config, env)
        try:
            net.load_state_dict(weights)
        except RuntimeError as err:
            raise RunError(f"{run_dir}: weights do not fit the network ({err})") from None
        return cls(run_dir, config, net.to(device).eval())


@torch.no_grad()
def per_frame_outputs(
    net: DAORNetwork, env: RotationEnv, batch: int = 512
) -> tuple[torch.Tensor, torch.Tensor]:
    """(log beliefs (N, C), features (N, F)) of every frame of `env`, computed once.

    The visual part depends only on the frame, so every policy and step can reuse these.
    """
    log_beliefs, _, features = net.perceive_frames(env.observations, batch)
    return log_beliefs, features
