"""`daor evaluate RUN`: test accuracy against the number of actions, for one policy."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from daor.cli.deprecated import DeprecatedFlag
from daor.common.vocabulary import BTS, DAOR, LIVE_POLICIES, POLICIES, POLICY_CHOICES, policy_key


def register(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser("evaluate", help="accuracy against the number of actions")
    p.add_argument("run", help="a trained run directory")
    p.add_argument("--policy", choices=POLICY_CHOICES, default=None, type=policy_key,
                   help="by its key or its table label: " + ", ".join(
                       f"{k} ({POLICIES[k].label})" for k in POLICY_CHOICES)
                   + "; default: daor (with --live: every policy that can act live)")
    revisits = p.add_mutually_exclusive_group()
    revisits.add_argument("--no-revisit", dest="no_revisit", action="store_const", const=True,
                          default=None, help="only actions to unseen frames (default: as "
                          "the run was trained)")
    revisits.add_argument("--revisit", dest="no_revisit", action="store_const", const=False,
                          help="allow actions back to seen frames (default: as the run was "
                          "trained)")
    p.add_argument("--horizon", type=int, default=5, help="actions per episode (default 5)")
    p.add_argument("--steps", action=DeprecatedFlag, new="--horizon", dest="horizon", type=int,
                   help=argparse.SUPPRESS)
    p.add_argument("--split", choices=("test", "train"), default="test",
                   help="tracks to play on: test, or the run's own training tracks")
    p.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="a seeded sample of this many start frames (default: every frame; with "
        "--live, episodes to play, default 200)",
    )
    p.add_argument("--live", action="store_true",
                   help="act in closed loop in the simulator the run's store came from: "
                   "views rendered at the exact angle turned to (daor, random, sequential, "
                   "infogain, and bts where the run has a plan)")
    p.add_argument("--data", default=None, metavar="STORE",
                   help="the run's track store, where it has moved (checked to hold the "
                   "run's classes and image shape; default: the store the run was trained on)")
    p.add_argument("--seed", type=int, default=0,
                   help="seeds the random policy and the sample of start frames")
    p.add_argument("--device", default="cpu", help="cpu|cuda")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run_evaluate)


def format_accuracy(result: dict) -> str:
    """A two-row table: actions taken, accuracy (%)."""
    taken = range(len(result["accuracy"]))
    head = "actions   " + " ".join(f"{t:>6}" for t in taken)
    row = "accuracy  " + " ".join(f"{100 * a:>5.1f}%" for a in result["accuracy"])
    mode = "no revisits" if result["no_revisit"] else "revisits allowed"
    if result.get("trained_no_revisit") not in (None, result["no_revisit"]):
        mode += ", unlike training"
    text = (
        f"policy {result['policy']} ({mode}), {result['episodes']} {result['split']} "
        f"episodes\n{head}\n{row}"
    )
    if "ece" in result:
        text += f"\nexpected calibration error of single-frame beliefs: {result['ece']:.3f}"
    return text


def run_evaluate(args: argparse.Namespace) -> int:
    from daor.common.checks import check_count
    from daor.common.folder_lock import folder_lock
    from daor.evaluation.trained_run import TrainedRun

    check_count(args.horizon, "horizon", minimum=0)
    if args.episodes is not None:
        check_count(args.episodes, "episodes", minimum=1)
    run = TrainedRun.load(args.run, device=args.device, data=args.data)
    with folder_lock(run.path):  # it writes RUN/eval
        return _run_live(run, args) if args.live else _run_static(run, args)


def _run_static(run, args: argparse.Namespace) -> int:
    """The recorded tracks: the policy on every start frame (or a seeded sample)."""
    from daor.evaluation.accuracy import evaluate

    results, env = evaluate(
        run, [args.policy or DAOR], args.no_revisit, args.horizon, args.split, args.episodes,
        args.seed,
    )
    result = results[0].to_json(env, env.num_actions)
    path = kept(run.path, result)
    if args.json:
        print(
            json.dumps(
                {
                    k: result[k]
                    for k in (
                        "policy", "no_revisit", "trained_no_revisit", "horizon", "episodes",
                        "split", "accuracy", "ece",
                    )
                }
            )
        )
    else:
        print(format_accuracy(result))
        if path is not None:
            print(f"wrote {path}")
    return 0


def kept(run_dir: Path, result: dict) -> Path | None:
    """Write the evaluation into RUN/eval and return its path; on a run folder that cannot be
    written (another's run on a read-only share), write nothing, say so in one line, and
    return None: the result is printed all the same."""
    from daor.common.atomic import can_write
    from daor.evaluation.results import write_evaluation

    if not can_write(run_dir):
        sys.stderr.write(f"daor: {run_dir} cannot be written (read-only): the evaluation is "
                         "printed, not kept\n")
        return None
    return write_evaluation(run_dir, result)


def _run_live(run, args: argparse.Namespace) -> int:
    """`--live`: every closed-loop policy (or the one named) on the same episodes."""
    from daor.evaluation.live import evaluate_live
    from daor.run.directory import planned

    policies = [args.policy] if args.policy else [
        p for p in LIVE_POLICIES if p != BTS or planned(run.path)]
    episodes = 200 if args.episodes is None else args.episodes
    results = evaluate_live(run, policies, episodes, args.horizon, args.no_revisit, args.seed)
    for result in results:
        path = kept(run.path, result)
        if args.json:
            print(json.dumps({k: result[k] for k in (
                "policy", "no_revisit", "trained_no_revisit", "horizon", "episodes", "split",
                "accuracy")}))
        else:
            print(format_accuracy(result))
            if path is not None:
                print(f"wrote {path}")
    return 0
