"""The project's vocabulary: arms, splits, encodings, model variants and policies, with the
names tables and figures give them, and the names of runs and table rows as data.

Torch-free and below every other module, so that the report, the CLI and the store can all
import it. Every other module takes these names from here.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

#: The gripper arms GERMS recorded with (and the simulator renders).
ARMS: tuple[str, ...] = ("left", "right")
#: The splits of a track store.
SPLITS: tuple[str, ...] = ("train", "test")
#: State encodings of the belief layer: Naive Bayes or the Dirichlet update (eq. 5-8).
NB_ENCODING, DIRICHLET_ENCODING = "nb", "dirichlet"
ENCODINGS: tuple[str, ...] = (NB_ENCODING, DIRICHLET_ENCODING)
#: What runs a trained network's decision step: torch, or its ONNX export in onnxruntime.
TORCH, ONNXRUNTIME = "torch", "onnxruntime"
BACKENDS: tuple[str, ...] = (TORCH, ONNXRUNTIME)
#: Forms of the Dirichlet α (daor/model/dirichlet.py): the paper's, one vector per object
#: and action, and one vector per object shared over actions.
FULL_FORM, SHARED_FORM = "full", "shared"
ALPHA_FORMS: tuple[str, ...] = (FULL_FORM, SHARED_FORM)


@dataclass(frozen=True)
class Variant:
    """A model of Table 3: a state encoding and a revisit rule."""

    name: str
    encoding: str
    no_revisit: bool


#: The paper's three models, in the order of its Table 3.
VARIANTS: dict[str, Variant] = {
    v.name: v
    for v in (
        Variant("NB", NB_ENCODING, False),
        Variant("DR", DIRICHLET_ENCODING, False),
        Variant("DN", DIRICHLET_ENCODING, True),
    )
}
VARIANT_NAMES: tuple[str, ...] = tuple(VARIANTS)


@dataclass(frozen=True)
class PolicyName:
    """A policy's key (file names, JSON, the CLI), its table label and its figure legend."""

    key: str
    label: str
    legend: str
    sees_label: bool = False  # an upper reference that looks at the true label
    acts_live: bool = True  # can act in the live simulator (needs no recorded look-ahead)


DAOR, RANDOM, SEQUENTIAL, INFOGAIN, ORACLE = "daor", "random", "sequential", "infogain", "oracle"
#: The program's name, and the ROS 2 node's (its topics are /daor/belief, /daor/label, ...).
PROGRAM = DAOR
BTS = "bts"
#: Every policy, in the order of the tables: Table 3's two first, then the extra baselines.
POLICIES: dict[str, PolicyName] = {
    p.key: p
    for p in (
        PolicyName(RANDOM, "Rnd", "Rnd"),
        PolicyName(DAOR, "DAOR", "DAOR"),
        PolicyName(SEQUENTIAL, "Seq", "Seq"),
        PolicyName(INFOGAIN, "InfoGain", "InfoGain"),
        PolicyName(BTS, "BTS", "BTS (tree search, distilled)"),
        PolicyName(ORACLE, "Oracle", "Oracle (sees the label)", sees_label=True, acts_live=False),
    )
}
POLICY_KEYS: tuple[str, ...] = tuple(POLICIES)
#: The order `daor evaluate --policy` lists them in: the learned policy first.
POLICY_CHOICES: tuple[str, ...] = (DAOR, *(k for k in POLICIES if k != DAOR))
LIVE_POLICIES: tuple[str, ...] = tuple(k for k in POLICY_CHOICES if POLICIES[k].acts_live)
REFERENCE_POLICIES: tuple[str, ...] = tuple(k for k, p in POLICIES.items() if p.sees_label)


def policy_key(text: str) -> str:
    """A policy's key from its key or its table label, in any case ('Rnd', 'random' →
    'random'); the text unchanged where it names none (argparse's choices then say so)."""
    by_name = {n.lower(): k for k, p in POLICIES.items() for n in (k, p.label)}
    return by_name.get(text.lower(), text)


def policy_label(key: str) -> str:
    """The table label of a policy key ('daor' → 'DAOR'); unknown keys as they are."""
    return POLICIES[key].label if key in POLICIES else key


@dataclass(frozen=True)
class RunName:
    """A run of the grid, named VARIANT-ARM-sSEED (e.g. DN-left-s0)."""

    variant: str
    arm: str
    seed: int

    _PATTERN = re.compile(r"^(?P<variant>[A-Za-z]+)-(?P<arm>[a-z]+)-s(?P<seed>\d+)$")

    def __str__(self) -> str:
        return f"{self.variant}-{self.arm}-s{self.seed}"

    @classmethod
    def parse(cls, text: str) -> RunName | None:
        """The name's parts, or None for a folder that is not named like a run."""
        m = cls._PATTERN.match(text)
        return None if m is None else cls(m["variant"], m["arm"], int(m["seed"]))


RUN_GLOB = "*-*-s*"  # the folders under runs/ that may be runs


@dataclass(frozen=True)
class RowName:
    """A row of the tables: a variant and a policy, shown as e.g. 'DN-DAOR'."""

    variant: str
    policy: str

    def __str__(self) -> str:
        return f"{self.variant}-{policy_label(self.policy)}"

    @property
    def sees_label(self) -> bool:
        return self.policy in REFERENCE_POLICIES

    def sort_key(self) -> tuple[bool, int, int]:
        """Table 3's policies first, then the baselines; within each, NB, DR, DN."""
        order = list(POLICIES)
        rank = order.index(self.policy) if self.policy in order else len(order)
        variant = VARIANT_NAMES.index(self.variant) if self.variant in VARIANTS else 9
        return rank >= 2, variant, rank


def variant_order(name: str) -> int:
    """Position of a variant in Table 3 (unknown ones last)."""
    return VARIANT_NAMES.index(name) if name in VARIANTS else len(VARIANT_NAMES)
