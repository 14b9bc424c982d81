"""Data benchmarks: frames per second of the simulator, and the seconds to open and to load a
store of ~20k frames.

Sections `sim` and `store` of benchmarks/run.py.
"""

from __future__ import annotations

import time
from pathlib import Path

from common import Sizes, best_seconds, synthetic_arrays

from daor.data.store.tracks import TrackStore, write_store


def bench_sim(sizes: Sizes) -> dict:
    """Frames per second of the simulator in one process (tiny preset, fewer objects)."""
    try:
        from daor.data.sim.config import config_from
        from daor.data.sim.simulate import simulate
    except ImportError as err:
        return {"available": False, "reason": f"daor.data.sim.simulate: {err}"}
    families = 1 if sizes.sim_objects >= 3 else 0
    cfg = config_from("tiny", num_objects=sizes.sim_objects, num_families=families)
    began = time.perf_counter()
    try:
        arrays = simulate(cfg, seed=0, workers=1)
    except Exception as err:
        return {"available": False, "reason": f"{type(err).__name__}: {err}"}
    seconds = time.perf_counter() - began
    return {"available": True, "frames": arrays.num_frames, "seconds": seconds,
            "frames_per_s": arrays.num_frames / seconds, "config": "tiny, "
            f"{sizes.sim_objects} objects, 1 worker (setup included)"}


def bench_store(tmp: Path, sizes: Sizes) -> dict:
    """Write a ~20k-frame (quick: 4k) store, then time opening it and loading it."""
    arrays = synthetic_arrays(40, frames_per_track=sizes.store_frames_per_track,
                              tracks_per_class=2)
    path = tmp / "store_bench.h5"
    began = time.perf_counter()
    write_store(path, arrays)
    write_s = time.perf_counter() - began

    def open_only() -> None:
        TrackStore(path).close()

    def load() -> None:
        TrackStore(path, in_memory=True)

    return {
        "frames": arrays.num_frames,
        "bytes": path.stat().st_size,
        "write_s": write_s,
        "open_s": min(best_seconds(open_only, 3)),
        "load_s": min(best_seconds(load, 3)),
        "note": "file just written: the OS page cache is warm",
    }
