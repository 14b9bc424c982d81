"""The environment: rotating a held object and looking at it (batched, and as Gymnasium)."""

from daor import ENV_ID
from daor.env.actions import PAPER_ACTIONS, action_label
from daor.env.rotation import RotationEnv, allowed_from_unseen
from daor.env.transitions import transition_table

__all__ = [
    "ENV_ID",
    "PAPER_ACTIONS",
    "RotationEnv",
    "action_label",
    "allowed_from_unseen",
    "transition_table",
]
