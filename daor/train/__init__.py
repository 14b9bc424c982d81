"""Training: Algorithm 1, its configuration, checkpoints and metrics."""

from daor.train.algorithm import train
from daor.train.config import TrainConfig, preset

__all__ = ["TrainConfig", "preset", "train"]
