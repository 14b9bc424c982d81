"""Policies: DAOR (greedy on learned values), random, sequential, information gain, oracle."""

from daor.env.allowed import best_allowed
from daor.policies.base import LookAhead, Policy, Situation
from daor.policies.infogain import InfoGainPolicy
from daor.policies.simple import GreedyPolicy, OracleLookahead, RandomPolicy, SequentialPolicy

__all__ = [
    "GreedyPolicy",
    "InfoGainPolicy",
    "LookAhead",
    "OracleLookahead",
    "Policy",
    "RandomPolicy",
    "SequentialPolicy",
    "Situation",
    "best_allowed",
]
