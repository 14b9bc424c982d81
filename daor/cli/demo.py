"""`daor demo`: simulate the small store, run a reduced grid, report.

A driver above the experiments and the report, so it lives with the command line.

One arm; DN (Dirichlet, no revisits) with 3 seeds by default, so that DAOR's paired
difference to random actions has a confidence interval; the other baselines; the quick
preset; progress shown throughout. How long it takes: docs/results.md.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from daor.common.checks import check_threads
from daor.common.output_paths import check_output_folder
from daor.common.vocabulary import ARMS, BTS
from daor.data.sim.config import config_from
from daor.data.sim.simulate import default_workers, simulate
from daor.data.store.tracks import write_store
from daor.experiments.directory import RESULTS_NAME, TABLE_NAME
from daor.experiments.grid import GRID_POLICIES
from daor.experiments.reproduce import reproduce
from daor.report import write_report

#: The demo shows the paper's comparison; BTS (`daor plan`, the slowest step after training,
#: docs/performance.md) is left to `daor reproduce`.
DEMO_POLICIES = tuple(p for p in GRID_POLICIES if p != BTS)


def demo_store(out: Path, seed: int, progress: bool = True) -> Path:
    """The small simulated store, made once and reused by later demos."""
    path = out / "data" / f"sim-small-seed{seed}.h5"
    if not path.exists():
        print(f"simulating the small GERMS-like store into {path} ...", flush=True)
        arrays = simulate(
            config_from("small"),
            seed=seed,
            workers=default_workers(),
            progress=progress,
            preset="small",
        )
        write_store(path, arrays)
    return path


def demo(
    out: str | Path = "daor-demo",
    *,
    seed: int = 0,
    arm: str = ARMS[0],
    variants: tuple[str, ...] = ("DN",),
    seeds: int = 3,
    preset_name: str = "quick",
    executor: str = "local",
    ray_address: str | None = None,
    overrides: dict[str, Any] | None = None,
    progress_factory: Any = None,
    threads: int = 0,
    progress: bool = True,
) -> Path:
    """Simulate (once), run the grid for one arm, write the report; print where it all is.

    Returns the report's path.
    """
    began = time.perf_counter()
    check_threads(threads)
    out = check_output_folder(out).resolve()
    store = demo_store(out, seed, progress)
    _, table = reproduce(
        str(store),
        str(out),
        seeds=seeds,
        arms=[arm],
        preset_name=preset_name,
        executor=executor,
        ray_address=ray_address,
        overrides=overrides,
        variants=tuple(variants),
        policies=DEMO_POLICIES,
        progress_factory=progress_factory,
        base_seed=seed,
        threads=threads,
    )
    report = write_report(out)
    print(table)
    minutes = (time.perf_counter() - began) / 60
    print(f"daor demo finished in {minutes:.1f} min.")
    print(f"report: {report}")
    print(f"table:  {out / TABLE_NAME} (and {RESULTS_NAME})")
    return report
