"""One grid twice, side by side: `daor reproduce` with the local runner, then on the local Ray
cluster that `reproduce --executor ray` starts (one worker per CPU of the machine), each in a
process of its own, into two folders of `--work`.

    python benchmarks/ray_grid.py STORE [--seeds 2] [--arms left] [--variants NB DN]
                                  [--set KEY=VALUE ...] [--work DIR] [--json OUT]

Both runs fix torch's threads per model (`--threads`, 1 by default: a Ray task gets one CPU),
so their tables must be identical; the benchmark says whether they are. It prints one JSON
object: each executor's wall seconds and peak resident memory (of the process and every
process below it, summed, sampled every half second), and the ratio local / Ray.
docs/performance.md tables it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path


def tree_rss_mib(root: int) -> float:
    """Resident memory of `root` and every process below it (Ray's raylet and workers
    among them), in MiB, from /proc."""
    children: dict[int, list[int]] = {}
    rss: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            pid = int(stat.parent.name)
            children.setdefault(int(fields[1]), []).append(pid)
            rss[pid] = int(fields[21]) * os.sysconf("SC_PAGE_SIZE")
        except (OSError, IndexError, ValueError):
            continue  # the process ended while being read
    total, todo = 0, [root]
    while todo:
        pid = todo.pop()
        total += rss.get(pid, 0)
        todo += children.get(pid, [])
    return total / 2**20


def timed(command: list[str]) -> tuple[float, float]:
    """Wall seconds and the peak of the process tree's summed resident memory (MiB),
    sampled every half second."""
    began = time.perf_counter()
    process = subprocess.Popen(command)
    peak = 0.0
    while process.poll() is None:
        peak = max(peak, tree_rss_mib(process.pid))
        time.sleep(0.5)
    if process.returncode != 0:
        raise SystemExit(f"failed: {' '.join(command)}")
    return time.perf_counter() - began, peak


def reproduce_command(args: argparse.Namespace, out: Path, executor: str) -> list[str]:
    command = [sys.executable, "-m", "daor.cli", "reproduce", "--data", str(args.store),
               "--out", str(out), "--seeds", str(args.seeds), "--arms", *args.arms,
               "--variants", *args.variants, "--executor", executor,
               "--threads", str(args.threads), "--no-progress"]
    for item in args.set:  # reproduce takes one KEY=VALUE a flag
        command += ["--set", item]
    return command


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("store", type=Path)
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--arms", nargs="+", default=["left"])
    p.add_argument("--variants", nargs="+", default=["NB", "DN"])
    p.add_argument("--threads", type=int, default=1, help="torch threads per model")
    p.add_argument("--set", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
                   help="options of every run, as `daor reproduce --set`")
    p.add_argument("--work", type=Path, default=Path("ray_grid_work"))
    p.add_argument("--json", type=Path)
    args = p.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    out: dict = {"store": str(args.store), "seeds": args.seeds, "arms": args.arms,
                 "variants": args.variants, "threads": args.threads,
                 "set": args.set, "cpus": os.cpu_count()}
    for executor in ("local", "ray"):
        seconds, peak = timed(reproduce_command(args, args.work / executor, executor))
        out[executor] = {"seconds": round(seconds, 1), "peak_rss_mib": round(peak)}
    tables = [(args.work / e / "table.md").read_text() for e in ("local", "ray")]
    out["same_table"] = tables[0] == tables[1]
    out["local_over_ray"] = round(out["local"]["seconds"] / out["ray"]["seconds"], 2)
    text = json.dumps(out, indent=1)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
