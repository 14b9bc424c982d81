"""Resident memory over a long training run: does it stay flat?

Trains one model on a toy store in this process (Algorithm 1, the `quick` preset with a small
batch, TensorBoard and checkpoints on, as in a real run) and samples the resident set size
(VmRSS in /proc/self/status) every few iterations. Writes a CSV of the samples and a JSON
summary, and prints the slope of a least-squares line through the samples after warm-up,
in MB per 1000 iterations. A leak of even a few kB per iteration shows up as a clear slope.

    python benchmarks/long_run_memory.py                     # 2000 iterations (minutes)
    python benchmarks/long_run_memory.py --iterations 500    # shorter
"""

from __future__ import annotations

import argparse
import csv
import gc
import json
import platform
import sys
import tempfile
import time
from pathlib import Path


def rss_mb() -> float:
    """Resident set size of this process in MB (VmRSS of /proc/self/status)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS in /proc/self/status (Linux only)")


def slope_per_1000(xs: list[float], ys: list[float]) -> float:
    """Least-squares slope of ys against xs, times 1000."""
    n = len(xs)
    if n < 2:
        return 0.0
    mx, my = sum(xs) / n, sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    sxy = sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True))
    return 1000.0 * sxy / sxx if sxx else 0.0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=2000)
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--image-size", type=int, default=24, help="toy store image side (default 24)")
    p.add_argument("--encoding", choices=("nb", "dirichlet"), default="dirichlet")
    p.add_argument("--every", type=int, default=10, help="iterations between samples")
    p.add_argument("--warmup", type=float, default=0.1,
                   help="fraction of the run left out of the slope (default 0.1)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads (default 1; 0: torch's default)")
    p.add_argument("--out", default="benchmarks/results",
                   help="folder for long_run_memory.csv/.json (default benchmarks/results)")
    args = p.parse_args(argv)
    if args.iterations < 2 or args.every < 1:
        p.error("need --iterations >= 2 and --every >= 1")

    import torch

    from daor.data.sim.toy import make_toy
    from daor.data.store.tracks import write_store
    from daor.run.config import preset
    from daor.train.run import train

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    samples: list[tuple[int, float, float]] = []
    began = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="daor-memory-") as tmp:
        store = write_store(Path(tmp) / "toy.h5", make_toy(seed=0, image_size=args.image_size))
        config = preset("quick", data=str(store), out=str(Path(tmp) / "run"),
                        encoding=args.encoding, iterations=args.iterations,
                        batch_size=args.batch_size, threads=args.threads)
        samples.append((0, 0.0, rss_mb()))

        def progress(done: int, total: int, metrics: dict[str, float]) -> None:
            if done % args.every == 0 or done == total:
                samples.append((done, time.perf_counter() - began, rss_mb()))
                if done % (args.every * 10) == 0 or done == total:
                    print(f"{done:>6}/{total} iterations  {samples[-1][1]:7.1f} s  "
                          f"RSS {samples[-1][2]:7.1f} MB", file=sys.stderr, flush=True)

        train(config, progress=progress)
        gc.collect()
        samples.append((args.iterations, time.perf_counter() - began, rss_mb()))

    first = args.iterations * args.warmup
    steady = [(i, r) for i, _, r in samples if i >= first]
    slope = slope_per_1000([i for i, _ in steady], [r for _, r in steady])
    slope_all = slope_per_1000([i for i, _, _ in samples], [r for _, _, r in samples])
    with open(out / "long_run_memory.csv", "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["iteration", "seconds", "rss_mb"])
        w.writerows([i, f"{s:.3f}", f"{r:.2f}"] for i, s, r in samples)
    summary = {
        "iterations": args.iterations,
        "batch_size": args.batch_size,
        "image_size": args.image_size,
        "encoding": args.encoding,
        "seconds": round(time.perf_counter() - began, 1),
        "rss_mb_start": round(samples[0][2], 1),
        "rss_mb_after_warmup": round(steady[0][1], 1),
        "rss_mb_end": round(samples[-1][2], 1),
        "rss_mb_max": round(max(r for _, _, r in samples), 1),
        "slope_mb_per_1000_iterations": round(slope, 3),
        "slope_mb_per_1000_iterations_incl_warmup": round(slope_all, 3),
        "warmup_fraction": args.warmup,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
    }
    (out / "long_run_memory.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    print(f"slope: {slope:+.3f} MB per 1000 iterations (after {100 * args.warmup:.0f}% warm-up; "
          f"RSS {summary['rss_mb_after_warmup']} -> {summary['rss_mb_end']} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
