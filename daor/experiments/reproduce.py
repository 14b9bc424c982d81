"""`daor reproduce`: the paper's grid, its Table 3, resumable and scalable with Ray."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from daor.common.checks import check_threads
from daor.common.errors import InputError
from daor.common.folder_lock import folder_lock
from daor.common.output_paths import check_output_folder
from daor.common.vocabulary import ARMS, DAOR, SPLITS, VARIANT_NAMES
from daor.data.store.fingerprint import fingerprint_difference, store_fingerprint
from daor.data.store.tracks import TrackStore
from daor.experiments.directory import extended_manifest, write_manifest, write_tables
from daor.experiments.executors import run_all
from daor.experiments.grid import GRID_POLICIES, RunSpec, check_run_folder, grid


def check_grid_inputs(data: str, seeds: int, arms: list[str]) -> None:
    """Fail early, before any run starts, on options the grid cannot use."""
    if seeds < 1:
        raise InputError(f"`seeds` must be at least 1, got {seeds}")
    for arm in arms:
        if arm not in ARMS:
            raise InputError(f"unknown arm {arm!r} ({'|'.join(ARMS)})")
    with TrackStore(data) as store:
        a = store.arrays
        for arm in arms:
            for split in SPLITS:
                if not ((a.track_arm == arm) & (a.track_split == split)).any():
                    raise InputError(f"{data}: no {split} tracks for the {arm} arm")


def reproduce(
    data: str,
    out_dir: str,
    *,
    seeds: int = 1,
    arms: list[str] | None = None,
    preset_name: str = "quick",
    executor: str = "local",
    ray_address: str | None = None,
    overrides: dict[str, Any] | None = None,
    variants: tuple[str, ...] = VARIANT_NAMES,
    policies: tuple[str, ...] = GRID_POLICIES,
    progress_factory: Any = None,
    base_seed: int = 0,
    threads: int = 0,
) -> tuple[list[dict[str, Any]], str]:
    """Run the grid into `out_dir`; write results.csv and table.md; return them.

    `threads` > 0 fixes torch's CPU threads in every run: results are bit-identical from one
    executor to another only with the same thread count (a Ray task gets one CPU, so one
    thread, unless this is set).
    """
    arms = arms or list(ARMS)
    data = str(Path(data).resolve())
    check_threads(threads)
    check_grid_inputs(data, seeds, arms)
    out = check_output_folder(out_dir).resolve()
    with folder_lock(out):
        return _reproduce(data, out, seeds, arms, preset_name, executor, ray_address,
                          overrides, variants, policies, progress_factory, base_seed, threads)


def _reproduce(data: str, out: Path, seeds: int, arms: list[str], preset_name: str,
               executor: str, ray_address: str | None, overrides: dict[str, Any] | None,
               variants: tuple[str, ...], policies: tuple[str, ...], progress_factory: Any,
               base_seed: int, threads: int) -> tuple[list[dict[str, Any]], str]:
    """`reproduce`, with the experiment folder's writer lock held."""
    with TrackStore(data) as store:
        fingerprint = store_fingerprint(store)
        asked = {"data": data, "store": fingerprint, "seeds": seeds, "arms": arms,
                 "preset": preset_name, "variants": list(variants), "policies": list(policies),
                 "overrides": overrides or {}, "base_seed": base_seed}
        manifest = extended_manifest(out, asked,
                                     lambda recorded: fingerprint_difference(recorded, store))
    if manifest != asked:
        check_grid_inputs(data, manifest["seeds"], manifest["arms"])
        print(f"daor: {out} holds a larger experiment than asked; all of it is run and "
              f"tabled: seeds {manifest['seeds']}, arms {' '.join(manifest['arms'])}, "
              f"variants {' '.join(manifest['variants'])}, policies "
              f"{' '.join(manifest['policies'])}", file=sys.stderr)
    specs: list[RunSpec] = grid(
        data, str(out), manifest["seeds"], manifest["arms"], preset_name,
        tuple(manifest["variants"]), base_seed, overrides, tuple(manifest["policies"]), threads,
    )
    for spec in specs:  # before anything is written or trained
        check_run_folder(spec)
    manifest["runs"] = [s.name for s in specs]
    manifest["trunks"] = sorted({s.trunk.name for s in specs if s.trunk is not None})
    write_manifest(out, manifest)
    count = {"done": 0}

    def on_done(summary: dict[str, Any]) -> None:
        count["done"] += 1
        acc = summary.get(DAOR) or []
        print(f"[{count['done']}/{len(specs)}] {summary['name']}: DAOR accuracy "
              + " ".join(f"{100 * a:.1f}" for a in acc), flush=True)

    summaries = run_all(specs, executor, on_done, ray_address, progress_factory)
    title = f"daor reproduce: {Path(data).name}, preset {preset_name}"
    return summaries, write_tables(out, summaries, title)
