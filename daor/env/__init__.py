"""The environment: rotating a held object and looking at it (batched, and as Gymnasium)."""

import gymnasium as gym

from daor.env.actions import PAPER_ACTIONS, action_label
from daor.env.rotation import RotationEnv, allowed_from_unseen
from daor.env.transitions import transition_table

ENV_ID = "daor/ActiveRecognition-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="daor.env.gym_env:ActiveRecognitionEnv")

__all__ = [
    "ENV_ID",
    "PAPER_ACTIONS",
    "RotationEnv",
    "action_label",
    "allowed_from_unseen",
    "transition_table",
]
