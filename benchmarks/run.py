"""daor benchmarks: training throughput, environment, decision latency, data, scaling.

    python benchmarks/run.py [--quick] [--json FILE] [--only SECTION ...]

Prints a table and writes the results as JSON (see benchmarks/README.md for the keys).
Throughputs are best-of-repeats (the machine may be shared); latencies are median and p99.
This is the driver: the measurements are in training.py, environment.py, decision.py and
data.py, the goals in goals.py, the table in report.py, the shared pieces in common.py.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import IMAGE_DEFINITION, PRESETS, TRAIN_CLASSES, Sizes, load_average, synthetic_store
from data import bench_sim, bench_store
from decision import bench_latency
from environment import bench_env, bench_live
from goals import goals_met
from report import headline, table
from training import (
    bench_paper_experiment,
    bench_paper_model,
    bench_quick_model,
    bench_scaling,
    bench_training,
    matmul_flops_per_s,
)

SECTIONS = ("train", "quick_model", "env", "latency", "sim", "live", "store", "scaling")
#: Sections run only when named in --only: they take many minutes.
LONG_SECTIONS = ("paper_model", "paper_experiment")
#: Sections that need the large matmul's FLOP/s.
NEED_MATMUL = {"train", "quick_model", "paper_model", "paper_experiment"}


def machine() -> dict:
    """CPU model, cores, torch version and threads, CUDA device if any."""
    model = platform.processor() or "unknown"
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name:"):
                model = line.split(":", 1)[1].strip()
    except OSError:
        pass
    cuda = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    return {
        "cpu": model,
        "cores": len(os.sched_getaffinity(0)),
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "python": platform.python_version(),
        "cuda": cuda,
    }


def timed(meta: dict, name: str, fn: Callable[[], object]) -> object:
    """Run one section, logging the load average to stderr and its duration to `meta`."""
    print(f"[{name}] load average {load_average()}", file=sys.stderr, flush=True)
    began = time.perf_counter()
    value = fn()
    meta["section_seconds"][name] = round(time.perf_counter() - began, 1)
    return value


def run_matmul_and_train(meta: dict, store: Path, sizes: Sizes,
                         only: tuple[str, ...]) -> tuple[dict, dict[str, float]]:
    """On each device, the large matmul whenever a section that needs it is in `only`, then
    section `train` where named: the `train` results (None where not run) and the matmul's
    FLOP/s by device."""
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    train: dict = {"cpu": None, "cuda": None}
    matmul: dict[str, float] = {}
    for d in devices if NEED_MATMUL & set(only) else ():
        matmul[d] = timed(meta, f"matmul_{d}",
                          lambda d=d: matmul_flops_per_s(sizes.matmul_n, 5, d))
        if "train" in only:
            train[d] = timed(
                meta, f"train_{d}", lambda d=d: bench_training(store, d, sizes, matmul[d]))
    return train, matmul


def run(quick: bool, only: tuple[str, ...] = SECTIONS, paper_store: Path | None = None,
        paper_experiment: Path | None = None) -> dict:
    """The benchmarks named in `only` (default: every one but the long ones); returns the
    results dictionary. The large matmul is measured whenever `train`, `quick_model` or
    `paper_model` runs."""
    sizes = PRESETS["quick" if quick else "full"]
    meta = {"date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
            "command": " ".join([Path(sys.executable).name, *sys.argv]), "quick": quick,
            "machine": machine(), "load_average_start": load_average(), "section_seconds": {}}
    results: dict = {"meta": meta, "image_definition": IMAGE_DEFINITION}
    with tempfile.TemporaryDirectory(prefix="daor-bench-") as tmp_name:
        tmp = Path(tmp_name)
        store = synthetic_store(tmp, TRAIN_CLASSES, frames_per_track=24, tracks_per_class=2)
        results["train"], matmul = run_matmul_and_train(meta, store, sizes, only)
        sections: dict[str, Callable[[], dict]] = {
            "quick_model": lambda: bench_quick_model(tmp, quick, matmul["cpu"]),
            "env": lambda: bench_env(store, sizes),
            "latency": lambda: bench_latency(store, sizes),
            "sim": lambda: bench_sim(sizes),
            "live": lambda: bench_live(sizes),
            "store": lambda: bench_store(tmp, sizes),
            "scaling": lambda: bench_scaling(tmp, store, sizes),
            "paper_model": lambda: bench_paper_model(tmp, paper_store, matmul["cpu"]),
            "paper_experiment": lambda: bench_paper_experiment(paper_experiment, matmul["cpu"]),
        }
        for name, fn in sections.items():
            if name in only:
                results[name] = timed(meta, name, fn)
    meta["load_average_end"] = load_average()
    if set(only) == set(SECTIONS):
        results.update(headline(results))
        results["goals"] = goals_met(results)
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description="daor benchmarks")
    parser.add_argument("--quick", action="store_true", help="small repeat counts (~2 minutes)")
    parser.add_argument("--json", type=Path, help="write the results here")
    parser.add_argument("--only", nargs="+", choices=SECTIONS + LONG_SECTIONS,
                        default=list(SECTIONS),
                        help="run only these sections (the table then lists what ran); "
                             "paper_model and paper_experiment run only when named")
    parser.add_argument("--paper-store", type=Path,
                        help="a `paper` preset store, for paper_model (daor data sim "
                             "paper7.h5 --preset paper --seed 7)")
    parser.add_argument("--paper-experiment", type=Path,
                        help="a finished `daor reproduce` folder on a `paper` store, for "
                             "paper_experiment (its DN models' timings)")
    args = parser.parse_args()
    if "paper_model" in args.only and args.paper_store is None:
        parser.error("paper_model needs --paper-store")
    if "paper_experiment" in args.only and args.paper_experiment is None:
        parser.error("paper_experiment needs --paper-experiment")
    began = time.perf_counter()
    results = run(args.quick, tuple(args.only), args.paper_store, args.paper_experiment)
    results["meta"]["seconds"] = time.perf_counter() - began
    print(table(results) if "goals" in results else json.dumps(
        {k: v for k, v in results.items() if k != "meta"}, indent=2))
    print(f"\n({results['meta']['seconds']:.0f} s)")
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
