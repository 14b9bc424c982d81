"""An outside agent learns where to look: Stable-Baselines3 PPO in `daor/LiveRotation-v0`.

The reward is the paper's eq. 11 (+1 when the label is right after the action, -1 otherwise).
The label comes from a trained daor run's trunk: its calibrated per-view beliefs of all the
views so far, fused by Naive Bayes (a classifier that needs no actions, so any agent's
actions can be scored). PPO with SB3's CNN policy sees only the current image and learns which
action to take; afterwards it is scored against random actions on the same held-out episodes.

    python examples/sb3_live.py RUN --timesteps 20000 --episodes 200 --json sb3.json

RUN must be trained on a store from `daor data sim` (its objects are rendered live).
Needs `pip install stable-baselines3`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from daor.env.live import LiveRotationEnv
from daor.evaluation.live import recorded_joint_range, sim_config_of
from daor.evaluation.trained_run import TrainedRun


class FusedClassifier:
    """images so far → P(object): Naive Bayes over the run's calibrated per-view beliefs.

    The environment passes every observation of the episode so far at each step; the sum of
    log beliefs is carried along, so each step runs the trunk on the new image only.
    """

    def __init__(self, run: TrainedRun) -> None:
        self.net, self.seen, self.total = run.net, 0, None

    @torch.no_grad()
    def __call__(self, images: list[np.ndarray]) -> np.ndarray:
        if len(images) <= self.seen:  # a new episode
            self.seen, self.total = 0, None
        log_b, _, _ = self.net.perceive_frames(torch.from_numpy(np.stack(images[self.seen:])))
        part = log_b.sum(0)
        self.total = part if self.total is None else self.total + part
        self.seen = len(images)
        return torch.softmax(self.total, -1).numpy()


def make_env(run: TrainedRun, horizon: int, seed: int) -> LiveRotationEnv:
    """The live simulator of the run's store, on the run's arm and recorded joint range."""
    return LiveRotationEnv(
        sim=sim_config_of(run.config.data), seed=seed, arm=run.config.arm, horizon=horizon,
        actions=run.config.actions,
        joint_range=recorded_joint_range(run.config.data, run.config.arm),
        classifier=FusedClassifier(run),
    )


def accuracy(env: LiveRotationEnv, act, episodes: int, seed: int) -> list[float]:
    """Fraction of episodes whose fused label is right after 0..horizon actions."""
    right = np.zeros((episodes, env.horizon + 1))
    for e in range(episodes):
        obs, info = env.reset(seed=seed + e)
        images = [obs]
        right[e, 0] = env.classifier(images).argmax() == info["label"]
        for t in range(env.horizon):
            obs, reward, _, _, _ = env.step(act(obs))
            images.append(obs)
            right[e, t + 1] = reward > 0
    return right.mean(0).tolist()


def main() -> None:
    from stable_baselines3 import PPO

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run", type=Path, help="a trained daor run on a simulator store")
    parser.add_argument("--timesteps", type=int, default=20_000, help="PPO environment steps")
    parser.add_argument("--episodes", type=int, default=200, help="evaluation episodes")
    parser.add_argument("--horizon", type=int, default=5, help="actions per episode")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, help="write the results here")
    args = parser.parse_args()

    torch.set_num_threads(max(1, torch.get_num_threads()))
    run = TrainedRun.load(args.run)
    env = make_env(run, args.horizon, args.seed)
    n_steps = max(8, min(256, args.timesteps // 4))
    agent = PPO("CnnPolicy", env, n_steps=n_steps, batch_size=min(64, n_steps), n_epochs=4,
                learning_rate=3e-4, gamma=0.9, seed=args.seed, verbose=0, device="cpu")
    began = time.perf_counter()
    agent.learn(total_timesteps=args.timesteps)
    seconds = time.perf_counter() - began

    test = 10**6 + args.seed  # held-out episodes, the same for both policies
    rng = np.random.default_rng(args.seed)
    ppo = accuracy(env, lambda o: int(agent.predict(o, deterministic=True)[0]), args.episodes,
                   test)
    rnd = accuracy(env, lambda o: int(rng.integers(len(env.actions))), args.episodes, test)
    env.close()
    result = {"timesteps": args.timesteps, "train_seconds": seconds, "episodes": args.episodes,
              "ppo": ppo, "random": rnd, "run": str(args.run)}
    print("actions   " + " ".join(f"{t:>6}" for t in range(args.horizon + 1)))
    for name, acc in (("PPO", ppo), ("random", rnd)):
        print(f"{name:<9} " + " ".join(f"{100 * a:5.1f}%" for a in acc))
    print(f"PPO trained {args.timesteps} steps in {seconds:.0f} s")
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
