"""A run's weights: `model.safetensors`, and the network rebuilt from it.

The final weights are written as safetensors for other tools, with the metadata
``format=daor-weights, version=1`` and the network's constructor arguments (``network``,
JSON, as nanoGPT keeps ``model_args``); weights of another version are refused (weights
without the metadata, e.g. converted by another tool, are read). `load_network` rebuilds the
network from them: the one way every reader of a run (evaluation, the robot API, BTS, the
ROS node) gets it.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import save

from daor.common.atomic import atomic_path
from daor.common.errors import RunError
from daor.model.network import DAORNetwork
from daor.run.directory import NETWORK_METADATA, WEIGHTS_NAME, network_args

WEIGHTS_FORMAT = "daor-weights"
WEIGHTS_VERSION = "1"  # safetensors metadata are strings


def write_safetensors(path: Path, tensors: dict[str, torch.Tensor],
                      metadata: dict[str, str]) -> Path:
    """Write CPU-contiguous `tensors` and string `metadata` as safetensors, atomically."""
    data = save({k: v.detach().cpu().contiguous() for k, v in tensors.items()},
                metadata=metadata)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return path


def read_safetensors(path: Path) -> tuple[dict[str, str], dict[str, torch.Tensor]]:
    """(metadata, tensors) of a safetensors file, on CPU; whatever safetensors raises for a
    damaged file propagates, for the caller to name."""
    with safe_open(str(path), framework="pt", device="cpu") as f:
        meta = f.metadata() or {}
        tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 (not a dict)
    return meta, tensors


def save_weights(run_dir: Path, net: DAORNetwork) -> Path:
    """Write the network's weights and constructor arguments as safetensors, atomically."""
    metadata = {"format": WEIGHTS_FORMAT, "version": WEIGHTS_VERSION,
                NETWORK_METADATA: json.dumps(net.constructor_args, sort_keys=True)}
    return write_safetensors(Path(run_dir) / WEIGHTS_NAME, net.state_dict(), metadata)


def load_weights(run_dir: Path) -> dict[str, torch.Tensor]:
    """Read `model.safetensors` of a run; RunError if missing, damaged or of another version."""
    path = Path(run_dir) / WEIGHTS_NAME
    if not path.exists():
        raise RunError(f"{run_dir}: holds no trained weights ({WEIGHTS_NAME}); is it finished?")
    try:
        meta, weights = read_safetensors(path)
    except Exception as err:
        raise RunError(f"{path}: unreadable weights ({type(err).__name__})") from None
    if "format" in meta and meta.get("format") != WEIGHTS_FORMAT:
        raise RunError(f"{path}: weights of format {meta.get('format')!r}, not {WEIGHTS_FORMAT!r}")
    if "format" in meta and meta.get("version") != WEIGHTS_VERSION:
        raise RunError(
            f"{path}: weights format version {meta.get('version')!r}, "
            f"this daor reads version {WEIGHTS_VERSION!r}"
        )
    return weights


def load_network(run_dir: str | Path, device: str | torch.device = "cpu") -> DAORNetwork:
    """The run's trained network, rebuilt from its saved arguments, in eval mode."""
    run_dir = Path(run_dir)
    weights = load_weights(run_dir)
    try:
        net = DAORNetwork(**network_args(run_dir))
        net.load_state_dict(weights)
    except (TypeError, ValueError, RuntimeError) as err:
        raise RunError(f"{run_dir}: weights do not fit the network ({err})") from None
    return net.to(device).eval()
