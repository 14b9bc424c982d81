"""The value phase: the belief layer and the action values, fitted on cached trunk outputs.

Readable top to bottom. With the trunk fixed, every training frame of the arm goes through
it once; then, each step switched by the config and seeded from it alone:

1. the belief temperature, on held-out beliefs (`daor/train/belief_fit.py`);
2. the Dirichlet α, on held-out beliefs of random episodes, in the form (`alpha_form`)
   whose held-out NLL of the fused label posterior is lowest: the Naive Bayes point, the
   paper's full α by eq. 9, or α shared over actions (`daor/train/alpha_choice.py`); or set
   to the Naive Bayes point (`alpha_fit` none). The full α is a candidate only where the
   held-out beliefs are enough for its parameters (`alpha_parameters_per_belief`);
3. `head_members` action heads from fresh weights, trained together by Q-learning
   (`daor/train/heads.py`); Q is their mean. They learn on the final trunk's beliefs of all
   training tracks, the validation tracks among them (`head_beliefs` in_fold), on the
   out-of-fold table (out_of_fold), or on the validation tracks alone (validation), whose
   beliefs read like a test track's; their other input, the features, is always the final
   trunk's, the one they are deployed on (a fold trunk's features are in a basis of their
   own).

Held-out beliefs are the validation tracks' where there are any, else the out-of-fold table
(`folds`, `daor/train/out_of_fold.py`). A step that needs them where the run has neither is
not run, and the run says so: in one line on stderr and in `summary.json` (``fitted``), which
records what each part of the model was fitted on. It follows either recipe's trunk; the
paper preset runs none of it.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from daor.common.vocabulary import DIRICHLET_ENCODING, FULL_FORM, SHARED_FORM
from daor.env.frame_index import positions
from daor.env.rotation import RotationEnv
from daor.model.network import DAORNetwork
from daor.run.config import ALGORITHM1, HELD_OUT, OUT_OF_FOLD, TrainConfig
from daor.run.frame_cache import frame_outputs
from daor.train.alpha_choice import NAIVE_BAYES, Candidate, choose_alpha, sample_episodes
from daor.train.belief_fit import calibrate_temperature
from daor.train.context import Context, OnStep
from daor.train.heads import train_heads
from daor.train.out_of_fold import read_out_of_fold, write_out_of_fold
from daor.train.random_state import (
    ALPHA_FIT_SEED_OFFSET,
    HEAD_EPISODES_SEED_OFFSET,
    HEAD_INIT_SEED_OFFSET,
    RandomState,
)

log = logging.getLogger(__name__)

NAIVE_BAYES_POINT = "the Naive Bayes point"
VALIDATION_PART = "validation tracks"  # the first part of `fitted`, where none are held out


def _skip(fitted: dict, part: str, why: str) -> None:
    fitted[part] = f"not fitted: {why}"


def fitted_line(fitted: dict[str, str]) -> str:
    """What the value phase fitted and did not, in one line: on stderr from `daor train`, and
    from any command where a part was not fitted."""
    def part(name: str, how: str) -> str:
        if how.startswith("not fitted") or name == VALIDATION_PART:
            return f"{name} {how}"
        if how == NAIVE_BAYES_POINT:
            return f"{name} set to {how}"
        return f"{name} fitted on {how}"

    return "daor: value phase: " + "; ".join(part(k, v) for k, v in fitted.items())


def check_trunk_learned(accuracy: float, num_classes: int, over_chance: float) -> bool:
    """Whether the trunk's accuracy on its own training frames is at least `over_chance`
    times chance; one warning line where it is not."""
    chance = 1.0 / num_classes
    if accuracy >= over_chance * chance:
        return True
    log.warning("daor: the trunk reads %.1f%% of its own training frames (chance %.1f%%): it "
                "has learned next to nothing, and so will the rest of the run; a longer "
                "learning-rate warm-up (--trunk-warmup; --set trunk_warmup=N for reproduce) or "
                "more trunk steps may help",
                100 * accuracy, 100 * chance)
    return False


def has_value_phase(config: TrainConfig) -> bool:
    """Whether anything is fitted after the trunk (the paper preset fits nothing, nor does a
    shared trunk's own run, `trunk_run_config`)."""
    fits_alpha = config.encoding == DIRICHLET_ENCODING and config.alpha_fit != "online"
    return config.calibrate or fits_alpha or config.head_iterations > 0


@dataclass
class ValuesResult:
    """What the value phase did: summary.json's keys from ``validation_tracks`` to
    ``fitted`` (daor/train/summary.py); a part not run is None, and left out there."""

    validation_tracks: list[int]
    in_fold_accuracy: float  # the final trunk's, on every training frame of the arm
    fitted: dict[str, str]  # what each part was fitted on, or why it was not
    out_of_fold_accuracy: float | None = None  # the out-of-fold table's, on the same frames
    calibration: dict | None = None
    alpha_fit: dict | None = None
    head: dict | None = None


class ValuePhase:
    """The value phase as the last step of either recipe (daor/train/run.py). It is not
    resumable within: a run interrupted here runs it again from the trunk's kept outputs.
    Where nothing is to be fitted (a trunk run others share), it only keeps the training
    frames' trunk outputs, for the runs that take the trunk."""

    name = "values"
    timed_as = "values"

    def run(self, ctx: Context) -> ValuesResult | None:
        config = ctx.config
        env = training_env(ctx)
        if not has_value_phase(config):
            if ctx.net.trunk is not None:
                frame_outputs(ctx.net, env, ctx.run_dir)
            return None
        out_of_fold = read_out_of_fold(ctx.run_dir) if config.folds else None
        alpha_steps = config.alpha_fit_steps if config.encoding == DIRICHLET_ENCODING else 0
        report = ctx.reporter(self.name, alpha_steps + config.head_iterations)
        result, oof_scores = fit_values(
            ctx.net, config, env, ctx.val_env, ctx.held_out, out_of_fold, ctx.run_dir,
            lambda done: report(done, {}),
            lambda done, metrics: report(alpha_steps + done, metrics), ctx.held_out_note)
        if oof_scores is not None:
            write_out_of_fold(ctx.run_dir, env.global_frame, oof_scores, config.folds)
        return result


def fit_values(net: DAORNetwork, config: TrainConfig, env: RotationEnv,
               val_env: RotationEnv | None, held_out: np.ndarray,
               out_of_fold: tuple[torch.Tensor, torch.Tensor] | None = None,
               run_dir: Path | None = None,
               on_alpha_step: Callable[[int], None] | None = None,
               on_head_step: OnStep | None = None, held_out_note: str = "",
               ) -> tuple[ValuesResult, torch.Tensor | None]:
    """Fit the temperature, α and the action heads of `net` after its trunk on `env` (every
    training track of the arm), of which `val_env` holds the validation tracks `held_out`;
    (what was done, the out-of-fold unscaled scores of `env`'s frames, where there are
    folds).

    The training frames' trunk outputs are read from, or added to, `run_dir`'s kept outputs
    (`daor/run/frame_cache.py`; the trunk phase has put the validation frames it scored
    there). `out_of_fold`: (store frames, their out-of-fold unscaled scores) of the training
    frames outside the validation tracks, where the run has fold trunks; the validation
    frames keep the final trunk's scores, as it never saw them. `held_out_note`: why the run
    holds out no validation tracks, where `validation_rule` gave them back (said first)."""
    fitted: dict[str, str] = {VALIDATION_PART: held_out_note} if held_out_note else {}
    val = None if val_env is None else positions(env.global_frame, val_env.global_frame)
    scores, features = frame_outputs(net, env, run_dir)
    result = ValuesResult([int(t) for t in held_out],
                          float((scores.argmax(-1) == env.frame_label).float().mean()), fitted)
    check_trunk_learned(result.in_fold_accuracy, net.num_classes, config.learned_over_chance)
    oof_scores = None
    if out_of_fold is not None:
        oof_scores = with_out_of_fold(scores, env, out_of_fold)
        result.out_of_fold_accuracy = float(
            (oof_scores.argmax(-1) == env.frame_label).float().mean())

    if val is not None:  # measured on the validation tracks; fitted where the config says
        result.calibration = calibrate_temperature(net, scores[val], val_env.frame_label,
                                                   fit=config.calibrate)
    elif oof_scores is not None:
        result.calibration = calibrate_temperature(net, oof_scores, env.frame_label,
                                                   fit=config.calibrate)
    if config.calibrate and val is not None:
        fitted["temperature"] = "validation tracks"
    elif config.calibrate and oof_scores is not None:
        fitted["temperature"] = "out-of-fold beliefs of the training tracks"
    elif config.calibrate:
        _skip(fitted, "temperature", "no validation tracks and no folds (kept at 1)")
    log_beliefs = net.log_beliefs(scores)
    oof_log_beliefs = None if oof_scores is None else net.log_beliefs(oof_scores)

    if config.encoding == DIRICHLET_ENCODING:
        result.alpha_fit = _fit_alpha(net, config, env, val_env, val, log_beliefs,
                                      oof_log_beliefs, fitted, on_alpha_step)

    result.head = fit_action_heads(net, config, env, val_env, val, log_beliefs,
                                   oof_log_beliefs, features, fitted, on_head_step)
    if fitted:  # a warning where a part was left unfitted; else for `daor train` alone
        skipped = any(how.startswith("not fitted") for how in fitted.values())
        log.log(logging.WARNING if skipped else logging.INFO, "%s", fitted_line(fitted))
    return result, oof_scores


def training_env(ctx: Context) -> RotationEnv:
    """Every training track of the run's arm: the trunk's own environment where no
    validation track is held out (no second copy of the frames), else a new one."""
    if ctx.val_env is None:
        return ctx.env
    c = ctx.config
    return RotationEnv(ctx.store, "train", c.arm, c.actions, c.no_revisit, ctx.device)


def with_out_of_fold(scores: torch.Tensor, env: RotationEnv,
                     out_of_fold: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
    """`scores` of `env`'s frames, with the out-of-fold table's (store frames, scores) in
    place of the final trunk's where the table has them."""
    merged = scores.clone()
    merged[positions(env.global_frame, out_of_fold[0])] = out_of_fold[1].to(scores.device)
    return merged


def fit_action_heads(net: DAORNetwork, config: TrainConfig, env: RotationEnv,
                     val_env: RotationEnv | None, val: torch.Tensor | None,
                     log_beliefs: torch.Tensor, oof_log_beliefs: torch.Tensor | None,
                     features: torch.Tensor, fitted: dict[str, str],
                     on_step: OnStep | None) -> dict | None:
    """The action heads on the beliefs `head_beliefs` names (of `env`'s frames, `val` the
    validation frames' positions among them), recorded in `fitted`; None where none are
    fitted."""
    if config.head_iterations == 0:
        return None
    if config.head_beliefs == HELD_OUT and val is None:
        _skip(fitted, "action heads", "head_beliefs validation, and no validation tracks")
        return None
    if config.head_beliefs == HELD_OUT:
        head_env, head_beliefs, head_features = val_env, log_beliefs[val], features[val]
        fitted["action heads"] = "validation tracks"
    elif config.head_beliefs == OUT_OF_FOLD:
        head_env, head_beliefs, head_features = env, oof_log_beliefs, features
        fitted["action heads"] = "out-of-fold beliefs of all training tracks"
    else:
        head_env, head_beliefs, head_features = env, log_beliefs, features
        fitted["action heads"] = "all training tracks (validation tracks among them)"
    return _fit_heads(net, config, head_env, head_beliefs, head_features, on_step)


def _fit_alpha(net: DAORNetwork, config: TrainConfig, env: RotationEnv,
               val_env: RotationEnv | None, val: torch.Tensor | None,
               log_beliefs: torch.Tensor, oof_log_beliefs: torch.Tensor | None,
               fitted: dict[str, str], on_step: Callable[[int], None] | None,
               ) -> dict | None:
    """α as `alpha_fit` and `alpha_form` say, on the validation tracks, else on the
    out-of-fold table (`daor/train/alpha_choice.py`); what was scored and chosen (None where
    α was not fitted)."""
    if config.alpha_fit == "none":
        net.fusion.reset_to_naive_bayes()
        fitted["alpha"] = NAIVE_BAYES_POINT
        return None
    if config.alpha_fit != "validation":
        fitted["alpha"] = "training tracks, online (Algorithm 1)"
        return None
    if val is not None:
        source, fit_env, fit_beliefs = "validation tracks", val_env, log_beliefs[val]
    elif oof_log_beliefs is not None:
        source, fit_env, fit_beliefs = ("out-of-fold beliefs of the training tracks", env,
                                        oof_log_beliefs)
    else:
        kept = ("what Algorithm 1 learned" if config.recipe == ALGORITHM1
                else "the Naive Bayes point")
        _skip(fitted, "alpha", f"no validation tracks and no folds (left at {kept})")
        return None
    candidates, refused = alpha_candidates(config, net.fusion.log_alpha.numel(),
                                           len(fit_beliefs))
    if not candidates:
        net.fusion.reset_to_naive_bayes()
        _skip(fitted, "alpha", f"{refused} (set to the Naive Bayes point)")
        return None
    generator = torch.Generator().manual_seed(config.seed + ALPHA_FIT_SEED_OFFSET)
    episodes = sample_episodes(fit_env, fit_beliefs, config.horizon, config.alpha_fit_episodes,
                               generator)
    chosen = choose_alpha(net.fusion, episodes, candidates, config.alpha_fit_steps,
                          config.alpha_fit_lr, on_step)
    if refused:
        chosen["refused"] = refused
    line = chosen_line(chosen)
    fitted["alpha"] = f"{source}: {line}" if line else source
    return chosen


def alpha_candidates(config: TrainConfig, parameters: int, held_out: int
                     ) -> tuple[list[Candidate], str]:
    """The candidates `alpha_form` asks for, and why the full α is not among them where it
    is not: fewer held-out beliefs than one per `alpha_parameters_per_belief` of its
    parameters."""
    per_belief = config.alpha_parameters_per_belief
    full_fits = not (held_out and parameters > per_belief * held_out)
    refused = "" if full_fits else (
        f"the full α refused: {held_out:,} held-out beliefs for {parameters:,} parameters, "
        f"fewer than one per {per_belief:g}")
    shared = [Candidate(SHARED_FORM, lam) for lam in config.alpha_penalties]
    full = [Candidate(FULL_FORM)] if full_fits else []
    if config.alpha_form == FULL_FORM:
        return full, refused
    if config.alpha_form == SHARED_FORM:
        return shared, ""
    return [Candidate(NAIVE_BAYES), *full, *shared], refused


def chosen_line(chosen: dict) -> str:
    """The chosen form and its held-out NLL against the others', in a few words."""
    name = Candidate(chosen["form"], chosen["penalty"]).name
    scores = chosen["held_out_nll"]
    if not scores:  # the one form asked for: named unless it is the paper's
        return "" if chosen["form"] == FULL_FORM else f"{name} form"
    others = ", ".join(f"{k} {v:.3f}" for k, v in scores.items() if k != name)
    return (f"{name} form, held-out NLL {scores[name]:.3f}"
            + (f" (against {others})" if others else ""))


def _fit_heads(net: DAORNetwork, config: TrainConfig, env: RotationEnv,
               log_beliefs: torch.Tensor, features: torch.Tensor,
               on_step: OnStep | None) -> dict:
    """`head_members` fresh action heads, trained together by Q-learning on `log_beliefs`
    and the final trunk's `features` of `env`'s frames."""
    k = config.head_members
    net.replace_head(k)
    seeds = [config.seed + HEAD_INIT_SEED_OFFSET + i for i in range(k)]
    if k == 1:
        net.head.reinitialise(seeds[0])
    else:
        net.head.reinitialise(seeds)
    rngs = [RandomState.from_seed(config.seed + HEAD_EPISODES_SEED_OFFSET + i,
                                  seed_global=False) for i in range(k)]
    began = time.perf_counter()
    head = train_heads(
        net, env, log_beliefs, features, iterations=config.head_iterations,
        batch_size=config.head_batch, horizon=config.horizon, gamma=config.gamma,
        lr=config.head_lr, rngs=rngs, epsilon=config.head_epsilon,
        epsilon_span=config.head_epsilon_span, shaping_scale=config.head_shaping,
        on_step=on_step,
    )
    head["seconds"] = time.perf_counter() - began
    return head
