"""The network: visual trunk, belief layers (Naive Bayes, Dirichlet) and action head."""

from daor.model.action_head import ActionHead
from daor.model.dirichlet import DirichletFusion, dirichlet_log_pdf, floored_log
from daor.model.naive_bayes import NaiveBayesFusion
from daor.model.network import ENCODINGS, DAORNetwork, Step
from daor.model.trunk import VisualTrunk, preprocess

__all__ = [
    "ENCODINGS",
    "ActionHead",
    "DAORNetwork",
    "DirichletFusion",
    "NaiveBayesFusion",
    "Step",
    "VisualTrunk",
    "dirichlet_log_pdf",
    "floored_log",
    "preprocess",
]
