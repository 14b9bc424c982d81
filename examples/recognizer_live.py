"""A robot program in closed loop: `ActiveRecognizer` rotates a simulated held object.

The recogniser sees one image at a time, says what it thinks the object is and which action
to take next; the live simulator renders the object at the angle that action reaches. This is the
loop a real robot runs, with the simulator standing in for the gripper and camera.

    python examples/recognizer_live.py RUN --episodes 50

RUN must be trained on a store from `daor data sim`.
"""

from __future__ import annotations

import argparse

import numpy as np

from daor.env.live import LiveRotationEnv
from daor.evaluation.live import recorded_joint_range, sim_config_of
from daor.recognizer import ActiveRecognizer
from daor.run.directory import read_config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run", help="a trained daor run on a simulator store")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--horizon", type=int, default=5, help="actions per episode")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    config = read_config(args.run)
    joint_range = recorded_joint_range(config.data, config.arm)
    recognizer = ActiveRecognizer.load(args.run, joint_range=joint_range)
    env = LiveRotationEnv(sim=sim_config_of(config.data), arm=config.arm,
                          horizon=args.horizon, actions=config.actions,
                          joint_range=joint_range)
    right = np.zeros((args.episodes, args.horizon + 1))
    for e in range(args.episodes):
        image, info = env.reset(seed=args.seed + e)
        recognizer.reset()
        for t in range(args.horizon + 1):
            decision = recognizer.observe(image, angle=info["angle"])
            right[e, t] = decision.label_name == info["name"]
            if t < args.horizon:
                image, _, _, _, info = env.step(decision.action)
        if e < 3:
            print(f"episode {e}: {info['name']} -> {decision.label_name} "
                  f"({decision.belief.max():.2f}), angles "
                  + " ".join(f"{a:+.2f}" for a in env.seen_angles))
    env.close()
    print("actions   " + " ".join(f"{t:>6}" for t in range(args.horizon + 1)))
    print("accuracy  " + " ".join(f"{100 * a:5.1f}%" for a in right.mean(0)))


if __name__ == "__main__":
    main()
