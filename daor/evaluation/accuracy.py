"""Test accuracy against the number of actions (the paper's Figures 3-4 and Table 3).

Episodes start at every frame of the split and arm (or at a seeded sample), the first view
is fused, and then each policy takes `horizon` actions; after each, the label is read from
the state. Accuracy[t] is the fraction of episodes whose label is right after t actions
(t = 0: the single first view).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import torch

from daor.common.vocabulary import BTS, INFOGAIN, POLICY_CHOICES
from daor.env.rotation import RotationEnv
from daor.evaluation.policy_factory import make_policy, ready_policy
from daor.evaluation.trained_run import TrainedRun, per_frame_outputs
from daor.model.calibration import expected_calibration_error
from daor.model.network import DAORNetwork
from daor.policies.base import LookAhead, Policy, Situation

#: The policies a trained run can play as it is (bts needs `daor plan` first).
POLICIES = tuple(p for p in POLICY_CHOICES if p != BTS)
SAMPLE_EPISODES = 8


@dataclass
class EpisodeRecord:
    """What happened in a batch of episodes: for reports and policy visualisations."""

    start: torch.Tensor  # (B,) local start frames
    actions: torch.Tensor  # (B, horizon)
    frames: torch.Tensor  # (B, horizon + 1) local frames visited
    predicted: torch.Tensor  # (B, horizon + 1) label read after each step
    true_posterior: torch.Tensor  # (B, horizon + 1) posterior of the true label
    labels: torch.Tensor  # (B,)


@dataclass
class Evaluation:
    policy: str
    no_revisit: bool
    horizon: int
    split: str
    accuracy: list[float]
    episodes: int
    record: EpisodeRecord = field(repr=False)
    ece: float = float("nan")  # expected calibration error of the split's single-frame beliefs
    seconds: float = 0.0  # wall time of this policy's episodes (not written to its JSON)
    trained_no_revisit: bool | None = None  # the run's own rule, where it is known

    def to_json(
        self, env: RotationEnv, num_actions: int, samples: int = SAMPLE_EPISODES
    ) -> dict[str, Any]:
        """Accuracy per step, action statistics, and a few sample episodes."""
        r = self.record
        h = num_actions
        counts = (
            torch.stack([torch.bincount(r.actions[:, t], minlength=h) for t in range(self.horizon)])
            if self.horizon
            else torch.zeros(0, h)
        )
        transitions = [
            torch.bincount(r.actions[:, t] * h + r.actions[:, t + 1], minlength=h * h)
            .view(h, h)
            .tolist()
            for t in range(self.horizon - 1)
        ]
        pick = torch.linspace(0, r.start.shape[0] - 1, min(samples, r.start.shape[0])).long()
        sample = [
            {
                "frames": env.global_frame[r.frames[i]].tolist(),
                "angles": env.frame_angle[r.frames[i]].tolist(),
                "actions": r.actions[i].tolist(),
                "label": int(r.labels[i]),
                "predicted": r.predicted[i].tolist(),
                "true_posterior": r.true_posterior[i].tolist(),
            }
            for i in pick.tolist()
        ]
        return {
            "policy": self.policy,
            "no_revisit": self.no_revisit,
            "trained_no_revisit": self.trained_no_revisit,
            "horizon": self.horizon,
            "split": self.split,
            "episodes": self.episodes,
            "accuracy": self.accuracy,
            "ece": self.ece,
            "action_counts": counts.tolist(),
            "transitions": transitions,
            "actions": list(env.actions),
            "class_names": env.class_names,
            "samples": sample,
        }


def look_ahead(
    net: DAORNetwork, log_beliefs: torch.Tensor, candidates: torch.Tensor, state: torch.Tensor,
) -> torch.Tensor:
    """(B, H, C) the label log posterior after each action from `state`, the frame each
    action leads to read from the per-frame beliefs. The fusion alone: the action values of
    the states looked at are not needed, and the heads cost more than the fusion."""
    b, h = candidates.shape
    fusion = net.fusion
    return torch.stack([
        fusion.label_log_posterior(fusion.update(
            state, log_beliefs[candidates[:, a]], torch.full((b,), a, device=candidates.device)))
        for a in range(h)
    ], dim=1)


@torch.no_grad()
def run_episodes(
    net: DAORNetwork,
    env: RotationEnv,
    policy: Policy,
    log_beliefs: torch.Tensor,
    features: torch.Tensor,
    start: torch.Tensor,
    horizon: int,
    generator: torch.Generator,
) -> EpisodeRecord:
    """Play episodes from `start` with `policy`, reusing per-frame network outputs."""
    b = start.shape[0]
    env.reset(start=start)
    labels = env.labels()
    rows = torch.arange(b, device=env.device)
    out = net.step_from_belief(
        log_beliefs[env.frame], None, features[env.frame], net.initial_state(b, env.device), None
    )
    actions, predicted, true_post = (
        [],
        [out.label_log_posterior.argmax(-1)],
        [out.label_log_posterior[rows, labels]],
    )
    for t in range(horizon):
        cand = env.candidates()
        situation = Situation(
            t=t, q=out.q, allowed=env.allowed(), label_log_posterior=out.label_log_posterior,
            current=env.frame, candidates=cand, labels=labels, generator=generator,
            look_ahead=LookAhead(lambda cand=cand, state=out.state: look_ahead(
                net, log_beliefs, cand, state)),
        )
        action = policy.act(situation)
        env.step(action)
        out = net.step_from_belief(
            log_beliefs[env.frame], None, features[env.frame], out.state, action
        )
        actions.append(action)
        predicted.append(out.label_log_posterior.argmax(-1))
        true_post.append(out.label_log_posterior[rows, labels])
    empty = torch.zeros(b, 0, dtype=torch.long, device=env.device)
    return EpisodeRecord(
        start=start,
        actions=torch.stack(actions, 1) if actions else empty,
        frames=env.visited.clone(),
        predicted=torch.stack(predicted, 1),
        true_posterior=torch.stack(true_post, 1).exp(),
        labels=labels,
    )


def start_frames(env: RotationEnv, episodes: int | None, seed: int) -> torch.Tensor:
    """Every frame, or a seeded sample of `episodes` frames without replacement."""
    if episodes is None or episodes >= env.num_frames:
        return torch.arange(env.num_frames, device=env.device)
    g = torch.Generator().manual_seed(seed)
    return torch.randperm(env.num_frames, generator=g)[:episodes].sort().values.to(env.device)


class SplitOutputs:
    """Per-frame (log beliefs, features) of a run's splits, each read from the run's kept
    outputs (or computed) once: the evaluations and the plan of one process share them."""

    def __init__(self) -> None:
        self._by_split: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}

    def of(self, run: TrainedRun, env: RotationEnv) -> tuple[torch.Tensor, torch.Tensor]:
        """(log beliefs, features) of every frame of `env` (a split of the run's arm)."""
        if env.split not in self._by_split:
            self._by_split[env.split] = per_frame_outputs(run.net, env, run.path)
        return self._by_split[env.split]


def evaluate(
    run: TrainedRun,
    policies: list[str],
    no_revisit: bool | None = None,
    horizon: int = 5,
    split: str = "test",
    episodes: int | None = None,
    seed: int = 0,
    chunk: int = 4096,
    cache: SplitOutputs | None = None,
) -> tuple[list[Evaluation], RotationEnv]:
    """Evaluate `policies` on `split` of the run's arm; the trunk runs once per frame.

    `no_revisit` None plays by the run's own rule (`TrainedRun.no_revisit`).

    The trunk's outputs are read from the run's kept outputs, and those it lacks are added
    there (`daor/run/frame_cache.py`); `cache` lets several calls in one process skip
    reading them again.
    """
    if horizon < 0:
        raise ValueError("horizon must be non-negative")
    no_revisit = run.no_revisit(no_revisit)
    # built first: a missing or damaged plan refuses the command before anything is written
    ready = {name: ready_policy(name, run) for name in policies}
    device = next(run.net.parameters()).device
    store_path = run.config.data
    env = RotationEnv(
        store_path, split, run.config.arm, run.config.actions, no_revisit, device=device
    )
    cache = SplitOutputs() if cache is None else cache
    log_b, feat = cache.of(run, env)
    ece = expected_calibration_error(log_b, env.frame_label)
    train_env = train_b = None
    if INFOGAIN in policies:
        train_env = RotationEnv(
            store_path, "train", run.config.arm, run.config.actions, device=device
        )
        train_b, _ = cache.of(run, train_env)
    starts = start_frames(env, episodes, seed)
    results = []
    for name in policies:
        began = time.perf_counter()
        policy = ready[name] or make_policy(name, run, env, train_env, train_b)
        g = torch.Generator().manual_seed(seed)
        parts = [
            run_episodes(run.net, env, policy, log_b, feat, starts[lo : lo + chunk], horizon, g)
            for lo in range(0, starts.shape[0], chunk)
        ]
        record = EpisodeRecord(
            *[
                torch.cat([getattr(p, f) for p in parts])
                for f in ("start", "actions", "frames", "predicted", "true_posterior", "labels")
            ]
        )
        correct = (record.predicted == record.labels[:, None]).float().mean(0)
        results.append(
            Evaluation(
                name, no_revisit, horizon, split, correct.tolist(), int(starts.shape[0]), record,
                ece, time.perf_counter() - began, run.config.no_revisit,
            )
        )
    return results, env
