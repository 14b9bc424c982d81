"""A run directory: the names of its files, and reading its config, summary and metrics.

    RUN/config.json          the TrainConfig (the store's path relative to RUN where it can be)
    RUN/summary.json         classes, actions, image shape, timings, the finish's numbers
    RUN/metrics.csv          one row per iteration (daor/train/metrics.py documents them)
    RUN/tb/                  the same as TensorBoard events
    RUN/checkpoint.pt        everything a resume needs (daor/run/checkpoint.py); removed
                             once the run has finished
    RUN/model.safetensors    the final weights, with the network's constructor arguments
    RUN/out_of_fold.safetensors  with `folds`: every training frame's unscaled scores from
                             the fold trunk that did not train on it, and its store index
                             (daor/train/out_of_fold.py)
    RUN/frame_outputs.safetensors  every frame of the arm the run's trunk has scored: its
                             unscaled scores and features, with the trunk's digest
                             (daor/run/frame_cache.py); shared by runs of one trunk
    RUN/model.onnx           with `daor export`: one decision step for onnxruntime
    RUN/eval/NAME.json|csv   evaluations (daor/evaluation/results.py), NAME from `eval_name`
    RUN/timings.json         where `daor reproduce` spent a run's time: train, plan, each
                             policy's evaluation (seconds)
    RUN/policies/bts/        the belief-tree-search policy of `daor plan` (daor/bts/plan.py):
                             config.json, policy.safetensors, summary.json; while it
                             runs also search.safetensors (the searched examples and the
                             search's statistics) and checkpoint.pt, which only a resume
                             reads and a finished plan removes

Everything here is torch-free, so the report and other tools can read runs without torch.
"""

from __future__ import annotations

import csv
import json
import os
import struct
from pathlib import Path
from typing import Any

from daor.common.errors import InputError, RunError, StoreError
from daor.common.vocabulary import BTS
from daor.data.store.fingerprint import fingerprint_difference
from daor.data.store.tracks import TrackStore
from daor.run.config import TrainConfig

CONFIG_NAME = "config.json"
SUMMARY_NAME = "summary.json"
METRICS_NAME = "metrics.csv"
TENSORBOARD_DIR = "tb"
CHECKPOINT_NAME = "checkpoint.pt"
WEIGHTS_NAME = "model.safetensors"
TIMINGS_NAME = "timings.json"
OUT_OF_FOLD_NAME = "out_of_fold.safetensors"  # daor/train/out_of_fold.py
OUT_OF_FOLD_FORMAT = "daor-out-of-fold"
FRAME_OUTPUTS_NAME = "frame_outputs.safetensors"  # daor/run/frame_cache.py
ONNX_NAME = "model.onnx"  # the decision step `daor export` writes (daor/model/decision.py)
EVAL_DIR = "eval"
POLICIES_DIR = "policies"
BTS_DIR = BTS  # a planned policy lives in a folder named by its key
BTS_CONFIG = CONFIG_NAME
BTS_SUMMARY = SUMMARY_NAME
BTS_CHECKPOINT = CHECKPOINT_NAME
BTS_EXAMPLES = "search.safetensors"
BTS_WEIGHTS = "policy.safetensors"
#: Key of the safetensors metadata that holds the network's constructor arguments (JSON).
NETWORK_METADATA = "network"
#: What a run folder may hold: any of them makes the folder a run that only `resume` writes to.
RUN_PARTS = (CONFIG_NAME, SUMMARY_NAME, METRICS_NAME, CHECKPOINT_NAME, WEIGHTS_NAME,
             OUT_OF_FOLD_NAME, FRAME_OUTPUTS_NAME, ONNX_NAME, TENSORBOARD_DIR, EVAL_DIR,
             POLICIES_DIR, TIMINGS_NAME)
#: Keys summary.json must hold for the run to be read.
SUMMARY_KEYS = ("classes", "actions", "image_shape")


def run_parts(run_dir: str | Path) -> list[str]:
    """The parts of a run that `run_dir` holds (empty for a new or empty folder)."""
    return [name for name in RUN_PARTS if (Path(run_dir) / name).exists()]


def require_run_dir(run_dir: str | Path) -> Path:
    """`run_dir` as a Path; RunError if it is not a directory."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RunError(f"{run_dir}: no such run directory")
    return run_dir


def store_reference(store: str | Path, folder: str | Path, home: str | Path | None = None) -> str:
    """How `folder` (a run, an experiment) records its store: relative to the folder where
    the store lies beside it, in a folder above it, or anywhere inside `home`, so that the
    two can move together; absolute otherwise."""
    store, folder = Path(store).resolve(), Path(folder).resolve()
    home = Path(home).resolve() if home is not None else None
    inside_home = home is not None and home.parent != home and home in store.parents
    if store.parent == folder or store.parent in folder.parents or inside_home:
        return os.path.relpath(store, folder)
    return str(store)


def resolve_store(reference: str, run_dir: str | Path) -> str:
    """The store a run's recorded reference points to, as an absolute path.

    A relative reference is relative to the run; where nothing lies there, a path relative to
    the working directory is used (a config written by hand may hold one).
    """
    if not reference or Path(reference).is_absolute():
        return reference
    beside = Path(run_dir) / reference
    if not beside.exists() and Path(reference).exists():
        return str(Path(reference).resolve())
    return str(beside.resolve())


def config_json(config: TrainConfig, run_dir: str | Path) -> str:
    """The config as RUN/config.json holds it: the store as `store_reference`, relative also
    where it lies inside the folder two levels up (an experiment holds EXP/runs/NAME, and
    `daor demo` its store in EXP/data)."""
    values = json.loads(config.to_json())
    if values.get("data"):
        values["data"] = store_reference(values["data"], run_dir,
                                         Path(run_dir).resolve().parent.parent)
    return json.dumps(values, indent=2, sort_keys=True)


def _read_object(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise RunError(f"{path}: unreadable ({err})") from None
    if not isinstance(data, dict):
        raise RunError(f"{path}: unreadable (not a JSON object)")
    return data


def read_config(run_dir: str | Path) -> TrainConfig:
    """The configuration a run directory was trained with, its store resolved (absolute);
    RunError if it is not a run."""
    run_dir = require_run_dir(run_dir)
    path = run_dir / CONFIG_NAME
    if not path.exists():
        raise RunError(f"{run_dir}: not a run directory (no {CONFIG_NAME})")
    values = _read_object(path)
    try:
        config = TrainConfig.from_dict(values)
        config.validate()
    except (ValueError, TypeError, InputError) as err:  # unknown keys, wrong kinds of value
        raise RunError(f"{path}: unreadable ({err})") from None
    config.data = resolve_store(config.data, run_dir)
    return config


def read_summary(run_dir: str | Path) -> dict[str, Any]:
    """RUN/summary.json (written when training finishes); RunError if there is none."""
    run_dir = require_run_dir(run_dir)
    path = run_dir / SUMMARY_NAME
    if not path.exists():
        raise RunError(f"{run_dir}: no {SUMMARY_NAME}; is it a finished training run?")
    summary = _read_object(path)
    for key in SUMMARY_KEYS:
        if not isinstance(summary.get(key), list):
            raise RunError(f"{path}: no list of {key.replace('_', ' ')}; is it a finished "
                           "training run?")
    return summary


def read_metrics(run_dir: str | Path) -> list[dict[str, str]]:
    """The rows of RUN/metrics.csv, as dicts of strings ([] if there is none)."""
    path = Path(run_dir) / METRICS_NAME
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def weights_metadata(run_dir: str | Path) -> dict[str, str]:
    """The metadata of RUN/model.safetensors, read from its header without torch."""
    path = Path(run_dir) / WEIGHTS_NAME
    if not path.exists():
        raise RunError(f"{run_dir}: holds no trained weights ({WEIGHTS_NAME}); is it finished?")
    try:
        with open(path, "rb") as f:
            (size,) = struct.unpack("<Q", f.read(8))
            header = json.loads(f.read(size))
    except (OSError, ValueError, struct.error) as err:
        raise RunError(f"{path}: unreadable weights ({type(err).__name__})") from None
    meta = header.get("__metadata__") if isinstance(header, dict) else None
    return dict(meta) if isinstance(meta, dict) else {}


def network_args(run_dir: str | Path) -> dict[str, Any]:
    """The network's constructor arguments: saved with its weights, or, for weights without
    them (rewritten by another tool), rebuilt from the
    config and the summary, or from the config and the store."""
    meta = weights_metadata(run_dir)
    if NETWORK_METADATA in meta:
        try:
            args = json.loads(meta[NETWORK_METADATA])
        except ValueError as err:
            raise RunError(f"{run_dir}: unreadable network arguments ({err})") from None
        if not isinstance(args, dict):
            raise RunError(f"{run_dir}: unreadable network arguments (not a JSON object)")
        return args
    config = read_config(run_dir)
    if (Path(run_dir) / SUMMARY_NAME).exists():
        summary = read_summary(run_dir)
        classes, shape = len(summary["classes"]), list(summary["image_shape"])
    else:
        with TrackStore(config.data) as store:
            a = store.arrays
            classes = store.num_classes
            shape = list((a.images if store.is_image_store else a.beliefs).shape[1:])
    return network_args_of(config, classes, shape, trained=True)


def network_args_of(config: TrainConfig, num_classes: int, observation_shape: list[int],
                    trained: bool = False) -> dict[str, Any]:
    """The constructor arguments of `config`'s network on a store of `num_classes` classes
    whose observations are `observation_shape` (H, W, 3 images; or beliefs): as a run builds
    it, or as it leaves it once `trained` (the value phase's heads)."""
    args = {
        "num_classes": num_classes,
        "num_actions": len(config.actions),
        "encoding": config.encoding,
        "image_size": int(observation_shape[0]) if len(observation_shape) == 3 else None,
        "dropout": config.dropout,
    }
    if trained and config.head_iterations > 0 and config.head_members != 1:
        args["head_members"] = config.head_members
    return args


def check_store_fits(run_dir: str | Path, store: TrackStore) -> None:
    """StoreError unless `store` is the one the run was trained on: its fingerprint
    (`daor/data/store/fingerprint.py`), or, for a summary without one, its classes and shape."""
    summary = read_summary(run_dir)
    recorded = summary.get("store") or {"classes": summary["classes"],
                                        "observation_shape": summary["image_shape"]}
    why = fingerprint_difference(recorded, store)
    if why is not None:
        raise StoreError(f"{store.path}: not the store {run_dir} was trained on: {why}")


def bts_dir(run_dir: str | Path) -> Path:
    """RUN/policies/bts: where `daor plan` keeps the run's BTS policy."""
    return Path(run_dir) / POLICIES_DIR / BTS_DIR


def planned(run_dir: str | Path) -> bool:
    """Whether `daor plan` has finished the run's BTS policy."""
    return (bts_dir(run_dir) / BTS_WEIGHTS).exists()


#: Table 3's actions per episode: what the grid evaluates and the report reads. An evaluation
#: of another horizon carries it in its file name, so that it never replaces the grid's.
TABLE_HORIZON = 5


def eval_name(policy: str, no_revisit: bool, split: str, horizon: int = TABLE_HORIZON) -> str:
    """File stem of an evaluation, e.g. 'daor-norevisit-test' ('daor-norevisit-h2-test'
    for a horizon of 2)."""
    other = f"-h{horizon}" if horizon != TABLE_HORIZON else ""
    return f"{policy}{'-norevisit' if no_revisit else ''}{other}-{split}"


def eval_path(run_dir: str | Path, policy: str, no_revisit: bool, split: str,
              horizon: int = TABLE_HORIZON) -> Path:
    """RUN/eval/NAME.json: where an evaluation of a run is written."""
    return Path(run_dir) / EVAL_DIR / f"{eval_name(policy, no_revisit, split, horizon)}.json"
