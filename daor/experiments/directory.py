"""An experiment directory, as `daor reproduce` writes it:

    EXP/experiment.json   the manifest: store, seeds, arms, preset, variants, policies, runs
    EXP/results.csv       one row per run, policy and number of actions
    EXP/table.md          the analogue of Table 3 (daor/evaluation/table.py)
    EXP/runs/NAME/        one run directory per model (daor/train/run_dir.py), NAME a RunName
    EXP/trunks/ARM-sSEED/ the trunk the models of one arm and seed share (two-phase recipe):
                          a run of `trunk_run_config`, with the trunk outputs of every frame
                          of its arm and its timings.json (daor/experiments/grid.py)

Torch-free: the report reads experiments through this module.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from daor.atomic import write_text_atomic
from daor.errors import InputError
from daor.evaluation.table import long_rows, markdown_table, results_csv
from daor.train.run_dir import resolve_store, store_reference

MANIFEST_NAME = "experiment.json"
RESULTS_NAME = "results.csv"
TABLE_NAME = "table.md"
RUNS_DIR = "runs"
TRUNKS_DIR = "trunks"


def run_path(root: str | Path, name: str) -> Path:
    """EXP/runs/NAME."""
    return Path(root) / RUNS_DIR / name


def write_manifest(root: str | Path, manifest: dict[str, Any]) -> None:
    """Write EXP/experiment.json; the store is recorded relative to EXP where it lies inside
    EXP, beside it or above it."""
    manifest = dict(manifest)
    if manifest.get("data"):
        manifest["data"] = store_reference(manifest["data"], root, root)
    write_text_atomic(Path(root) / MANIFEST_NAME, json.dumps(manifest, indent=2))


def read_manifest(root: str | Path) -> dict[str, Any]:
    """EXP/experiment.json with its store resolved ({} if there is none)."""
    path = Path(root) / MANIFEST_NAME
    if not path.exists():
        return {}
    try:
        manifest = json.loads(path.read_text())
    except ValueError as err:
        raise InputError(f"{path}: not valid JSON ({err})") from None
    if not isinstance(manifest, dict):
        return {}
    if isinstance(manifest.get("data"), str):
        manifest["data"] = resolve_store(manifest["data"], root)
    return manifest


def write_tables(root: str | Path, summaries: list[dict[str, Any]], title: str = "") -> str:
    """Write EXP/results.csv and EXP/table.md atomically; return the Markdown."""
    rows = long_rows(summaries)
    md = markdown_table(rows, title)
    write_text_atomic(Path(root) / RESULTS_NAME, results_csv(rows))
    write_text_atomic(Path(root) / TABLE_NAME, md)
    return md
