"""Algorithm 1: training the network for joint label and action prediction.

Readable top to bottom. Each iteration plays a batch of interaction sequences of `moves`
moves on the training tracks of one arm. At every move t:

1. FeedForward: the image I_t and state s_{t-1} give the belief B_t, the state s_t and the
   action values Q(s_t, ·).
2. An ε-greedy action a_t (among the actions to unseen frames, in no-revisit mode) brings the
   next image I_{t+1}.
3. LookAhead: I_{t+1} and s_t give s_{t+1} and Q(s_{t+1}, ·) (no gradient, dropout off). The
   target is R(s_{t+1}) + γ max_a Q(s_{t+1}, a), with no bootstrap after the last move; R is
   the correct-label reward of eq. 11.
4. One gradient step on C_RL + C_CL (eq. 10) and the Dirichlet NLL (eq. 9). Gradients are
   routed as the paper says: ReLU3, ReLU4 and LU see only C_RL; Conv1-3, ReLU1-2 and Softmax
   see C_RL + C_CL; α sees only the likelihood of the observed beliefs.

This is the `algorithm1` recipe (the `paper` preset), as `Algorithm1Phase` to the run
(`daor/train/run.py`); the value phase may follow it. Its learning rate and ε are
`daor.train.schedules.lr_at` and `epsilon_at`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F

from daor.common.vocabulary import DIRICHLET_ENCODING
from daor.env.reward import correct_label_reward
from daor.env.rotation import RotationEnv
from daor.model.network import DAORNetwork
from daor.run.config import TrainConfig
from daor.train.adam import adam
from daor.train.augment import augment_as
from daor.train.metrics import ALGORITHM1_METRICS
from daor.train.q_learning import epsilon_greedy, td_target
from daor.train.random_state import RandomState
from daor.train.schedules import epsilon_at, lr_at

if TYPE_CHECKING:
    from daor.train.context import Context


def build_optimizer(config: TrainConfig, net: DAORNetwork) -> torch.optim.Optimizer:
    """One optimiser; α in a group of its own with its own (constant) learning rate."""
    groups = [
        {
            "params": net.visual_parameters() + net.action_parameters(),
            "lr": config.lr,
            "weight_decay": 0.0,
        }
    ]
    if net.belief_parameters():
        groups.append(
            {"params": net.belief_parameters(), "lr": config.alpha_lr, "weight_decay": 0.0}
        )
    if config.optimizer == "sgd":
        return torch.optim.SGD(groups, lr=config.lr, momentum=config.momentum, foreach=True)
    return adam(groups, config.lr)


def _seen(images: torch.Tensor, env: RotationEnv, config: TrainConfig,
          rng: RandomState) -> torch.Tensor:
    """The images as the trunk sees them in training: augmented where the config says so."""
    if config.augment and env.is_image_store:
        return augment_as(config, images, rng.augment)
    return images


def train_iteration(
    net: DAORNetwork,
    env: RotationEnv,
    optimizer: torch.optim.Optimizer,
    config: TrainConfig,
    epsilon: float,
    rng: RandomState,
) -> dict[str, float]:
    """One iteration of Algorithm 1 (lines 4-20): a batch of interaction sequences."""
    b, device = config.batch_size, env.device
    env.reset(b, generator=rng.episodes)
    labels = env.labels()
    obs = env.observe()
    state = net.initial_state(b, device)
    prev_action: torch.Tensor | None = None  # the first view is seen before any action
    sums = dict.fromkeys(ALGORITHM1_METRICS, 0.0)
    for t in range(config.horizon):
        net.train()  # FeedForward
        log_belief, logits, features = net.perceive(_seen(obs, env, config, rng))
        out = net.step_from_belief(log_belief, logits, features, state, prev_action)
        action = epsilon_greedy(out.q.detach(), env.allowed(), epsilon, rng.policy)
        env.step(action)  # NextImage
        next_obs = env.observe()
        with torch.no_grad():  # LookAhead
            net.eval()
            look = net.step_from_belief(*net.perceive(next_obs), out.state.detach(), action)
            reward = correct_label_reward(look.label_log_posterior, labels)
            target = td_target(reward, look.q, env.allowed(), config.gamma, t == config.horizon - 1)
        q_taken = out.q.gather(1, action[:, None]).squeeze(1)
        c_rl = F.mse_loss(q_taken, target)
        if out.logits is not None:
            c_cl = F.cross_entropy(out.logits, labels)
        else:
            c_cl = q_taken.new_zeros(())
        nll = (
            net.fusion.negative_log_likelihood(out.log_belief, labels, prev_action)
            if config.encoding == DIRICHLET_ENCODING
            else q_taken.new_zeros(())
        )
        loss = c_rl + c_cl + nll
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if config.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(
                net.visual_parameters() + net.action_parameters(), config.grad_clip
            )
        optimizer.step()

        correct_now = out.label_log_posterior.detach().argmax(-1) == labels
        for key, value in (
            ("losses/total", loss),
            ("losses/rl", c_rl),
            ("losses/cl", c_cl),
            ("losses/dirichlet_nll", nll),
            ("train/accuracy", correct_now.float()),
            ("train/reward", reward),
            ("train/q_taken", q_taken.detach()),
        ):
            sums[key] += float(value.detach().float().mean())
        state, prev_action, obs = out.state.detach(), action, next_obs
    metrics = {k: v / config.horizon for k, v in sums.items()}
    visited = env.visited.sort(dim=1).values
    metrics["train/unique_frames"] = float(
        (1 + (visited[:, 1:] != visited[:, :-1]).sum(1)).float().mean()
    )
    return metrics


def run_algorithm1(
    net: DAORNetwork,
    env: RotationEnv,
    optimizer: torch.optim.Optimizer,
    config: TrainConfig,
    rng: RandomState,
    start: int,
    end_of_iteration: Callable[[int, dict[str, float]], None],
) -> None:
    """Iterations `start` … `iterations` − 1 of Algorithm 1 (lines 3-21), each followed by
    `end_of_iteration(iterations done, metrics)`, which logs and checkpoints."""
    for iteration in range(start, config.iterations):
        for group in optimizer.param_groups[:1]:
            group["lr"] = lr_at(config, iteration)
        epsilon = epsilon_at(config, iteration)
        metrics = train_iteration(net, env, optimizer, config, epsilon, rng)
        metrics.update({"schedule/epsilon": epsilon, "schedule/lr": lr_at(config, iteration)})
        end_of_iteration(iteration + 1, metrics)


@dataclass
class Algorithm1Result:
    """What Algorithm 1 did: summary.json's ``algorithm1`` (daor/train/summary.py)."""

    iterations: int
    seconds_this_session: float


class Algorithm1Phase:
    """Algorithm 1 as the one step of its recipe (daor/train/run.py). Its checkpoint state,
    every `checkpoint_every` iterations, is the optimiser's and the iterations done; the run
    saves once more when it ends."""

    name = "algorithm1"
    timed_as = "trunk"

    def run(self, ctx: Context) -> Algorithm1Result:
        config, net = ctx.config, ctx.net
        optimizer = build_optimizer(config, net)
        start = 0
        if (state := ctx.state_of(self.name)) is not None:
            optimizer.load_state_dict(state["optimizer"])
            start = int(state["iteration"])
        report = ctx.reporter(self.name, config.iterations)
        began = time.perf_counter()

        def end_of_iteration(done: int, metrics: dict[str, float]) -> None:
            log.log(done, metrics)
            if done % config.checkpoint_every == 0 and done < config.iterations:
                ctx.save(self.name, {"optimizer": optimizer.state_dict(), "iteration": done})
            report(done, metrics)

        with ctx.metrics_log(ALGORITHM1_METRICS, start) as log:
            run_algorithm1(net, ctx.env, optimizer, config, ctx.rng, start, end_of_iteration)
        return Algorithm1Result(config.iterations, time.perf_counter() - began)
