"""What an environment costs in memory and time, with the store loaded into memory first or
read lazily: `python benchmarks/store_memory.py STORE memory|lazy [--arm left]`.

Each mode in a fresh process (run the command twice): resident memory (VmRSS) over the
process's before the store is opened, its peak (VmHWM), and seconds. Prints one JSON
object. docs/performance.md tables what it gave.
"""

from __future__ import annotations

import argparse
import json
import time

from common import peak_rss_mib, rss_mib


def main() -> None:
    from daor.data.store.tracks import open_store
    from daor.env.rotation import RotationEnv

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("store")
    p.add_argument("mode", choices=["memory", "lazy"])
    p.add_argument("--arm", default="left")
    args = p.parse_args()
    base, began = rss_mib(), time.perf_counter()
    store = open_store(args.store, in_memory=args.mode == "memory")
    env = RotationEnv(store, "train", args.arm)
    print(json.dumps({"mode": args.mode, "frames": env.num_frames,
                      "rss_mb": round(rss_mib() - base),
                      "peak_mb": round(peak_rss_mib() - base),
                      "seconds": round(time.perf_counter() - began, 1)}))


if __name__ == "__main__":
    main()
