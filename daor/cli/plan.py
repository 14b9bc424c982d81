"""`daor plan RUN`: belief tree search on the run's training tracks, distilled into its BTS
policy (RUN/policies/bts); then `daor evaluate RUN --policy bts`."""

from __future__ import annotations

import argparse

from daor.bts.plan import PlanConfig
from daor.common.options import add_flags, given_values


def register(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser(
        "plan",
        help="belief tree search on the training tracks, distilled into a recurrent policy",
        description="Search the tree of action sequences from every training start frame of "
        "a trained run, with the true label known, and train a GRU policy to imitate the "
        "searched actions (Malmir & Cottrell, IROS 2017). Evaluate it with `daor evaluate "
        "RUN --policy bts`.",
    )
    p.add_argument("run", help="a trained run directory")
    add_flags(p, PlanConfig)
    p.add_argument("--resume", action="store_true", help="carry on an interrupted plan")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_plan)


def run_plan(args: argparse.Namespace) -> int:
    from daor.cli.train import progress_bar
    from daor.common.atomic import check_can_write
    from daor.experiments.planning import plan_run

    config = PlanConfig(**given_values(args, PlanConfig))
    config.validate()
    check_can_write(args.run, "`daor plan` writes its policy into RUN/policies/bts")
    bar, update = progress_bar(config.iterations, "plan bts", args.no_progress,
                               show={"loss": "loss", "acc": "accuracy"})
    try:
        out, summary = plan_run(args.run, config, resume=args.resume, progress=update)
    finally:
        bar.close()
    print(f"searched {summary['starts']} training starts, {summary['nodes']} nodes in "
          f"{summary['search_seconds']:.1f} s ({summary['nodes_per_second']:.0f} nodes/s)")
    print(f"searched tracks ({config.tracks}), accuracy (%) after 0.. actions; the one-step "
          "oracle on the whole training split:")
    print("  tree search, true label:  " + " ".join(f"{100 * a:5.1f}"
                                                   for a in summary["search_accuracy"]))
    print("  one-step oracle:          " + " ".join(f"{100 * a:5.1f}"
                                                   for a in summary["one_step_oracle_train"]))
    print(f"imitation accuracy of the policy on the searched nodes: "
          f"{100 * summary['imitation_accuracy']:.1f}%")
    print(f"wrote {out}")
    return 0
