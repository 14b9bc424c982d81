"""An experiment directory, as `daor reproduce` writes it:

    EXP/experiment.json   the manifest: store, seeds, arms, preset, variants, policies, runs
    EXP/results.csv       one row per run, policy and number of actions
    EXP/table.md          the analogue of Table 3 (daor/evaluation/table.py)
    EXP/runs/NAME/        one run directory per model (daor/run/directory.py), NAME a RunName
    EXP/trunks/ARM-sSEED/ the trunk the models of one arm and seed share (two-phase recipe):
                          a run of `trunk_run_config`, with the trunk outputs of every frame
                          of its arm and its timings.json (daor/experiments/grid.py)

Torch-free: the report reads experiments through this module.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from daor.common.atomic import write_text_atomic
from daor.common.errors import InputError
from daor.common.vocabulary import ARMS, POLICY_KEYS, VARIANT_NAMES
from daor.evaluation.table import long_rows, markdown_table, results_csv
from daor.run.directory import resolve_store, store_reference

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


#: What an experiment folder may not change from one call of `daor reproduce` to the next:
#: its runs would be of another experiment. Seeds, arms, variants and policies may grow.
FIXED = {"preset": "the preset", "overrides": "the training options (--set)",
         "base_seed": "the first seed"}


def extended_manifest(root: str | Path, asked: dict[str, Any],
                      difference: Callable[[dict[str, Any]], str | None]) -> dict[str, Any]:
    """The manifest for a call of `reproduce` that asks for `asked` in `root`: `asked` where
    the folder holds no experiment; else the folder's grid grown to hold both (the most
    seeds, every arm, variant and policy of either), so nothing there drops out. InputError,
    naming the first difference, where the folder's experiment was made from another store
    (`difference(recorded fingerprint)`, or another path where none is recorded) or with
    another preset, --set options or first seed."""
    old = read_manifest(root)
    if not old:
        return asked
    where = Path(root) / MANIFEST_NAME
    for key, what in FIXED.items():
        was, given = old.get(key, {} if key == "overrides" else 0), asked[key]
        if was != json.loads(json.dumps(given)):  # as JSON gives it back: tuples are lists
            raise InputError(f"{where}: an experiment of other {what} ({was!r}, asked "
                             f"{given!r}); give another --out, or the same options")
    if "store" in old:
        why = difference(old["store"])
        if why is not None:
            raise InputError(f"{where}: an experiment on another store ({why}); give another "
                             "--out, or its store")
    elif Path(old.get("data", "")) != Path(asked["data"]):
        raise InputError(f"{where}: an experiment on another store ({old.get('data')}); give "
                         "another --out, or its store")
    grown = dict(asked)
    grown["seeds"] = max(int(old.get("seeds", 0)), asked["seeds"])
    for key, order in (("arms", ARMS), ("variants", VARIANT_NAMES), ("policies", POLICY_KEYS)):
        either = set(old.get(key, [])) | set(asked[key])
        if either != set(asked[key]):
            grown[key] = [x for x in order if x in either] + sorted(either - set(order))
    return grown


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
