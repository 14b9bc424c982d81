"""The joint phase: the paper's objective through the fusion, after the value phase.

Readable top to bottom. Warm-started from the run's network as the value phase left it
(trunk, temperature, α, action heads), each iteration plays `joint_batch` ε-greedy episodes
of `horizon` actions on the training tracks of the arm (the validation tracks left out) and
takes one Adam step on the mean over the episode's views t of

    C_RL(t) + C_CL(B_t) + joint_fused_weight · C_CL(P(O | views 0..t))

C_RL is Algorithm 1's (eq. 2: targets by look-ahead, no gradient, eq. 11's reward), C_CL(B_t)
is eq. 1 on the view's own belief, and the fused term is the cross-entropy of the label
posterior after the view (eqs. 7-8). The state is not cut between views, so the fused term's
gradient reaches the trunk through the fusion of every view so far: the trunk learns beliefs
that fuse well, which is what training through the Dirichlet layer means. Gradients go as in
Algorithm 1: the heads see C_RL alone (C_CL does not pass through them); the trunk sees all.
α stays as the value phase fitted it on held-out beliefs (α trained here, on the training
tracks' beliefs, would learn the trunk's overconfidence on its own frames); the temperature,
fitted to the trunk before this phase, is fitted again on the validation tracks after it,
where the run has them and `calibrate` is on. Then, where `joint_refit_heads` is on (the
default), the action heads are fitted again from fresh weights as the value phase fits them,
on the new trunk's beliefs and features of the training frames: the heads the value phase fitted
learned the old trunk's beliefs, and the joint phase's few C_RL steps do not catch up with
the new ones (docs/results.md, 2026-12-25).

It runs where `joint_iterations` > 0, in the two-phase recipe; the paper's own joint training
is the `algorithm1` recipe (`daor/train/algorithm.py`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F

from daor.common.errors import InputError
from daor.env.frame_index import positions
from daor.env.reward import correct_label_reward
from daor.env.rotation import RotationEnv
from daor.model.network import DAORNetwork
from daor.run.config import TrainConfig
from daor.run.frame_cache import frame_outputs
from daor.train.adam import adam
from daor.train.augment import augment_as
from daor.train.belief_fit import calibrate_temperature
from daor.train.out_of_fold import read_out_of_fold
from daor.train.q_learning import epsilon_greedy, td_target
from daor.train.random_state import JOINT_SEED_OFFSET, RandomState
from daor.train.value_phase import fit_action_heads, training_env, with_out_of_fold

if TYPE_CHECKING:
    from daor.train.context import Context

#: Per-iteration metrics of the joint phase (means over the iteration's views and episodes):
#: ``joint/loss`` the objective above; ``joint/rl`` C_RL; ``joint/cl`` C_CL of each view's
#: own belief; ``joint/fused_cl`` C_CL of the label posterior after each view;
#: ``joint/accuracy`` the fraction of episodes whose label posterior after the last view is
#: right (ε-greedy, dropout as configured).
JOINT_METRICS = ("joint/loss", "joint/rl", "joint/cl", "joint/fused_cl", "joint/accuracy")


def joint_parameters(net: DAORNetwork) -> list[torch.nn.Parameter]:
    """What the joint phase trains: the trunk and the action heads (α and T stay fixed)."""
    return net.visual_parameters() + net.action_parameters()


def joint_loss(net: DAORNetwork, env: RotationEnv, config: TrainConfig, rng: RandomState,
               train: bool = True) -> tuple[torch.Tensor, dict[str, float]]:
    """The joint objective on a batch of `joint_batch` ε-greedy episodes drawn from `rng`,
    and its metrics; `train` False: dropout off and no augmentation, as a fixed yardstick."""
    b = config.joint_batch
    env.reset(b, generator=rng.episodes)
    labels = env.labels()
    obs = env.observe()
    state = net.initial_state(b, env.device)
    action: torch.Tensor | None = None  # the first view is seen before any action
    rl, cl, fused = [], [], []
    for t in range(config.horizon + 1):
        net.train(train)
        seen = augment_as(config, obs, rng.augment) if config.augment and train else obs
        out = net.step_from_belief(*net.perceive(seen), state, action)
        cl.append(F.cross_entropy(out.logits, labels))
        fused.append(F.nll_loss(out.label_log_posterior, labels))
        if t == config.horizon:  # the last view: no action follows it
            break
        action = epsilon_greedy(out.q.detach(), env.allowed(), config.joint_epsilon, rng.policy)
        env.step(action)
        obs = env.observe()
        with torch.no_grad():  # LookAhead
            net.eval()
            look = net.step_from_belief(*net.perceive(obs), out.state.detach(), action)
            reward = correct_label_reward(look.label_log_posterior, labels)
            target = td_target(reward, look.q, env.allowed(), config.gamma,
                               t == config.horizon - 1)
        rl.append(F.mse_loss(out.q.gather(1, action[:, None]).squeeze(1), target))
        state = out.state
    c_rl, c_cl, c_fused = (torch.stack(x).mean() for x in (rl, cl, fused))
    loss = c_rl + c_cl + config.joint_fused_weight * c_fused
    right = out.label_log_posterior.detach().argmax(-1) == labels
    return loss, {"joint/loss": float(loss.detach()), "joint/rl": float(c_rl.detach()),
                  "joint/cl": float(c_cl.detach()), "joint/fused_cl": float(c_fused.detach()),
                  "joint/accuracy": float(right.float().mean())}


def joint_iteration(net: DAORNetwork, env: RotationEnv, optimizer: torch.optim.Optimizer,
                    config: TrainConfig, rng: RandomState) -> dict[str, float]:
    """One Adam step of the joint objective."""
    loss, metrics = joint_loss(net, env, config, rng)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if config.grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(joint_parameters(net), config.grad_clip)
    optimizer.step()
    return metrics


@dataclass
class JointResult:
    """What the joint phase did: summary.json's ``joint`` (daor/train/summary.py). `first`
    and `last`: JOINT_METRICS of its first and last iteration."""

    iterations: int
    first: dict[str, float]
    last: dict[str, float]
    seconds_this_session: float
    calibration: dict | None = None  # the temperature fitted again (`calibrate_temperature`)
    head: dict | None = None  # the action heads fitted again (`joint_refit_heads`), as
    # ValuesResult's ``head``


class JointPhase:
    """The joint phase as the step after the value phase (daor/train/run.py). Its checkpoint
    state, once `checkpoint_seconds` have passed since the last, is the optimiser's, its
    generators' and the iterations done; the run saves once more when it ends."""

    name = "joint"
    timed_as = "joint"

    def run(self, ctx: Context) -> JointResult:
        config, net = ctx.config, ctx.net
        if net.trunk is None:
            raise InputError("the joint phase trains the trunk: a belief store has none "
                             "(joint_iterations 0)")
        optimizer = adam([{"params": joint_parameters(net), "lr": config.joint_lr,
                           "weight_decay": 0.0}], config.joint_lr)
        rng = RandomState.from_seed(config.seed + JOINT_SEED_OFFSET, seed_global=False)
        start, first = 0, {}
        if (state := ctx.state_of(self.name)) is not None:
            optimizer.load_state_dict(state["optimizer"])
            rng.load_state_dict(state["rng"])
            start, first = int(state["iteration"]), dict(state["first"])
        report = ctx.reporter(self.name, config.joint_iterations)
        began = last_save = time.perf_counter()
        metrics: dict[str, float] = {}
        for done in range(start + 1, config.joint_iterations + 1):
            metrics = joint_iteration(net, ctx.env, optimizer, config, rng)
            first = first or metrics
            if (done < config.joint_iterations
                    and time.perf_counter() - last_save >= config.checkpoint_seconds):
                ctx.save(self.name, {"optimizer": optimizer.state_dict(), "iteration": done,
                                     "rng": rng.state_dict(), "first": first})
                last_save = time.perf_counter()
            report(done, metrics)
        calibration = None
        if config.calibrate and ctx.val_env is not None:
            scores = net.perceive_frames(ctx.val_env.observations)[1]
            calibration = calibrate_temperature(net, scores, ctx.val_env.frame_label)
        net.eval()
        head = refit_heads(ctx) if config.joint_refit_heads else None
        return JointResult(config.joint_iterations, first, metrics,
                           time.perf_counter() - began, calibration, head)


def refit_heads(ctx: Context) -> dict | None:
    """The action heads fitted again, from fresh weights and on the beliefs `head_beliefs`
    names, on the trunk as the joint phase left it (its outputs replace the old trunk's in
    the frame cache); the value phase's ``head`` record, or None where it fits none."""
    config, net = ctx.config, ctx.net
    env = training_env(ctx)
    scores, features = frame_outputs(net, env, ctx.run_dir)
    val = None if ctx.val_env is None else positions(env.global_frame, ctx.val_env.global_frame)
    oof = None
    if config.folds:
        oof = net.log_beliefs(with_out_of_fold(scores, env, read_out_of_fold(ctx.run_dir)))
    return fit_action_heads(net, config, env, ctx.val_env, val, net.log_beliefs(scores), oof,
                            features, {}, ctx.reporter("joint heads", config.head_iterations))
