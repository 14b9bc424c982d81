"""How the cost of one model grows with the number of objects: one DN model (`daor train
--no-revisit`, the default recipe) trained and evaluated on the first N objects of a store,
for each N, with the same views per object.

    python benchmarks/growth.py STORE --objects 20 68 136 [--arm left] [--work DIR] [--json OUT]
                                [--train-args "--validation-tracks 0"]

STORE is a `paper` preset store (136 objects in families of 4; N a multiple of 4 keeps whole
families). For each N a store of the first N objects is written into `--work` (STORE itself
where N is all of them), then a training and an evaluation (DAOR, Rnd, Seq, InfoGain,
Oracle on the test split, no revisits) each run as a process of its own: wall seconds, the
summary's seconds per phase, and each process's peak resident memory (from `wait4`). The
exponent k of time ∝ N^k and memory ∝ N^k is fitted by least squares on log-log, and
the fit's value at 1,000 objects is printed. One JSON object; docs/performance.md tables it.
`--train-args` are added to each `daor train` (`"--validation-tracks 0"`: every N trains on
every track, as the paper grid's default does at 136 objects, rather than holding validation
tracks out where the full α could fit them, as `validation_rule` does at 20 and 68).
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

EVALUATE = """
import sys
from daor.evaluation.accuracy import evaluate
from daor.evaluation.trained_run import TrainedRun
evaluate(TrainedRun.load(sys.argv[1]), ["daor", "random", "sequential", "infogain", "oracle"],
         True)
"""


def first_objects(store: Path, n: int, out: Path) -> Path:
    """A store of the first `n` objects of `store` (every track of theirs), at `out`."""
    from daor.data.store.tracks import TrackArrays, TrackStore, write_store

    with TrackStore(store) as source:
        a = source.arrays
        if n >= len(a.class_names):
            return store
        tracks = np.flatnonzero(a.track_label < n)
        frames = np.flatnonzero(np.isin(a.frame_track, tracks))
        renumber = np.full(a.num_tracks, -1, dtype=np.int64)
        renumber[tracks] = np.arange(len(tracks))
        arrays = TrackArrays(
            class_names=list(a.class_names[:n]),
            frame_track=renumber[a.frame_track[frames]].astype(a.frame_track.dtype),
            frame_angle=a.frame_angle[frames], track_label=a.track_label[tracks],
            track_arm=a.track_arm[tracks], track_session=a.track_session[tracks],
            track_split=a.track_split[tracks], images=source.images(frames),
            source={**a.source, "first_objects": n})
        return write_store(out, arrays)


def training_frames(store: Path, arm: str) -> int:
    """How many training frames of `arm` the store holds."""
    from daor.data.store.tracks import TrackStore

    with TrackStore(store) as s:
        a = s.arrays
        tracks = (a.track_arm == arm) & (a.track_split == "train")
        return int(tracks[a.frame_track].sum())


def timed(argv: list[str]) -> tuple[float, float]:
    """(wall seconds, peak resident MB) of a process of its own."""
    began = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{argv[:4]} failed")
    return time.perf_counter() - began, usage.ru_maxrss / 1024


def fit(objects: list[int], values: list[float]) -> dict[str, float]:
    """The exponent k of values ∝ objects^k, and the fit's value at 1,000 objects."""
    k, c = np.polyfit(np.log(objects), np.log(values), 1)
    return {"exponent": round(float(k), 2), "at_1000": round(float(np.exp(c) * 1000**k), 1)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("store")
    p.add_argument("--objects", type=int, nargs="+", default=[20, 68, 136])
    p.add_argument("--arm", default="left")
    p.add_argument("--work", default="growth")
    p.add_argument("--json", default=None)
    p.add_argument("--train-args", default="", help="more `daor train` arguments, one string")
    args = p.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    for n in args.objects:
        store = first_objects(Path(args.store), n, work / f"first-{n}.h5")
        run = work / f"dn-{n}"
        train_s, train_mb = timed([sys.executable, "-m", "daor.cli", "train", "--data",
                                   str(store), "--out", str(run), "--no-revisit", "--arm",
                                   args.arm, "--no-progress", *shlex.split(args.train_args)])
        eval_s, eval_mb = timed([sys.executable, "-c", EVALUATE, str(run)])
        summary = json.loads((run / "summary.json").read_text())
        rows.append({"objects": n, "train_frames": training_frames(store, args.arm),
                     "train_seconds": round(train_s, 1), "train_peak_mb": round(train_mb),
                     "phase_seconds": {k: round(v, 1) for k, v in summary["seconds"].items()},
                     "evaluate_seconds": round(eval_s, 1), "evaluate_peak_mb": round(eval_mb)})
        print(json.dumps(rows[-1]), file=sys.stderr)
    objects = [r["objects"] for r in rows]
    result = {"store": args.store, "arm": args.arm, "train_args": args.train_args, "rows": rows}
    if len(rows) >= 2:
        result["fits"] = {key: fit(objects, [r[key] for r in rows]) for key in
                          ("train_seconds", "train_peak_mb", "evaluate_seconds",
                           "evaluate_peak_mb")}
    text = json.dumps(result, indent=1)
    print(text)
    if args.json:
        Path(args.json).write_text(text)


if __name__ == "__main__":
    main()
