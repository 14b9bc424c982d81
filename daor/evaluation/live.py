"""Closed-loop evaluation: a trained run acts in the live simulator (`daor evaluate --live`).

The run's store must come from `daor data sim`: its recorded configuration rebuilds the same
objects, and each episode draws a new grasp, scene and start angle of one of them on the
run's arm. Every policy plays the same episodes (the same seeds), so their differences are
paired. The joint range is the one the run's tracks were recorded over, so that the only
difference from the recorded evaluation is that views are rendered at the exact angle
instead of the nearest recorded frame. Policies that need recorded frames to look ahead
(the oracle) are not offered.

Rendering is one episode at a time (a scene per episode), so the loop here runs over
episodes; the network sees one image per step.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np
import torch

from daor.common.errors import InputError
from daor.common.vocabulary import INFOGAIN, LIVE_POLICIES
from daor.data.sim.config import SimConfig
from daor.data.store.tracks import open_store
from daor.env.live import LiveRotationEnv
from daor.env.rotation import RotationEnv
from daor.evaluation.policy_factory import ready_policy
from daor.evaluation.trained_run import TrainedRun, per_frame_outputs
from daor.policies.base import Policy, Situation
from daor.policies.infogain import InfoGainPolicy, angle_bins, confusion_by_view

ANGLE_GRID = 1e-3  # radians: live angles as "frames" for the policies that compare frames
INFOGAIN_BINS = 12


#: Episode e of a live evaluation with seed s renders the scene seeded s·stride + e: no two
#: (seed, episode) pairs share a scene for fewer than a million episodes.
EPISODE_SEED_STRIDE = 1_000_003


def sim_config_of(store_path: str) -> SimConfig:
    """The simulator configuration a store was generated with; InputError for other stores."""
    source = open_store(store_path).arrays.source
    if source.get("generator") != "daor.data.sim.simulate" or "config" not in source:
        raise InputError(f"{store_path}: not a simulator store (daor data sim); "
                         "live evaluation renders the simulator's objects")
    names = {f.name for f in dataclasses.fields(SimConfig)}
    values = {k: (tuple(v) if isinstance(v, list) else v)
              for k, v in source["config"].items() if k in names}
    return SimConfig(**values)


def recorded_joint_range(store_path: str, arm: str) -> tuple[float, float]:
    """(low, high) joint angle over the recorded frames of `arm` (every split), radians: the
    range a live episode of a run is held to, so that only the rendering differs."""
    a = open_store(store_path).arrays
    angles = a.frame_angle[a.track_arm[a.frame_track] == arm]
    return float(angles.min()), float(angles.max())


def _make_policy(name: str, run: TrainedRun, low: float, high: float) -> Policy:
    """The named policy; infogain's observation model is the recorded training frames'."""
    ready = ready_policy(name, run)
    if ready is not None:
        return ready
    if name == INFOGAIN:
        train_env = RotationEnv(run.config.data, "train", run.config.arm, run.config.actions)
        beliefs, _ = per_frame_outputs(run.net, train_env, run.path)
        conf = confusion_by_view(
            beliefs.argmax(-1), train_env.frame_label,
            angle_bins(train_env.frame_angle, low, high, INFOGAIN_BINS), run.net.num_classes,
            INFOGAIN_BINS,
        )
        grid = torch.arange(low, high + ANGLE_GRID, ANGLE_GRID)
        return InfoGainPolicy(conf, angle_bins(grid, low, high, INFOGAIN_BINS))
    raise InputError(f"policy {name!r} cannot act live; choose from {list(LIVE_POLICIES)}")


def _grid_id(angle: float, low: float) -> int:
    return round((angle - low) / ANGLE_GRID)


@torch.no_grad()
def play_episode(run: TrainedRun, env: LiveRotationEnv, policy: Policy, seed: int,
                 horizon: int, generator: torch.Generator) -> tuple[list[bool], list[float]]:
    """One closed-loop episode: (label right after 0..horizon actions, joint angles visited)."""
    net, low = run.net, env.joint_range[0]
    obs, info = env.reset(seed=seed)
    label = torch.tensor([info["label"]])
    log_belief, logits, features = net.perceive(torch.from_numpy(obs)[None])
    out = net.step_from_belief(log_belief, logits, features, net.initial_state(1), None)
    right = [bool(out.label_log_posterior.argmax(-1) == label)]
    for t in range(horizon):
        cand = torch.tensor([[_grid_id(env.target(a), low) for a in env.actions]])
        allowed = torch.from_numpy(info["action_mask"].astype(bool))[None]
        situation = Situation(t=t, q=out.q, allowed=allowed,
                              label_log_posterior=out.label_log_posterior,
                              current=torch.tensor([_grid_id(env.angle, low)]), candidates=cand,
                              labels=label, generator=generator)
        action = policy.act(situation)
        obs, _, _, _, info = env.step(int(action))
        log_belief, logits, features = net.perceive(torch.from_numpy(obs)[None])
        out = net.step_from_belief(log_belief, logits, features, out.state, action)
        right.append(bool(out.label_log_posterior.argmax(-1) == label))
    return right, env.seen_angles


def evaluate_live(run: TrainedRun, policies: list[str], episodes: int, horizon: int = 5,
                  no_revisit: bool | None = None, seed: int = 0) -> list[dict[str, Any]]:
    """Accuracy against actions in closed loop, one result per policy (JSON-ready);
    `no_revisit` None plays by the run's own rule (`TrainedRun.no_revisit`)."""
    no_revisit = run.no_revisit(no_revisit)
    if episodes < 1:
        raise InputError(f"episodes must be at least 1, got {episodes}")
    sim = sim_config_of(run.config.data)
    low, high = recorded_joint_range(run.config.data, run.config.arm)
    env = LiveRotationEnv(sim=sim, arm=run.config.arm, horizon=max(horizon, 1),
                          no_revisit=no_revisit, actions=run.config.actions,
                          joint_range=(low, high))
    if env.class_names != open_store(run.config.data).class_names:
        raise InputError(f"{run.config.data}: its classes are not those its simulator "
                         "configuration makes")
    run.net.eval()
    results = []
    try:
        for name in policies:
            policy = _make_policy(name, run, low, high)
            generator = torch.Generator().manual_seed(seed)
            began = time.perf_counter()
            right = np.array([
                play_episode(run, env, policy, seed * EPISODE_SEED_STRIDE + e, horizon,
                             generator)[0]
                for e in range(episodes)
            ])
            results.append({
                "policy": name, "no_revisit": no_revisit,
                "trained_no_revisit": run.config.no_revisit, "horizon": horizon, "split": "live",
                "episodes": episodes, "accuracy": right.mean(0).tolist(), "seed": seed,
                "joint_range": [low, high], "seconds": time.perf_counter() - began,
            })
    finally:
        env.close()
    return results
