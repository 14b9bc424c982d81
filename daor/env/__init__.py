"""The environment: rotating a held object and looking at it (batched, and as Gymnasium).

The torch-based parts load on first use, so that the action set (`daor.env.actions`) can be
read without torch.
"""

from typing import Any

from daor import ENV_ID
from daor.env.actions import PAPER_ACTIONS, action_label
from daor.env.transitions import transition_table

__all__ = [
    "ENV_ID",
    "PAPER_ACTIONS",
    "RotationEnv",
    "action_label",
    "transition_table",
]


def __getattr__(name: str) -> Any:
    if name == "RotationEnv":
        from daor.env import rotation

        return getattr(rotation, name)
    raise AttributeError(f"module 'daor.env' has no attribute {name!r}")
