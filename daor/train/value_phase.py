"""The value phase: the belief layer and the action values, fitted on cached trunk outputs.

Readable top to bottom. With the trunk fixed, every training frame of the arm goes through
it once; then, each step switched by the config and seeded from it alone:

1. the belief temperature, on the validation tracks (`daor/train/calibrate.py`);
2. the Dirichlet α (eq. 9), on beliefs of random episodes on the validation tracks, from the
   Naive Bayes point (`alpha_fit` validation), or set to that point (`alpha_fit` none);
3. `head_members` action heads from fresh weights, trained together by Q-learning on all
   training tracks, the validation tracks among them (`daor/train/cached_q.py`); Q is their
   mean.

A step that needs validation tracks where the data leave none is not run, and the run says
so: in one line on stderr and in `summary.json` (``fitted``), which records what each part of
the model was fitted on. It follows either recipe's trunk; the paper preset runs none of it.
"""

from __future__ import annotations

import logging
import time

import numpy as np
import torch

from daor.data.store import TrackStore
from daor.env.rotation import RotationEnv
from daor.model.dirichlet import init_alpha
from daor.model.network import DAORNetwork
from daor.train.cached_q import train_heads
from daor.train.calibrate import calibrate_temperature, fit_alpha
from daor.train.config import ALGORITHM1, TrainConfig
from daor.train.random_state import (
    ALPHA_FIT_SEED_OFFSET,
    HEAD_EPISODES_SEED_OFFSET,
    HEAD_INIT_SEED_OFFSET,
    RandomState,
)
from daor.train.trunk_phase import VALIDATION_STRIDE
from daor.vocabulary import DIRICHLET_ENCODING

log = logging.getLogger(__name__)


def local_frames(env: RotationEnv, of: RotationEnv) -> torch.Tensor:
    """Indices into `env`'s frames of the frames of `of` (a subset of `env`'s tracks)."""
    inverse = torch.full((int(env.global_frame.max()) + 1,), -1, dtype=torch.long,
                         device=env.device)
    inverse[env.global_frame] = torch.arange(env.num_frames, device=env.device)
    return inverse[of.global_frame]


def _skip(fitted: dict, part: str, why: str) -> None:
    fitted[part] = f"not fitted: {why}"
    log.warning("daor: %s %s", part, fitted[part])


def frame_outputs(net: DAORNetwork, env: RotationEnv, known: torch.Tensor | None,
                  known_outputs: tuple[torch.Tensor, torch.Tensor] | None,
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """(unscaled scores, features) of every frame of `env`; the frames `known` (indices)
    take `known_outputs` (the trunk phase's of the kept epoch), the others go through the
    trunk."""
    if known is None or known_outputs is None:
        _, scores, features = net.perceive_frames(env.observations)
        return scores, features
    rest = torch.ones(env.num_frames, dtype=torch.bool, device=env.device)
    rest[known] = False
    _, rest_scores, rest_features = net.perceive_frames(env.observations[rest])
    scores = rest_scores.new_empty(env.num_frames, rest_scores.shape[1])
    features = rest_features.new_empty(env.num_frames, rest_features.shape[1])
    scores[rest], features[rest] = rest_scores, rest_features
    scores[known], features[known] = known_outputs
    return scores, features


def fit_values(net: DAORNetwork, config: TrainConfig, store: TrackStore,
               held_out: np.ndarray, device: torch.device,
               validation_outputs: tuple[torch.Tensor, torch.Tensor] | None = None) -> dict:
    """Fit the temperature, α and the action heads of `net` after its trunk; what was done.

    `validation_outputs`: the trunk's unscaled scores and features of every
    `VALIDATION_STRIDE`-th validation frame, where the trunk phase has them (they are not
    computed again)."""
    out: dict = {"validation_tracks": [int(t) for t in held_out]}
    fitted: dict[str, str] = {}
    env = RotationEnv(store, "train", config.arm, config.actions, config.no_revisit, device)
    val_env = val = None
    if len(held_out):
        val_env = RotationEnv(store, "train", config.arm, config.actions, config.no_revisit,
                              device, only_tracks=held_out)
        val = local_frames(env, val_env)
    known = None if val is None else val[::VALIDATION_STRIDE]
    scores, features = frame_outputs(net, env, known, validation_outputs)
    if val is not None:  # measured on the validation tracks; fitted where the config says
        out["calibration"] = calibrate_temperature(net, scores[val], val_env.frame_label,
                                                   fit=config.calibrate)
    if config.calibrate and val is not None:
        fitted["temperature"] = "validation tracks"
    elif config.calibrate:
        _skip(fitted, "temperature", "no validation tracks (kept at 1)")
    log_beliefs = net.log_beliefs(scores)

    if config.encoding == DIRICHLET_ENCODING:
        if config.alpha_fit == "none":
            with torch.no_grad():  # Dirichlet fusion of the beliefs is then Naive Bayes
                net.fusion.log_alpha.copy_(init_alpha(net.num_classes, net.num_actions).log())
            fitted["alpha"] = "the Naive Bayes point"
        elif config.alpha_fit == "validation" and val is not None:
            generator = torch.Generator().manual_seed(config.seed + ALPHA_FIT_SEED_OFFSET)
            out["alpha_fit"] = fit_alpha(net, val_env, log_beliefs[val], config.moves,
                                         config.alpha_fit_steps, generator)
            fitted["alpha"] = "validation tracks"
        elif config.alpha_fit == "validation":
            kept = "what Algorithm 1 learned" if config.recipe == ALGORITHM1 else \
                "the Naive Bayes point"
            _skip(fitted, "alpha", f"no validation tracks (left at {kept})")
        else:
            fitted["alpha"] = "training tracks, online (Algorithm 1)"

    if config.head_iterations > 0:
        k = config.head_members
        net.replace_head(k)
        seeds = [config.seed + HEAD_INIT_SEED_OFFSET + i for i in range(k)]
        if k == 1:
            net.head.reinitialise(seeds[0])
        else:
            net.head.reinitialise(seeds)
        rngs = [RandomState.from_seed(config.seed + HEAD_EPISODES_SEED_OFFSET + i,
                                      seed_global=False) for i in range(k)]
        head_began = time.perf_counter()
        out["head"] = train_heads(
            net, env, log_beliefs, features, iterations=config.head_iterations,
            batch_size=config.head_batch, moves=config.moves, gamma=config.gamma,
            lr=config.head_lr, rngs=rngs,
        )
        out["head"]["seconds"] = time.perf_counter() - head_began
        fitted["action heads"] = "all training tracks (validation tracks among them)"
    out["fitted"] = fitted
    return out
