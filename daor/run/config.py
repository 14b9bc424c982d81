"""Training configuration: every hyperparameter, grouped by the phase that reads it, and the
`quick` and `paper` presets.

A run follows one of two recipes (`recipe`):

- ``algorithm1``: the paper's Algorithm 1, the network trained jointly by Q-learning and
  cross-entropy (`daor/train/algorithm.py`). Section 5.1 fixes 5 moves per interaction
  sequence, batches of 128, 4000 iterations, learning rate 0.1 halved after iterations 400,
  800, 1200 and 1500, and the ±1 correct-label reward; the `paper` preset is that protocol.
- ``two-phase``: the visual trunk trained by C_CL alone with model selection on held-out
  tracks (`daor/train/trunk_phase.py`), then the belief layer and the action values fitted
  on the trunk's cached outputs (`daor/train/value_phase.py`). The `quick` preset.

The value phase (temperature, α on held-out tracks, an ensemble of action heads) may follow
either recipe; the paper preset switches it off. Each field's ``group`` says which phase reads
it; setting a field of the recipe a run does not follow is refused. What the paper leaves
unsaid is listed, with reasons, in docs/paper-mapping.md.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from daor.common.checks import check_angles, check_device, check_number
from daor.common.errors import InputError
from daor.common.options import check_fields, from_values, option
from daor.common.vocabulary import ALPHA_FORMS, ARMS, DIRICHLET_ENCODING, ENCODINGS
from daor.data.store.tracks import TrackArrays
from daor.data.store.validation import validation_tracks
from daor.env.actions import PAPER_ACTIONS

ALGORITHM1, TWO_PHASE = "algorithm1", "two-phase"
RECIPES = (TWO_PHASE, ALGORITHM1)
PRESETS = ("quick", "paper")
#: Options under their old names → today's: read from older runs' config.json, and
#: accepted, with a deprecation notice, from `--set`.
RENAMED = {"moves": "horizon"}
OPTIMIZERS = ("sgd", "adam")
ALPHA_FITS = ("online", "validation", "none")
#: α's forms the validation fit chooses among (daor/train/alpha_choice.py): `auto` scores
#: the Naive Bayes point, the full α and the shared α at each penalty by held-out NLL
ALPHA_FORM_CHOICES = ("auto", *ALPHA_FORMS)
IN_FOLD, OUT_OF_FOLD = "in_fold", "out_of_fold"
BELIEF_SOURCES = (IN_FOLD, OUT_OF_FOLD)
HELD_OUT = "validation"
HEAD_BELIEF_SOURCES = (*BELIEF_SOURCES, HELD_OUT)
WHERE_ALPHA_FITS, ALWAYS = "where_alpha_fits", "always"
VALIDATION_RULES = (WHERE_ALPHA_FITS, ALWAYS)
#: What a config.json without `validation_rule` (a run of an older daor) held out by,
#: where it held out any tracks.
VALIDATION_RULE_BEFORE = ALWAYS

#: Field groups: what every run reads, each recipe's own, and the value phase.
RUN, ALGORITHM1_GROUP, TRUNK_GROUP, VALUES_GROUP, JOINT_GROUP = (
    "run", "algorithm1", "trunk", "values", "joint")
GROUP_TITLES = {
    RUN: "the run",
    ALGORITHM1_GROUP: "Algorithm 1 (recipe algorithm1, preset paper)",
    TRUNK_GROUP: "the trunk phase (recipe two-phase, preset quick)",
    VALUES_GROUP: "the value phase (either recipe)",
    JOINT_GROUP: "the joint phase (recipe two-phase, after the value phase)",
}
_RECIPE_GROUPS = {ALGORITHM1: (ALGORITHM1_GROUP,), TWO_PHASE: (TRUNK_GROUP, JOINT_GROUP)}


def scale_milestones(milestones: tuple[int, ...], length: int, new_length: int,
                     ) -> tuple[int, ...]:
    """`milestones` of a schedule of `length` steps at the same fractions of `new_length`
    (rounded, never before the first step)."""
    return tuple(max(1, round(m * new_length / length)) for m in milestones)


@dataclass
class TrainConfig:
    """One training run; the defaults are the `quick` preset. Field docs are the CLI's help."""

    data: str = option("", RUN, "track store (.h5)")
    out: str = option("", RUN, "run directory")
    recipe: str = option(TWO_PHASE, RUN, "two-phase (the quick preset) or algorithm1 (the "
                         "paper's joint training; the paper preset)", RECIPES)
    encoding: str = option(DIRICHLET_ENCODING, RUN, "state encoding: nb|dirichlet", ENCODINGS)
    no_revisit: bool = option(False, RUN, "take only actions to unseen frames")
    arm: str = option(ARMS[0], RUN, "arm whose tracks to train on", ARMS)
    seed: int = option(0, RUN, "fixes every random choice")
    device: str = option("cpu", RUN, "cpu|cuda")
    threads: int = option(0, RUN, "CPU threads (0: torch's default)", minimum=0)
    horizon: int = option(5, RUN, "actions per episode (interaction sequence)", minimum=1)
    gamma: float = option(0.9, RUN, "discount factor")
    actions: tuple[float, ...] = option(PAPER_ACTIONS, RUN,
                                        "the action set: the angle of each action, in "
                                        "radians (default: the paper's 10)")
    dropout: float = option(0.0, RUN, "dropout of ReLU1 and ReLU2 (the paper: 0.5)")
    augment: bool = option(True, RUN, "shift and relight training images")
    augment_shift: int = option(4, RUN, "with augment: the most pixels an image is shifted",
                                minimum=0)
    augment_gain: float = option(0.25, RUN, "with augment: the most a colour channel's gain "
                                 "departs from 1", minimum=0)
    augment_offset: float = option(0.08, RUN, "with augment: the most light added or taken, a "
                                   "fraction of full scale", minimum=0)
    grad_clip: float = option(10.0, RUN, "max gradient norm of the network (0: none)", minimum=0)
    validation_tracks: int = option(1, RUN, "tracks per object held out of training, for "
                                    "model selection and the value phase (where "
                                    "validation_rule lets them)", minimum=0)
    validation_rule: str = option(WHERE_ALPHA_FITS, RUN, "hold the validation tracks out "
                                  "always, or only where their frames could fit the paper's "
                                  "α (where_alpha_fits: a frame for every "
                                  "alpha_parameters_per_belief of its classes × actions × "
                                  "classes parameters; elsewhere the trunk trains on them)",
                                  VALIDATION_RULES)

    iterations: int = option(4000, ALGORITHM1_GROUP, "training iterations", minimum=1)
    batch_size: int = option(128, ALGORITHM1_GROUP, "episodes per iteration", minimum=1)
    optimizer: str = option("sgd", ALGORITHM1_GROUP, "sgd|adam", OPTIMIZERS)
    lr: float = option(0.1, ALGORITHM1_GROUP, "learning rate of the network")
    momentum: float = option(0.0, ALGORITHM1_GROUP, "SGD momentum", minimum=0)
    lr_milestones: tuple[int, ...] = option((400, 800, 1200, 1500), ALGORITHM1_GROUP,
                                            "iterations after which lr is multiplied")
    lr_decay: float = option(0.5, ALGORITHM1_GROUP, "lr factor at each milestone")
    alpha_lr: float = option(0.01, ALGORITHM1_GROUP, "learning rate of the Dirichlet α",
                             minimum=0)
    epsilon_start: float = option(0.9, ALGORITHM1_GROUP, "ε at the first iteration")
    epsilon_end: float = option(0.1, ALGORITHM1_GROUP, "ε at the last stage")
    epsilon_stages: int = option(9, ALGORITHM1_GROUP, "steps of the ε schedule", minimum=1)
    checkpoint_every: int = option(100, ALGORITHM1_GROUP, "iterations between checkpoints",
                                   minimum=1)

    trunk_epochs: int = option(0, TRUNK_GROUP, "passes over the training frames (0: "
                               "trunk_default_epochs, within the steps per class below)",
                               minimum=0)
    trunk_batch: int = option(16, TRUNK_GROUP, "images per step", minimum=1)
    trunk_lr: float = option(1e-3, TRUNK_GROUP, "Adam learning rate of the trunk")
    trunk_lr_milestones: tuple[int, ...] = option((2, 3), TRUNK_GROUP,
                                                  "epochs after which trunk_lr is halved (of 4; "
                                                  "at the same fractions of the phase where "
                                                  "trunk_epochs is 0)")
    trunk_lr_decay: float = option(0.5, TRUNK_GROUP, "trunk_lr factor at each milestone",
                                   minimum=0)
    trunk_weight_decay: float = option(0.0, TRUNK_GROUP, "decoupled weight decay of the "
                                       "trunk's Adam (AdamW; 0: plain Adam)", minimum=0)
    trunk_label_smoothing: float = option(0.0, TRUNK_GROUP, "label smoothing of the trunk's "
                                          "cross-entropy (0: none)", minimum=0)
    trunk_warmup: int = option(300, TRUNK_GROUP, "steps over which the trunk's learning rate "
                               "rises linearly to trunk_lr, at most a quarter of the phase (0: "
                               "none; keeps Adam's first steps from silencing every Conv3 unit, "
                               "docs/results.md)", minimum=0)
    trunk_default_epochs: int = option(4, TRUNK_GROUP, "with trunk_epochs 0: the phase's "
                                       "epochs, raised to give trunk_min_steps_per_class steps "
                                       "per class, or cut to trunk_max_steps_per_class",
                                       minimum=1)
    trunk_min_steps_per_class: int = option(12, TRUNK_GROUP, "with trunk_epochs 0: steps per "
                                            "class at least (a turntable's epochs are short: "
                                            "COIL-100 needs 1200 steps, docs/results.md)",
                                            minimum=0)
    trunk_max_steps_per_class: int = option(32, TRUNK_GROUP, "with trunk_epochs 0: steps per "
                                            "class at most, where trunk_default_epochs give "
                                            "more (a track's frames are near copies: the "
                                            "136-object store plateaus sooner, docs/results.md)",
                                            minimum=1)
    # Neighbouring frames of a track are near copies: half the frames halve the selection's
    # cost.
    validation_stride: int = option(2, TRUNK_GROUP, "every k-th validation frame is scored "
                                    "after each trunk epoch (model selection); the value "
                                    "phase takes these scores", minimum=1)
    checkpoint_seconds: float = option(30.0, TRUNK_GROUP, "seconds after which an epoch's end "
                                       "(of the trunk phase, of a fold trunk) is checkpointed; "
                                       "which epochs are changes no result", minimum=0)
    folds: int = option(0, TRUNK_GROUP, "fold trunks, each trained on all folds of the training "
                        "tracks but one and scoring that one, for out-of-fold beliefs (0: none)",
                        minimum=0)

    calibrate: bool = option(True, VALUES_GROUP, "fit a belief temperature on held-out beliefs "
                             "(the validation tracks, else the out-of-fold table)")
    alpha_fit: str = option("validation", VALUES_GROUP, "Dirichlet α from training beliefs as "
                            "they come in Algorithm 1 (online), refitted on held-out beliefs "
                            "(validation: the validation tracks, else the out-of-fold table), "
                            "or set to the Naive Bayes point (none)", ALPHA_FITS)
    alpha_form: str = option("full", VALUES_GROUP, "α's form in the validation fit: full "
                             "(the paper's, one vector per object and action, eq. 9), shared "
                             "(one per object, fitted to the fused label posterior), or auto "
                             "(whichever of these and the Naive Bayes point has the lowest "
                             "held-out NLL)", ALPHA_FORM_CHOICES)
    alpha_penalties: tuple[float, ...] = option((0.3, 3.0), VALUES_GROUP, "off-diagonal "
                                                "penalties λ the shared α is fitted with, "
                                                "one candidate each")
    alpha_fit_steps: int = option(300, VALUES_GROUP, "Adam steps of the validation fit of α",
                                  minimum=0)
    alpha_fit_lr: float = option(0.05, VALUES_GROUP, "Adam learning rate of the fit of α")
    alpha_fit_episodes: int = option(512, VALUES_GROUP, "random episodes whose beliefs α is "
                                     "fitted on", minimum=1)
    # A guard between measurements (docs/results.md): 1,355 beliefs for 4,000 parameters (2.9
    # each; the `small` store, 20 classes) where the fit helps DAOR; 20,517 for 184,960 (9.0;
    # the `paper` store, 136 classes) and 600 for 100,000 (167; COIL-100) where it breaks
    # the fusion.
    alpha_parameters_per_belief: float = option(5.0, RUN, "α is fitted only where "
                                                "there is a held-out belief for every this "
                                                "many of its parameters (else Naive Bayes)",
                                                minimum=0)
    # On COIL-100 with occluders, Adam's first steps at full learning rate left every Conv3
    # unit silent on every frame, and the run went on to fit heads on constant features
    # (docs/results.md). It is said, not hidden.
    learned_over_chance: float = option(2.0, VALUES_GROUP, "a trunk reading under this many "
                                        "times chance of its training frames is said (one "
                                        "line) to have learned next to nothing", minimum=0)
    head_iterations: int = option(150, VALUES_GROUP, "Q-learning iterations of the action "
                                  "heads on cached trunk outputs (0: none)", minimum=0)
    head_batch: int = option(256, VALUES_GROUP, "episodes per head iteration and member",
                             minimum=1)
    head_lr: float = option(1e-3, VALUES_GROUP, "Adam learning rate of the value phase")
    head_epsilon: tuple[float, ...] = option((0.5, 0.05), VALUES_GROUP, "START END: ε of the "
                                             "head iterations, from START at the first to END "
                                             "at the last")
    head_epsilon_span: float = option(0.8, VALUES_GROUP, "fraction of the head iterations "
                                      "over which ε falls from START to END", minimum=0)
    head_shaping: float = option(0.0, VALUES_GROUP, "scale κ of the potential-based shaping "
                                 "added to the heads' reward, Φ = κ log P(true label | state) "
                                 "(0: eq. 11's reward alone; the optimal policy is the same)",
                                 minimum=0)
    head_beliefs: str = option(IN_FOLD, VALUES_GROUP, "beliefs the action heads learn on: the "
                               "final trunk's on all training tracks (in_fold), the fold "
                               "trunks' (out_of_fold, needs folds), or the final trunk's on "
                               "the validation tracks alone, which it never trained on "
                               "(validation)", HEAD_BELIEF_SOURCES)
    head_members: int = option(5, VALUES_GROUP, "action heads trained together from fresh "
                               "weights; Q is their mean (1: the paper's one head)", minimum=1)

    joint_iterations: int = option(0, JOINT_GROUP, "iterations of the paper's objective "
                                   "(C_RL + C_CL) and C_CL of the fused label posterior, "
                                   "trained through the fusion into the trunk and the heads "
                                   "after the value phase (0: none; daor/train/joint_phase.py)",
                                   minimum=0)
    joint_batch: int = option(32, JOINT_GROUP, "episodes per joint iteration", minimum=1)
    joint_lr: float = option(1e-4, JOINT_GROUP, "Adam learning rate of the joint phase")
    joint_epsilon: float = option(0.1, JOINT_GROUP, "ε of the joint phase's episodes")
    joint_fused_weight: float = option(1.0, JOINT_GROUP, "weight of the fused label "
                                       "posterior's C_CL in the joint objective (0: Algorithm "
                                       "1's loss alone)", minimum=0)
    joint_refit_heads: bool = option(True, JOINT_GROUP, "fit the action heads again, as the "
                                     "value phase does, on the trunk the joint phase leaves")

    def validate(self) -> None:
        """Raise InputError for impossible values: choices and minimums from the fields'
        metadata, then the checks that involve several fields."""
        check_angles(self.actions, "actions")
        check_fields(self)
        check_device(self.device, available=False)  # whether it exists: where it is used
        for name in ("gamma", "lr", "trunk_lr", "head_lr", "alpha_lr", "momentum", "lr_decay",
                     "epsilon_start", "epsilon_end", "dropout", "grad_clip", "joint_lr",
                     "joint_epsilon", "joint_fused_weight"):
            check_number(getattr(self, name), name)
        checks = [
            (0.0 <= self.gamma <= 1.0, f"gamma must be in [0, 1], got {self.gamma}"),
            (self.lr > 0 and self.trunk_lr > 0 and self.head_lr > 0 and self.joint_lr > 0,
             "learning rates must be positive"),
            (0.0 <= self.epsilon_end <= self.epsilon_start <= 1.0,
             "need 0 <= epsilon_end <= epsilon_start <= 1"),
            (0.0 <= self.dropout < 1.0, f"dropout must be in [0, 1), got {self.dropout}"),
            (self.trunk_label_smoothing < 1.0,
             f"trunk_label_smoothing must be in [0, 1), got {self.trunk_label_smoothing}"),
            (self.recipe == ALGORITHM1 or self.alpha_fit != "online",
             "alpha_fit online needs recipe algorithm1: the two-phase recipe learns α in "
             "its value phase (validation) or leaves it at Naive Bayes (none)"),
            (self.folds != 1, "folds must be 0 (none) or at least 2"),
            (len(self.alpha_penalties) >= 1 and all(x >= 0 for x in self.alpha_penalties),
             f"alpha_penalties must be one or more numbers >= 0, got {self.alpha_penalties}"),
            (len(self.head_epsilon) == 2 and all(0.0 <= e <= 1.0 for e in self.head_epsilon),
             f"head_epsilon must be START END in [0, 1], got {self.head_epsilon}"),
            (0.0 <= self.joint_epsilon <= 1.0,
             f"joint_epsilon must be in [0, 1], got {self.joint_epsilon}"),
            (0.0 < self.head_epsilon_span <= 1.0,
             f"head_epsilon_span must be in (0, 1], got {self.head_epsilon_span}"),
            (self.folds == 0 or self.recipe == TWO_PHASE,
             "folds are trained by the trunk phase: they need recipe two-phase"),
            (self.head_beliefs == IN_FOLD or self.folds >= 2,
             "head_beliefs out_of_fold needs folds of at least 2"),
            (self.head_beliefs != HELD_OUT or self.validation_tracks >= 1,
             "head_beliefs validation needs validation_tracks of at least 1"),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(message)
        check_recipe_fields(self)

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True)

    def validation_split(self, arrays: TrackArrays) -> tuple[np.ndarray, str]:
        """The run's validation tracks (store track ids, sorted), and why none are held out
        where `validation_rule` gives them back to training: their frames could fit no
        α of the paper's form, so they would buy only a temperature, which moves no
        Naive Bayes decision, and the trunk reads more with them (docs/results.md)."""
        held = validation_tracks(arrays, self.arm, self.validation_tracks, self.seed)
        if self.validation_rule == ALWAYS or held.size == 0:
            return held, ""
        frames = int(np.isin(arrays.frame_track, held).sum())
        classes = len(arrays.class_names)
        parameters = classes * len(self.actions) * classes
        if parameters <= self.alpha_parameters_per_belief * frames:
            return held, ""
        return held[:0], (f"none held out: their {frames:,} frames could fit no α "
                          f"({parameters:,} parameters, a frame for every "
                          f"{self.alpha_parameters_per_belief:g} needed); the trunk trains "
                          "on them")

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TrainConfig:
        """From config.json's values; an older run's names (`RENAMED`) read as today's."""
        if values.get("joint_iterations") and "joint_refit_heads" not in values:
            values = {**values, "joint_refit_heads": False}  # as an older daor's joint phase
        if "validation_rule" not in values:  # a run of an older daor: held out as it did,
            holds_none = values.get("validation_tracks", 1) == 0  # and with none, no matter
            values = {**values, "validation_rule": (cls.validation_rule if holds_none
                                                    else VALIDATION_RULE_BEFORE)}
        return from_values(cls, {RENAMED.get(k, k): v for k, v in values.items()}, "training")

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> TrainConfig:
        """The named preset (`quick`, `paper`) with `overrides` applied (see `preset`)."""
        return preset(name, **overrides)


#: Fields that do not change the two-phase recipe's trunk (and its fold trunks): the run's
#: that it does not read, and the checkpoint cadence. Runs that differ only in these, and in
#: the value phase's, can share one trunk.
NOT_READ_BY_THE_TRUNK = ("out", "encoding", "no_revisit", "horizon", "gamma",
                         "checkpoint_seconds")


def trunk_options(config: TrainConfig) -> dict[str, Any]:
    """The options that fix a two-phase run's trunk: the run's (but those in
    NOT_READ_BY_THE_TRUNK) and the trunk phase's. The actions are among them: their number
    sizes the head, whose initialisation draws from the generator that dropout then uses."""
    keep = (RUN, TRUNK_GROUP)
    return {f.name: getattr(config, f.name) for f in dataclasses.fields(config)
            if f.metadata["group"] in keep and f.name not in NOT_READ_BY_THE_TRUNK}


def check_recipe_fields(config: TrainConfig) -> None:
    """InputError if a field of the other recipe's group is set (differs from its default):
    the run would silently ignore it."""
    other = {g for r, groups in _RECIPE_GROUPS.items() if r != config.recipe for g in groups}
    for f in dataclasses.fields(config):
        if f.metadata["group"] in other and getattr(config, f.name) != f.default:
            raise InputError(
                f"`{f.name}` belongs to {GROUP_TITLES[f.metadata['group']]}; this run follows "
                f"recipe {config.recipe}"
            )


def preset(name: str, **overrides: Any) -> TrainConfig:
    """The named preset with `overrides` applied.

    `paper`: Algorithm 1 with the protocol of Section 5.1 (SGD, lr 0.1, 4000 iterations of 128
    episodes, dropout 0.5), no value phase. `quick`: the two-phase recipe, TrainConfig's
    defaults: the trunk for 4 epochs of Adam on C_CL (more where they are short: at least
    12 steps per class; fewer where they are long: at most 32 steps per class; batches of
    16, lr 1e-3 warmed up over 300 steps and halved after half and three quarters of the
    phase, augmented, no dropout), the epoch with the best validation NLL (at its best
    temperature) kept; then the
    temperature and α on the validation tracks and 5 action heads trained together for 150
    iterations of 256 episodes each on the cached outputs of all training tracks.
    docs/paper-mapping.md says why each departs from the paper.
    """
    if name == "paper":
        base = TrainConfig(recipe=ALGORITHM1, dropout=0.5, validation_tracks=0, augment=False,
                           calibrate=False, alpha_fit="online", head_iterations=0,
                           head_members=1)
    elif name == "quick":
        base = TrainConfig()
    else:
        raise InputError(f"unknown preset {name!r} ({'|'.join(PRESETS)})")
    if "iterations" in overrides and "lr_milestones" not in overrides:
        n = int(overrides["iterations"])
        overrides["lr_milestones"] = scale_milestones(base.lr_milestones, base.iterations, n)
    try:
        return dataclasses.replace(base, **overrides)
    except TypeError as err:
        raise InputError(f"unknown training option ({err})") from None

