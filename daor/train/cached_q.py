"""Q-learning of the action head on cached trunk outputs: many episodes in little time.

While the visual trunk is fixed, every frame's belief and features are a table lookup
(`DAORNetwork.perceive_frames`), and the batched environment steps millions of episodes a
second. An iteration here is Algorithm 1's inner loop (lines 6-17) for the action head only:
FeedForward from the cached outputs, an ε-greedy action, LookAhead for the target of eq. 2,
one gradient step of C_RL on ReLU3, ReLU4 and LU. The same function of Algorithm 1 computes
the reward and target (`correct_label_reward`, `td_target`), and a test checks that one
cached move gives the same targets and gradients as the uncached step.
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F

from daor.env.reward import correct_label_reward
from daor.env.rotation import RotationEnv
from daor.model.action_head import ActionHead
from daor.model.network import DAORNetwork
from daor.train.config import HEAD_TARGETS
from daor.train.q_learning import epsilon_greedy, td_target
from daor.train.random_state import RandomState

HEAD_EPSILON = (0.5, 0.05)
"""ε of the head phase: from 0.5 (the head starts from Algorithm 1's values) to 0.05."""


def head_iteration(
    net: DAORNetwork,
    env: RotationEnv,
    log_beliefs: torch.Tensor,
    features: torch.Tensor,
    optimizer: torch.optim.Optimizer,
    batch_size: int,
    moves: int,
    gamma: float,
    epsilon: float,
    rng: RandomState,
    train_alpha: bool = False,
    target_head: ActionHead | None = None,
    double: bool = False,
) -> dict[str, float]:
    """One batch of `moves`-move episodes on `env`, one C_RL step per move; mean metrics.

    With `train_alpha`, each step also takes the Dirichlet NLL of the observed beliefs (eq. 9),
    as Algorithm 1 does; `optimizer` must then hold α too. `target_head` values the next
    state instead of the head; with `double` the head still picks the action it values.
    """
    env.reset(batch_size, generator=rng.episodes)
    labels = env.labels()
    state = net.initial_state(batch_size, env.device)
    prev_action: torch.Tensor | None = None
    totals = {"head/rl": 0.0, "head/reward": 0.0}
    for t in range(moves):
        frame = env.frame
        out = net.step_from_belief(log_beliefs[frame], None, features[frame], state, prev_action)
        action = epsilon_greedy(out.q.detach(), env.allowed(), epsilon, rng.policy)
        env.step(action)
        with torch.no_grad():
            look = net.step_from_belief(
                log_beliefs[env.frame], None, features[env.frame], out.state, action
            )
            reward = correct_label_reward(look.label_log_posterior, labels)
            next_q, select_q = look.q, None
            if target_head is not None:
                next_q = target_head(net.fusion.action_input(look.state), features[env.frame])
                select_q = look.q if double else None
            target = td_target(reward, next_q, env.allowed(), gamma, t == moves - 1, select_q)
        q_taken = out.q.gather(1, action[:, None]).squeeze(1)
        c_rl = F.mse_loss(q_taken, target)
        loss = c_rl
        if train_alpha:
            loss = loss + net.fusion.negative_log_likelihood(out.log_belief, labels, prev_action)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        totals["head/rl"] += float(c_rl.detach())
        totals["head/reward"] += float(reward.mean())
        state, prev_action = out.state.detach(), action
    return {k: v / moves for k, v in totals.items()}


def head_epsilon(start: float, end: float, iteration: int, total: int) -> float:
    """ε falls linearly from `start` to `end` over the first 80% of the head phase."""
    frac = min(1.0, iteration / max(1.0, 0.8 * total))
    return start + (end - start) * frac


def train_head(
    net: DAORNetwork,
    env: RotationEnv,
    iterations: int,
    batch_size: int,
    moves: int,
    gamma: float,
    lr: float,
    epsilon: tuple[float, float],
    rng: RandomState,
    alpha_lr: float = 0.0,
    cache: tuple[torch.Tensor, torch.Tensor] | None = None,
    target: str = "none",
    target_sync: int = 10,
) -> dict[str, float]:
    """Q-learning of the head on `env` with its frames' outputs cached; first/last metrics.

    `cache` is (log beliefs, features) of `env`'s frames if already computed. `alpha_lr` > 0
    goes on fitting the Dirichlet α online (eq. 9) at that rate. `target` is what values the
    next state: the head itself (none, Algorithm 1's rule), a target network (target: a copy
    of the head taken every `target_sync` iterations, Mnih et al. 2015) or Double DQN (double:
    the head picks the next action and the target network values it).
    """
    if target not in HEAD_TARGETS:
        raise ValueError(f"unknown head target {target!r}, expected one of {HEAD_TARGETS}")
    if cache is None:
        log_b, _, feat = net.perceive_frames(env.observations)
    else:
        log_b, feat = cache
    groups = [{"params": net.action_parameters(), "lr": lr}]
    train_alpha = alpha_lr > 0 and bool(net.belief_parameters())
    if train_alpha:
        groups.append({"params": net.belief_parameters(), "lr": alpha_lr})
    optimizer = torch.optim.Adam(groups)
    first = last = {}
    target_head = None
    for i in range(iterations):
        if target != "none" and i % target_sync == 0:
            target_head = copy.deepcopy(net.head).requires_grad_(False)
        eps = head_epsilon(epsilon[0], epsilon[1], i, iterations)
        last = head_iteration(net, env, log_b, feat, optimizer, batch_size, moves, gamma, eps,
                              rng, train_alpha, target_head, target == "double")
        first = first or last
    return {
        "iterations": iterations,
        "episodes": iterations * batch_size,
        **{f"{k}_first": v for k, v in first.items()},
        **{f"{k}_last": v for k, v in last.items()},
    }
