"""`daor evaluate RUN`: test accuracy against the number of actions, for one policy."""

from __future__ import annotations

import argparse
import json

from daor.evaluation.accuracy import POLICIES


def register(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser("evaluate", help="accuracy against the number of actions")
    p.add_argument("run", help="a trained run directory")
    p.add_argument("--policy", choices=POLICIES, default="daor")
    p.add_argument("--no-revisit", action="store_true", help="only actions to unseen frames")
    p.add_argument("--steps", type=int, default=5, help="actions per episode (default 5)")
    p.add_argument("--split", choices=("test", "train"), default="test")
    p.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="a seeded sample of this many start frames (default: every frame)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run_evaluate)


def format_accuracy(result: dict) -> str:
    """A two-row table: actions taken, accuracy (%)."""
    steps = range(len(result["accuracy"]))
    head = "actions   " + " ".join(f"{t:>6}" for t in steps)
    row = "accuracy  " + " ".join(f"{100 * a:>5.1f}%" for a in result["accuracy"])
    mode = "no revisits" if result["no_revisit"] else "revisits allowed"
    return (
        f"policy {result['policy']} ({mode}), {result['episodes']} {result['split']} "
        f"episodes\n{head}\n{row}\n"
        f"expected calibration error of single-frame beliefs: {result['ece']:.3f}"
    )


def run_evaluate(args: argparse.Namespace) -> int:
    from daor.errors import InputError
    from daor.evaluation.accuracy import evaluate
    from daor.evaluation.results import write_evaluation
    from daor.evaluation.trained_run import TrainedRun

    if args.steps < 0:
        raise InputError(f"--steps must be at least 0, got {args.steps}")
    if args.episodes is not None and args.episodes < 1:
        raise InputError(f"--episodes must be at least 1, got {args.episodes}")
    run = TrainedRun.load(args.run, device=args.device)
    results, env = evaluate(
        run, [args.policy], args.no_revisit, args.steps, args.split, args.episodes, args.seed
    )
    result = results[0].to_json(env, env.num_actions)
    path = write_evaluation(run.path, result)
    if args.json:
        print(
            json.dumps(
                {
                    k: result[k]
                    for k in (
                        "policy", "no_revisit", "steps", "episodes", "split", "accuracy", "ece"
                    )
                }
            )
        )
    else:
        print(format_accuracy(result))
        print(f"wrote {path}")
    return 0
