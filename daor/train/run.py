"""`train`: one model by its recipe, into a run directory, resumable at any moment.

The recipe (`TrainConfig.recipe`) trains the trunk: Algorithm 1 (`daor/train/algorithm.py`,
the paper's joint training) or the trunk phase (`daor/train/trunk_phase.py`, C_CL alone with
model selection). The value phase (`daor/train/value_phase.py`) then fits what the config asks
for on the trunk's cached outputs. A checkpoint holds the model, the optimiser, every
generator and the step: every `checkpoint_every` iterations of Algorithm 1, after the trunk
phase's last epoch and every 30 s of it, and in the fold loop; one more after the value
phase marks the run finished. So a run interrupted anywhere resumes to the same weights and
metrics as an uninterrupted one (on CPU).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path

import torch

from daor.atomic import remove_stale_temporaries, write_text_atomic
from daor.checks import check_device
from daor.data.fingerprint import store_fingerprint
from daor.data.folds import fold_kinds, frame_folds
from daor.data.store import open_store
from daor.data.validation import validation_tracks
from daor.env.rotation import RotationEnv
from daor.errors import InputError, RunError
from daor.folder_lock import folder_lock
from daor.model.network import DAORNetwork
from daor.output_paths import check_output_folder
from daor.train.algorithm import build_network, build_optimizer, run_algorithm1
from daor.train.checkpoint import (
    load_checkpoint,
    load_weights,
    read_safetensors,
    save_checkpoint,
    save_weights,
    write_safetensors,
)
from daor.train.config import ALGORITHM1, TWO_PHASE, TrainConfig, trunk_options
from daor.train.frame_cache import share_frame_outputs
from daor.train.metrics import ALGORITHM1_METRICS, TRUNK_METRICS, MetricsLog
from daor.train.out_of_fold import fold_steps, train_fold_trunks
from daor.train.random_state import RandomState
from daor.train.run_dir import (
    CHECKPOINT_NAME,
    CONFIG_NAME,
    METRICS_NAME,
    OUT_OF_FOLD_FORMAT,
    OUT_OF_FOLD_NAME,
    SUMMARY_NAME,
    TENSORBOARD_DIR,
    config_json,
    read_config,
    read_metrics,
    read_summary,
    run_parts,
)
from daor.train.trunk_phase import (
    CheckpointClock,
    TrunkSelection,
    build_trunk_optimizer,
    train_trunk,
    trunk_schedule,
)
from daor.train.value_phase import fit_values, training_frame_outputs
from daor.vocabulary import DIRICHLET_ENCODING, NB_ENCODING

Progress = Callable[[int, int, dict[str, float]], None]


def has_value_phase(config: TrainConfig) -> bool:
    """Whether anything is fitted after the trunk (the paper preset fits nothing, nor does a
    shared trunk's own run, `trunk_run_config`)."""
    fits_alpha = config.encoding == DIRICHLET_ENCODING and config.alpha_fit != "online"
    return config.calibrate or fits_alpha or config.head_iterations > 0


def trunk_run_config(config: TrainConfig, out: str | Path) -> TrainConfig:
    """The config of the run that trains the trunk `config` would train, for others to share
    (`train(..., trunk_from=out)`): the same trunk options, Naive Bayes fusion and no value
    phase, so that it trains the trunk and nothing else."""
    return dataclasses.replace(config, out=str(out), encoding=NB_ENCODING, no_revisit=False,
                               calibrate=False, head_iterations=0)


def _check_shared_trunk(trunk_dir: Path, config: TrainConfig) -> dict:
    """The summary of the finished trunk run `trunk_dir`, checked to have the trunk options
    of `config`; RunError otherwise."""
    if config.recipe != TWO_PHASE:
        raise InputError("a shared trunk needs recipe two-phase: Algorithm 1 trains the trunk "
                         "jointly with the rest")
    summary = read_summary(trunk_dir) if (trunk_dir / SUMMARY_NAME).exists() else {}
    if "trunk" not in summary:
        raise RunError(f"{trunk_dir}: not a finished trunk run")
    saved = trunk_options(read_config(trunk_dir))
    given = trunk_options(dataclasses.replace(config, data=str(Path(config.data).resolve())))
    saved["data"] = str(Path(saved["data"]).resolve())
    if saved != given:
        diff = next(k for k in given if given[k] != saved.get(k))
        raise RunError(f"{trunk_dir}: a trunk trained with other options than this run's "
                       f"({diff})")
    return summary


def _take_shared_trunk(trunk_dir: Path, summary: dict, net: DAORNetwork, run_dir: Path,
                       tensorboard: bool) -> dict:
    """Load the shared trunk's weights into `net` and give `run_dir` its log and kept frame
    outputs, so that the run is whole on its own; what the trunk phase selected."""
    weights = load_weights(trunk_dir)
    net.trunk.load_state_dict({k.removeprefix("trunk."): v for k, v in weights.items()
                               if k.startswith("trunk.")})
    write_text_atomic(run_dir / METRICS_NAME, (trunk_dir / METRICS_NAME).read_text())
    if tensorboard and (trunk_dir / TENSORBOARD_DIR).is_dir():
        shutil.copytree(trunk_dir / TENSORBOARD_DIR, run_dir / TENSORBOARD_DIR,
                        dirs_exist_ok=True)
    share_frame_outputs(trunk_dir, run_dir)
    reference = os.path.relpath(trunk_dir.resolve(), run_dir.resolve())
    return {**summary["trunk"], "shared_from": reference,
            "shared_seconds": summary["seconds"]["trunk"]}


def _shared_out_of_fold(trunk_dir: Path) -> tuple[torch.Tensor, torch.Tensor]:
    """(store frames, out-of-fold unscaled scores) of the shared trunk's fold trunks."""
    _, tensors = read_safetensors(trunk_dir / OUT_OF_FOLD_NAME)
    return tensors["global_frame"], tensors["scores"]


def _checkpoint(run_dir: Path, net: DAORNetwork, optimizer: torch.optim.Optimizer | None,
                rng: RandomState, step: int, selection: TrunkSelection | None = None,
                finished: str | None = None, folds: dict | None = None) -> None:
    """Save the run's state after `step` steps of its recipe; `finished` (JSON) marks the
    weights as final, `selection` is the trunk phase's best epoch so far, `folds` where the
    fold loop stands."""
    payload = {"model": net.state_dict(),
               "optimizer": {} if optimizer is None else optimizer.state_dict(),
               "rng": rng.state_dict(), "iteration": step}
    if selection is not None:
        payload["selection"] = selection.state_dict(net.trunk)
    if folds is not None:
        payload["folds"] = folds
    if finished is not None:
        payload["finished"] = finished
    save_checkpoint(run_dir, payload)


def _last_metrics(run_dir: Path) -> dict[str, float]:
    """The last row of the run's metrics.csv (also right when a resume had nothing to do)."""
    rows = read_metrics(run_dir)
    return {k: float(v) for k, v in rows[-1].items() if k != "iteration"} if rows else {}


def check_same_run(run_dir: Path, config: TrainConfig) -> TrainConfig:
    """The saved config, if `config` asks for the same run: the same options and the same
    store (wherever the two now lie; the run directory is where it is found)."""
    saved = read_config(run_dir)
    given = dataclasses.replace(config, data=str(Path(config.data).resolve()), out=saved.out)
    if saved != given:
        diff = [k for k in vars(given) if getattr(given, k) != getattr(saved, k)]
        raise RunError(f"{run_dir}: holds a run of other options than those given ({diff[0]})")
    return dataclasses.replace(saved, out=config.out)


def progress_total(config: TrainConfig, env: RotationEnv) -> int:
    """Steps the progress callback counts: iterations, or trunk steps over all epochs."""
    if config.recipe == ALGORITHM1:
        return config.iterations
    return trunk_schedule(config, env, env.num_classes).steps


def train(
    config: TrainConfig,
    resume: bool = False,
    progress: Progress | None = None,
    tensorboard: bool = True,
    trunk_from: str | Path | None = None,
) -> Path:
    """Train one model into `config.out`; return the run directory.

    With `resume`, a run interrupted at any moment carries on from its last checkpoint to
    the same weights and metrics as an uninterrupted run with the same seed (on CPU).
    `progress(done, total, metrics)` is called after every step of the trunk. `trunk_from`:
    a finished run of `trunk_run_config` with this run's trunk options, whose trunk (and
    fold trunks) this run takes instead of training its own; the run is then as it would
    have been had it trained them, and holds all it needs.
    """
    config.validate()
    run_dir = check_output_folder(config.out)
    device = torch.device(check_device(config.device))
    if config.threads:
        torch.set_num_threads(config.threads)
    shared = None if trunk_from is None else Path(trunk_from)
    with folder_lock(run_dir):
        return _train(config, run_dir, device, resume, progress, tensorboard, shared)


def _train(config: TrainConfig, run_dir: Path, device: torch.device, resume: bool,
           progress: Progress | None, tensorboard: bool, shared: Path | None) -> Path:
    """`train`, with the run directory's writer lock held."""
    if resume and (run_dir / CONFIG_NAME).exists():
        config = check_same_run(run_dir, config)
    elif parts := run_parts(run_dir):
        raise RunError(f"{run_dir}: already holds a run ({parts[0]}); pass `resume` or "
                       "another `out`")
    shared_summary = None if shared is None else _check_shared_trunk(shared, config)

    store = open_store(config.data, in_memory=True)
    held_out = validation_tracks(store.arrays, config.arm, config.validation_tracks, config.seed)
    env = RotationEnv(
        store, "train", config.arm, config.actions, no_revisit=config.no_revisit, device=device,
        exclude_tracks=held_out,
    )
    val_env = None
    if len(held_out) and config.recipe != ALGORITHM1:
        val_env = RotationEnv(store, "train", config.arm, config.actions, config.no_revisit,
                              device, only_tracks=held_out)
    rng = RandomState.from_seed(config.seed)
    net = build_network(config, env).to(device)
    fold = store_fold = None
    if config.folds:
        if net.trunk is None:
            raise InputError("`folds` needs an image store: a belief store has no trunk")
        store_fold = frame_folds(store.arrays, config.arm, config.folds, config.seed, held_out)
        fold = torch.as_tensor(store_fold, device=device)[env.global_frame]
    algorithm1 = config.recipe == ALGORITHM1
    optimizer = build_optimizer(config, net) if algorithm1 else (
        build_trunk_optimizer(config, net) if net.trunk is not None else None)
    start, finished_json, selection, fold_state = 0, None, TrunkSelection(), None
    if resume and (run_dir / CHECKPOINT_NAME).exists():
        ckpt = load_checkpoint(run_dir, map_location=device)
        finished_json = ckpt.get("finished")
        if finished_json is not None and config.head_iterations > 0:
            net.replace_head(config.head_members)  # the value phase had replaced it
        net.load_state_dict(ckpt["model"])
        if optimizer is not None:
            optimizer.load_state_dict(ckpt["optimizer"])
        rng.load_state_dict(ckpt["rng"])
        start = int(ckpt["iteration"])
        if "selection" in ckpt:
            selection = TrunkSelection.from_state(ckpt["selection"], net.trunk)
        fold_state = ckpt.get("folds")
    run_dir.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(run_dir)
    write_text_atomic(run_dir / CONFIG_NAME, config_json(config, run_dir))
    log = None if shared is not None else MetricsLog(
        run_dir, ALGORITHM1_METRICS if algorithm1 else TRUNK_METRICS, resume_from=start,
        tensorboard=tensorboard)
    trunk_steps = progress_total(config, env)
    total = trunk_steps + (0 if fold is None else fold_steps(config, env, fold, env.num_classes))
    began = time.perf_counter()
    trunk: dict | None = None
    try:
        if algorithm1:
            def end_of_iteration(done: int, metrics: dict[str, float]) -> None:
                log.log(done, metrics)
                if done % config.checkpoint_every == 0 or done == config.iterations:
                    _checkpoint(run_dir, net, optimizer, rng, done)
                if progress is not None:
                    progress(done, total, metrics)

            run_algorithm1(net, env, optimizer, config, rng, start, end_of_iteration)
        elif shared is not None and finished_json is None:
            if net.trunk is None:
                raise InputError("a shared trunk needs an image store: a belief store has none")
            trunk = _take_shared_trunk(shared, shared_summary, net, run_dir, tensorboard)
        elif net.trunk is not None and finished_json is None:
            clock = CheckpointClock()

            def end_of_epoch(done: int, metrics: dict[str, float],
                             kept: TrunkSelection, last: bool) -> None:
                log.log(done, metrics)
                if clock.due(last):
                    _checkpoint(run_dir, net, optimizer, rng, done, kept)

            def on_step(done: int, loss: float) -> None:
                if progress is not None:
                    progress(done, total, {"losses/cl": loss})

            trunk = train_trunk(net, env, val_env, optimizer, config, rng, start, selection,
                                end_of_epoch, on_step)
    finally:
        if log is not None:
            log.close()
    trunk_seconds = time.perf_counter() - began
    if finished_json is None:
        finished: dict = {"recipe": config.recipe}
        if trunk is not None:
            finished["trunk"] = trunk
        folds_began = time.perf_counter()
        out_of_fold = None
        if fold is not None and shared is not None:
            out_of_fold = _shared_out_of_fold(shared)
            finished["out_of_fold"] = shared_summary["out_of_fold"]
        elif fold is not None:
            def save_folds(state: dict) -> None:
                _checkpoint(run_dir, net, optimizer, rng, _steps_done(config, env), selection,
                            folds=state)

            def on_fold_step(done: int, loss: float) -> None:
                if progress is not None:
                    progress(trunk_steps + done, total, {"losses/cl": loss})

            table, finished["out_of_fold"] = train_fold_trunks(
                lambda: build_network(config, env).to(device), env, val_env, fold, config,
                fold_state, save_folds, on_fold_step)
            finished["out_of_fold"].update(fold_kinds(store.arrays, store_fold, config.folds))
            out_of_fold = (env.global_frame, table)
            finished["folds_seconds"] = time.perf_counter() - folds_began
        values_began = time.perf_counter()
        if has_value_phase(config):
            fitted, out_of_fold = fit_values(net, config, store, held_out, device,
                                             selection.validation_outputs, out_of_fold, run_dir)
            finished.update(fitted)
        elif trunk is not None:  # a trunk to share: its training frames' outputs, kept
            training_frame_outputs(net, config, store, held_out, device,
                                   selection.validation_outputs, run_dir)
        finished["value_phase_seconds"] = time.perf_counter() - values_began
        if out_of_fold is not None:
            write_safetensors(run_dir / OUT_OF_FOLD_NAME,
                              {"global_frame": out_of_fold[0].cpu(),
                               "scores": out_of_fold[1].cpu().contiguous()},
                              {"format": OUT_OF_FOLD_FORMAT, "folds": str(config.folds)})
        _checkpoint(run_dir, net, optimizer, rng, _steps_done(config, env),
                    finished=json.dumps(finished))
    else:
        finished = json.loads(finished_json)
    save_weights(run_dir, net)
    summary = {
        **finished,
        "final": _last_metrics(run_dir),
        "classes": env.class_names,
        "actions": list(env.actions),
        "image_shape": list(env.observations.shape[1:]),
        "store": store_fingerprint(store),
        "seconds": {"trunk": trunk_seconds, "folds": finished.get("folds_seconds", 0.0),
                    "values": finished["value_phase_seconds"],
                    "total": time.perf_counter() - began},
    }
    write_text_atomic(run_dir / SUMMARY_NAME, json.dumps(summary, indent=2))
    return run_dir


def _steps_done(config: TrainConfig, env: RotationEnv) -> int:
    """The recipe's step count once the trunk is trained (iterations, or trunk epochs)."""
    if config.recipe == ALGORITHM1:
        return config.iterations
    return trunk_schedule(config, env, env.num_classes).epochs
