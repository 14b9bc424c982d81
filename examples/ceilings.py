"""Ceilings of one move for trained runs: how much of the oracle's lead a policy could reach.

    python examples/ceilings.py EXP/runs/DN-left-s0 EXP/runs/DN-left-s1 ...

For each run (on its test split): single-view accuracy, then accuracy after one move for
random actions, the run's learned head ("chosen"), the oracle, the best fixed action, the
best action per true class, the best action per place (cross-fitted within each track), and
the rules fitted on alternate tracks and scored on the others: by true class, by the class
the belief names, by joint angle, by named class and third of the range
(`daor.evaluation.ceilings`). Then, over the runs, each column's mean ± 95% CI and its
paired difference to random, and the share of the random-to-oracle gap each closes.
"""

from __future__ import annotations

import argparse

import numpy as np

from daor.common.vocabulary import ORACLE, RANDOM
from daor.env.rotation import RotationEnv
from daor.evaluation.ceilings import model_ceilings
from daor.evaluation.statistics import mean_ci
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
    table = {k: 100 * np.array([r[k] for r in rows]) for k in rows[0]}
    gap = table[ORACLE] - table[RANDOM]
    print(f"\nover {len(rows)} runs: mean ± 95% CI | minus random, paired | share of the gap")
    for k, v in table.items():
        m, h = mean_ci(v[:, None])
        dm, dh = mean_ci((v - table[RANDOM])[:, None])
        sm, sh = mean_ci(((v - table[RANDOM]) / gap)[:, None])
        print(f"  {k:34s} {m[0]:5.1f} ± {h[0]:4.1f} | {dm[0]:+5.1f} ± {dh[0]:4.1f}"
              f" | {100 * sm[0]:4.0f} ± {100 * sh[0]:3.0f}%")


if __name__ == "__main__":
    main()
