"""Q-learning of the action heads on cached trunk outputs: many episodes in little time.

While the visual trunk is fixed, every frame's belief and features are a table lookup
(`DAORNetwork.perceive_frames`), and the batched environment steps millions of episodes a
second. An iteration here is Algorithm 1's inner loop (lines 6-17) for the action head only:
FeedForward from the cached outputs, an ε-greedy action, LookAhead for the target of eq. 2,
one gradient step of C_RL on ReLU3, ReLU4 and LU. The reward and target are Algorithm 1's own
(`correct_label_reward`, `td_target`); a test checks that one cached move gives the same
targets and gradients as the uncached step.

An ensemble's K members are trained apart, all at once: member k plays its own episodes with
its own generators, its values come from its own slice of the stacked weights, and the loss
is the sum of the members' C_RL, so each member's gradient is its own. A test checks that K
members trained together equal K heads trained one by one from the same seeds.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from daor.env.reward import correct_label_reward
from daor.env.rotation import RotationEnv
from daor.model.action_head import ActionEnsemble
from daor.model.network import DAORNetwork
from daor.train.adam import adam
from daor.train.q_learning import epsilon_greedy, shaping, td_target
from daor.train.random_state import RandomState
from daor.train.schedules import head_epsilon


def members_q(net: DAORNetwork, state: torch.Tensor, features: torch.Tensor,
              members: int) -> torch.Tensor:
    """(K·B, H) values of fused `state`s (K·B, …): rows of member k from member k alone."""
    state_input = net.fusion.action_input(state)
    if not isinstance(net.head, ActionEnsemble):
        return net.head(state_input, features)
    q = net.head.members_forward(state_input.view(members, -1, state_input.shape[-1]),
                                 features.view(members, -1, features.shape[-1]))
    return q.reshape(-1, q.shape[-1])


def head_iteration(
    net: DAORNetwork,
    env: RotationEnv,
    log_beliefs: torch.Tensor,
    features: torch.Tensor,
    optimizer: torch.optim.Optimizer,
    batch_size: int,
    horizon: int,
    gamma: float,
    epsilon: float,
    rngs: list[RandomState],
    shaping_scale: float = 0.0,
) -> dict[str, float]:
    """One batch of `horizon`-action episodes per member, one C_RL step per action; mean metrics.

    `rngs[k]` draws member k's start frames and exploration; the head has `len(rngs)` members.
    `shaping_scale` > 0 adds potential-based shaping to the reward (`shaping`).
    """
    k = len(rngs)
    starts = torch.cat([torch.randint(env.num_frames, (batch_size,), generator=r.episodes)
                        for r in rngs])
    env.reset(start=starts)
    labels = env.labels()
    state = net.initial_state(k * batch_size, env.device)
    prev_action: torch.Tensor | None = None
    totals = {"head/rl": 0.0, "head/reward": 0.0}
    for t in range(horizon):
        frame = env.frame
        new_state = net.fusion.update(state, log_beliefs[frame], prev_action)
        q = members_q(net, new_state, features[frame], k)
        allowed = env.allowed()
        action = torch.cat([
            epsilon_greedy(part.detach(), mask, epsilon, r.policy)
            for part, mask, r in zip(q.split(batch_size), allowed.split(batch_size), rngs,
                                     strict=True)
        ])
        env.step(action)
        with torch.no_grad():  # LookAhead
            look = net.fusion.update(new_state, log_beliefs[env.frame], action)
            look_posterior = net.fusion.label_log_posterior(look)
            reward = correct_label_reward(look_posterior, labels)
            next_q = members_q(net, look, features[env.frame], k)
            target = td_target(reward, next_q, env.allowed(), gamma, t == horizon - 1)
            if shaping_scale:
                now = net.fusion.label_log_posterior(new_state).gather(1, labels[:, None])
                target = target + shaping(now[:, 0], look_posterior.gather(
                    1, labels[:, None])[:, 0], gamma, t == horizon - 1, shaping_scale)
        q_taken = q.gather(1, action[:, None]).squeeze(1)
        c_rl = (q_taken - target).square().view(k, batch_size).mean(1)  # each member's C_RL
        optimizer.zero_grad(set_to_none=True)
        c_rl.sum().backward()
        optimizer.step()
        totals["head/rl"] += float(c_rl.detach().mean())
        totals["head/reward"] += float(reward.mean())
        state, prev_action = new_state.detach(), action
    return {key: v / horizon for key, v in totals.items()}


def train_heads(
    net: DAORNetwork,
    env: RotationEnv,
    log_beliefs: torch.Tensor,
    features: torch.Tensor,
    *,
    iterations: int,
    batch_size: int,
    horizon: int,
    gamma: float,
    lr: float,
    rngs: list[RandomState],
    epsilon: tuple[float, ...],
    epsilon_span: float,
    shaping_scale: float = 0.0,
    on_step: Callable[[int, dict[str, float]], None] | None = None,
) -> dict[str, float]:
    """Q-learning of `net`'s head (all its members) on `env`'s cached outputs; the first and
    last iteration's metrics. `log_beliefs`, `features`: (N, ·) for `env`'s N frames;
    `on_step(iterations done, metrics)` after each iteration."""
    optimizer = adam(net.action_parameters(), lr)
    first = last = {}
    for i in range(iterations):
        eps = head_epsilon(epsilon[0], epsilon[1], i, iterations, epsilon_span)
        last = head_iteration(net, env, log_beliefs, features, optimizer, batch_size, horizon,
                              gamma, eps, rngs, shaping_scale)
        first = first or last
        if on_step is not None:
            on_step(i + 1, last)
    return {
        "members": len(rngs),
        "iterations": iterations,
        "episodes": iterations * batch_size * len(rngs),
        **{f"{key}_first": v for key, v in first.items()},
        **{f"{key}_last": v for key, v in last.items()},
    }
