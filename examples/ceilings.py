"""Ceilings of one move for trained runs: how much of the oracle's lead a policy could reach.

    python examples/ceilings.py EXP/runs/DN-left-s0 EXP/runs/DN-left-s1 ...

For each run (on its test split): single-view accuracy, then accuracy after one move for
random actions, the run's learned head, the oracle, the best fixed action, the best action per
true class and the best action per place, cross-fitted (`daor.evaluation.ceilings`). Means
over the runs in the last line.
"""

from __future__ import annotations

import argparse

import numpy as np

from daor.env.rotation import RotationEnv
from daor.evaluation.ceilings import model_ceilings
from daor.evaluation.trained_run import TrainedRun, per_frame_outputs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", help="trained daor runs")
    args = parser.parse_args()
    rows = []
    for path in args.runs:
        run = TrainedRun.load(path)
        c = run.config
        env = RotationEnv(c.data, "test", c.arm, c.actions, c.no_revisit)
        found = model_ceilings(run.net, env, *per_frame_outputs(run.net, env))
        rows.append(found)
        print(path, "  ".join(f"{k} {100 * v:.1f}" for k, v in found.items()), flush=True)
    mean = {k: 100 * np.mean([r[k] for r in rows]) for k in rows[0]}
    print("mean", "  ".join(f"{k} {v:.1f}" for k, v in mean.items()))


if __name__ == "__main__":
    main()
