"""`daor report DIR`: figures and one self-contained HTML page of an experiment directory."""

from __future__ import annotations

import argparse
import sys


def register(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser("report", help="figures and an HTML report of `daor reproduce`")
    p.add_argument("dir", help="an experiment directory written by `daor reproduce`")
    p.add_argument("--out", default=None, help="the HTML page (default DIR/report.html)")
    p.set_defaults(func=run_report)


def run_report(args: argparse.Namespace) -> int:
    from daor.common.atomic import can_write
    from daor.report import write_report
    from daor.report.experiment import Experiment

    page = write_report(args.dir, args.out)
    for line in Experiment.load(args.dir).missing:  # said on the page too
        sys.stderr.write(f"daor: warning: {line}\n")
    if can_write(args.dir):
        print(f"wrote {page} and {args.dir.rstrip('/')}/figures/*.png")
    else:
        print(f"wrote {page} (the page holds the figures; {args.dir} is read-only and was "
              "left as it is)")
    return 0
