"""Checkpoints that load without running code, written atomically.

`checkpoint.pt` holds the network's constructor arguments and weights, every random
generator's state, the results of the phases done and the state of the phase under way (its
optimiser, its step; daor/train/context.py), saved with torch.save and read back with
``torch.load(weights_only=True)``, which refuses anything but tensors and plain containers.
Only a resume reads it; a finished run's weights are `model.safetensors`
(daor/run/weights.py).
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import torch

from daor.common.atomic import atomic_path
from daor.common.errors import RunError
from daor.run.directory import CHECKPOINT_NAME

CHECKPOINT_FORMAT = "daor-checkpoint"
CHECKPOINT_VERSION = 2  # 2: the phases' results and the state of the phase under way


def save_checkpoint(run_dir: Path, payload: dict[str, Any]) -> Path:
    """Write `payload` (tensors, numbers, strings, lists, dicts) as the run's checkpoint."""
    payload = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, **payload}
    path = Path(run_dir) / CHECKPOINT_NAME
    buffer = io.BytesIO()  # written by Python, so a full disk is an OSError, not torch's
    torch.save(payload, buffer)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buffer.getbuffer())
    return path


def load_checkpoint(run_dir: Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a run's checkpoint; RunError if missing, damaged, or of another format version."""
    path = Path(run_dir) / CHECKPOINT_NAME
    if not Path(run_dir).is_dir():
        raise RunError(f"{run_dir}: no such run directory")
    if not path.exists():
        raise RunError(f"{run_dir}: holds no checkpoint ({CHECKPOINT_NAME})")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # torch raises many types for damaged or foreign files
        raise RunError(f"{path}: not a readable daor checkpoint ({type(err).__name__})") from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise RunError(f"{path}: not a daor checkpoint")
    if payload.get("version") != CHECKPOINT_VERSION:
        raise RunError(
            f"{path}: checkpoint format version {payload.get('version')!r}, "
            f"this daor reads version {CHECKPOINT_VERSION}"
        )
    return payload
