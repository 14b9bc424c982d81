"""Training: the two recipes and their phases (Algorithm 1; the trunk phase, the fold trunks
and the value phase), their configuration and schedules, checkpoints, metrics, summaries and
run directories. `train` (daor/train/run.py) runs a recipe.

`train` is imported on first use, so that reading a run's config (`daor.run.directory`)
does not import torch.
"""

from typing import Any

from daor.run.config import TrainConfig, preset

__all__ = ["TrainConfig", "preset", "train"]


def __getattr__(name: str) -> Any:
    if name == "train":
        from daor.train.run import train

        return train
    raise AttributeError(f"module 'daor.train' has no attribute {name!r}")
