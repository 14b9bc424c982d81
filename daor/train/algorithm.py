"""Algorithm 1: training the network for joint label and action prediction.

Readable top to bottom. Each iteration plays a batch of interaction sequences of `moves`
moves on the training tracks of one arm. At every move t:

1. FeedForward: the image I_t and state s_{t-1} give the belief B_t, the state s_t and the
   action values Q(s_t, ·).
2. An ε-greedy action a_t (among the actions to unseen frames, in no-revisit mode) brings the
   next image I_{t+1}.
3. LookAhead: I_{t+1} and s_t give s_{t+1} and Q(s_{t+1}, ·) (no gradient, dropout off). The
   target is R(s_{t+1}) + γ max_a Q(s_{t+1}, a), with no bootstrap after the last move; R is
   the correct-label reward of eq. 11.
4. One gradient step on C_RL + C_CL (eq. 10) and the Dirichlet NLL (eq. 9). Gradients are
   routed as the paper says: ReLU3, ReLU4 and LU see only C_RL; Conv1-3, ReLU1-2 and Softmax
   see C_RL + C_CL; α sees only the likelihood of the observed beliefs.

After the last iteration the `quick` preset (not `paper`) finishes the model on tracks it
never trained on (`daor/train/calibrate.py`, `daor/train/cached_q.py`): a belief temperature
and the Dirichlet α fitted on the validation tracks, then Q-learning of the action head on
cached trunk outputs. docs/paper-mapping.md says why.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path

import torch
import torch.nn.functional as F

from daor.atomic import remove_stale_temporaries, write_text_atomic
from daor.data.store import open_store
from daor.data.validation import validation_tracks
from daor.env.reward import correct_label_reward
from daor.env.rotation import RotationEnv
from daor.errors import InputError, RunError
from daor.model.action_head import head_members
from daor.model.dirichlet import init_alpha
from daor.model.network import DAORNetwork
from daor.train.augment import augment_images
from daor.train.cached_q import HEAD_EPSILON, train_head
from daor.train.calibrate import calibrate_temperature, fit_alpha
from daor.train.checkpoint import load_checkpoint, save_checkpoint, save_weights
from daor.train.config import TrainConfig, epsilon_at
from daor.train.metrics import METRICS, MetricsLog
from daor.train.q_learning import epsilon_greedy, td_target
from daor.train.random_state import RandomState
from daor.train.run_dir import (
    CHECKPOINT_NAME,
    CONFIG_NAME,
    SUMMARY_NAME,
    config_json,
    read_config,
    read_metrics,
)


def build_network(config: TrainConfig, env: RotationEnv) -> DAORNetwork:
    """The network for `config` on `env`'s store (images or beliefs)."""
    image_size = int(env.observations.shape[1]) if env.is_image_store else None
    if env.is_image_store and env.observations.shape[1] != env.observations.shape[2]:
        raise InputError("the network needs square images")
    return DAORNetwork(
        env.num_classes, env.num_actions, config.encoding, image_size, config.dropout
    )


def build_optimizer(config: TrainConfig, net: DAORNetwork) -> torch.optim.Optimizer:
    """One optimiser; α in a group of its own with its own (constant) learning rate."""
    groups = [
        {
            "params": net.visual_parameters() + net.action_parameters(),
            "lr": config.lr,
            "weight_decay": config.weight_decay,
        }
    ]
    if net.belief_parameters():
        groups.append(
            {"params": net.belief_parameters(), "lr": config.alpha_lr, "weight_decay": 0.0}
        )
    if config.optimizer == "sgd":
        return torch.optim.SGD(groups, lr=config.lr, momentum=config.momentum, foreach=True)
    return torch.optim.Adam(groups, lr=config.lr, fused=True)


def lr_at(config: TrainConfig, iteration: int) -> float:
    """The network's learning rate: multiplied by `lr_decay` after each milestone."""
    passed = sum(1 for m in config.lr_milestones if iteration >= m)
    return config.lr * config.lr_decay**passed


def _seen(images: torch.Tensor, env: RotationEnv, config: TrainConfig,
          rng: RandomState) -> torch.Tensor:
    """The images as the trunk sees them in training: augmented where the config says so."""
    return augment_images(images, rng.augment) if config.augment and env.is_image_store else images


def drawn_frames_cl(net: DAORNetwork, env: RotationEnv, config: TrainConfig,
                     rng: RandomState) -> torch.Tensor:
    """C_CL on `batch_size` training frames drawn uniformly at random (`cl_frames` drawn).

    The episodes' frames at one move are 32 different tracks, but the next 4 moves show the
    same 32 tracks a few degrees on: as a classification batch, 5 near copies. Fresh frames
    at every move give the trunk 5 times as many different images. The visited frames then
    need no gradient, so they pass the trunk once, in eval mode, and FeedForward reuses the
    LookAhead's outputs (computed before this move's update): the same compute as before.
    """
    pick = torch.randint(env.num_frames, (config.batch_size,), generator=rng.episodes)
    pick = pick.to(env.device)
    net.train()
    _, logits, _ = net.perceive(_seen(env.observations[pick], env, config, rng))
    return F.cross_entropy(logits, env.frame_label[pick])


def train_iteration(
    net: DAORNetwork,
    env: RotationEnv,
    optimizer: torch.optim.Optimizer,
    config: TrainConfig,
    epsilon: float,
    rng: RandomState,
) -> dict[str, float]:
    """One iteration of Algorithm 1 (lines 4-20): a batch of interaction sequences."""
    b, device = config.batch_size, env.device
    env.reset(b, generator=rng.episodes)
    labels = env.labels()
    obs = env.observe()
    state = net.initial_state(b, device)
    prev_action: torch.Tensor | None = None  # the first view is seen before any action
    sums = dict.fromkeys(METRICS, 0.0)
    drawn_cl = config.cl_frames == "drawn" and env.is_image_store
    percept = None  # with drawn_cl: the trunk's outputs for obs, from the last LookAhead
    for t in range(config.moves):
        if drawn_cl:  # the trunk needs no gradient here: one eval pass per visited frame
            if percept is None:
                net.eval()
                with torch.no_grad():
                    percept = net.perceive(obs)
            log_belief, logits, features = percept  # FeedForward
        else:
            net.train()
            log_belief, logits, features = net.perceive(_seen(obs, env, config, rng))
            if not config.trunk_rl:  # C_RL then trains the head only (docs/paper-mapping.md)
                log_belief, features = log_belief.detach(), features.detach()
        out = net.step_from_belief(log_belief, logits, features, state, prev_action)
        action = epsilon_greedy(out.q.detach(), env.allowed(), epsilon, rng.policy)
        env.step(action)  # NextImage
        next_obs = env.observe()
        with torch.no_grad():  # LookAhead
            net.eval()
            percept = net.perceive(next_obs)
            look = net.step_from_belief(*percept, out.state.detach(), action)
            reward = correct_label_reward(look.label_log_posterior, labels)
            target = td_target(reward, look.q, env.allowed(), config.gamma, t == config.moves - 1)
        q_taken = out.q.gather(1, action[:, None]).squeeze(1)
        c_rl = F.mse_loss(q_taken, target)
        if drawn_cl:
            c_cl = drawn_frames_cl(net, env, config, rng)
        elif out.logits is not None:
            c_cl = F.cross_entropy(out.logits, labels)
        else:
            c_cl = q_taken.new_zeros(())
        nll = (
            net.fusion.negative_log_likelihood(out.log_belief, labels, prev_action)
            if config.encoding == "dirichlet"
            else q_taken.new_zeros(())
        )
        loss = c_rl + c_cl + nll
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if config.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(
                net.visual_parameters() + net.action_parameters(), config.grad_clip
            )
        optimizer.step()

        correct_now = out.label_log_posterior.detach().argmax(-1) == labels
        for key, value in (
            ("losses/total", loss),
            ("losses/rl", c_rl),
            ("losses/cl", c_cl),
            ("losses/dirichlet_nll", nll),
            ("train/accuracy", correct_now.float()),
            ("train/reward", reward),
            ("train/q_taken", q_taken.detach()),
        ):
            sums[key] += float(value.detach().float().mean())
        state, prev_action, obs = out.state.detach(), action, next_obs
    metrics = {k: v / config.moves for k, v in sums.items()}
    visited = env.visited.sort(dim=1).values
    metrics["train/unique_frames"] = float(
        (1 + (visited[:, 1:] != visited[:, :-1]).sum(1)).float().mean()
    )
    return metrics


def head_phase(
    net: DAORNetwork, config: TrainConfig, env: RotationEnv, rng: RandomState,
    cache: tuple[torch.Tensor, torch.Tensor] | None,
) -> dict:
    """Q-learning of `head_members` heads in turn on `env`'s cached outputs, each from
    Algorithm 1's head or from fresh weights (`head_init`); the metrics of each and their
    total episodes. Algorithm 1 trains the paper's one head; the ensemble starts here."""
    net.grow_head(config.head_members)
    ensemble, reports = net.head, []
    if cache is None:
        log_beliefs, _, features = net.perceive_frames(env.observations)
        cache = (log_beliefs, features)
    try:
        for k, member in enumerate(head_members(ensemble)):
            if config.head_init == "fresh":
                member.reinitialise(config.seed + 4_000_037 + k)
            net.head = member
            reports.append(train_head(
                net, env, config.head_iterations, config.head_batch, config.moves,
                config.gamma, config.head_lr, HEAD_EPSILON, rng,
                config.alpha_lr if config.alpha_fit == "online" else 0.0, cache,
                config.head_target, config.head_target_sync,
            ))
    finally:
        net.head = ensemble
    if len(reports) == 1:
        return reports[0]
    return {"members": reports, "episodes": sum(r["episodes"] for r in reports)}


def finish(
    net: DAORNetwork, config: TrainConfig, store, held_out, train_env: RotationEnv
) -> dict:
    """After the last iteration: calibrate, fit α and train the head (docs/paper-mapping.md).

    Each step is switched by the config (the paper preset does none) and seeded from the
    config alone, so a resumed run finishes exactly as an uninterrupted one. The validation
    frames go through the trunk once; the temperature only rescales their scores.
    """
    began = time.perf_counter()
    generator = torch.Generator().manual_seed(config.seed + 2_000_003)
    head_rng = RandomState.from_seed(config.seed + 3_000_017, seed_global=False)
    device = train_env.device
    out: dict = {"validation_tracks": [int(t) for t in held_out]}
    val_env = val_cache = None
    if len(held_out):
        val_env = RotationEnv(
            store, "train", config.arm, config.actions, config.no_revisit, device,
            only_tracks=held_out,
        )
        _, scores, features = net.perceive_frames(val_env.observations)
        out["calibration"] = calibrate_temperature(
            net, scores, val_env.frame_label, fit=config.calibrate
        )
        val_cache = (net.log_beliefs(scores), features)
    if config.encoding == "dirichlet" and config.alpha_fit == "none":
        with torch.no_grad():  # Dirichlet fusion of the calibrated beliefs is then Naive Bayes
            net.fusion.log_alpha.copy_(init_alpha(net.num_classes, net.num_actions).log())
    if config.encoding == "dirichlet" and config.alpha_fit == "validation" and val_env:
        out["alpha_fit"] = fit_alpha(
            net, val_env, val_cache[0], config.moves, config.alpha_fit_steps, generator
        )
    if config.head_iterations > 0:
        head_env, cache = train_env, None
        if config.head_split == "validation" and val_env is not None:
            head_env, cache = val_env, val_cache
        elif config.head_split == "both":
            head_env = RotationEnv(
                store, "train", config.arm, config.actions, config.no_revisit, device
            )
        out["head"] = head_phase(net, config, head_env, head_rng, cache)
    out["seconds_finish"] = time.perf_counter() - began
    return out


def _checkpoint(
    run_dir: Path, net: DAORNetwork, optimizer: torch.optim.Optimizer, rng: RandomState,
    iteration: int, finished: str | None = None,
) -> None:
    """Save the run's state; `finished` (JSON) marks the weights as finished (`finish`)."""
    payload = {
        "model": net.state_dict(),
        "optimizer": optimizer.state_dict(),
        "rng": rng.state_dict(),
        "iteration": iteration,
    }
    if finished is not None:
        payload["finished"] = finished
    save_checkpoint(run_dir, payload)


def _last_metrics(run_dir: Path) -> dict[str, float]:
    """The last row of the run's metrics.csv (also right when a resume had nothing to do)."""
    last = read_metrics(run_dir)[-1]
    return {k: float(v) for k, v in last.items() if k != "iteration"}


def _check_resumable(run_dir: Path, config: TrainConfig) -> TrainConfig:
    """The saved config, if `config` asks for the same run: the same options and the same
    store (wherever the two now lie; the run directory is where it is found)."""
    saved = read_config(run_dir)
    given = dataclasses.replace(config, data=str(Path(config.data).resolve()), out=saved.out)
    if saved != given:
        diff = [k for k in vars(given) if getattr(given, k) != getattr(saved, k)]
        raise RunError(f"{run_dir}: `resume` with other options than the run's ({diff[0]})")
    return dataclasses.replace(saved, out=config.out)


def train(
    config: TrainConfig,
    resume: bool = False,
    progress: Callable[[int, int, dict[str, float]], None] | None = None,
    tensorboard: bool = True,
) -> Path:
    """Train one model into `config.out`; return the run directory.

    With `resume`, a run interrupted at any moment carries on from its last checkpoint to
    the same weights and metrics as an uninterrupted run with the same seed (on CPU).
    """
    config.validate()
    run_dir = Path(config.out)
    device = torch.device(config.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise InputError("`device` cuda, but no CUDA device is available")
    if config.threads:
        torch.set_num_threads(config.threads)
    if resume and (run_dir / CONFIG_NAME).exists():
        config = _check_resumable(run_dir, config)
    elif run_dir.exists() and (run_dir / CHECKPOINT_NAME).exists():
        raise RunError(f"{run_dir}: already holds a run; pass `resume` or another `out`")

    store = open_store(config.data, in_memory=True)
    held_out = validation_tracks(store.arrays, config.arm, config.validation_tracks, config.seed)
    env = RotationEnv(
        store, "train", config.arm, config.actions, no_revisit=config.no_revisit, device=device,
        exclude_tracks=held_out,
    )
    rng = RandomState.from_seed(config.seed)
    net = build_network(config, env).to(device)
    optimizer = build_optimizer(config, net)
    start = 0
    finished_json = None  # set once the finish has run: a resume then does not run it again
    if resume and (run_dir / CHECKPOINT_NAME).exists():
        ckpt = load_checkpoint(run_dir, map_location=device)
        if ckpt.get("finished") is not None and config.head_iterations > 0:
            net.grow_head(config.head_members)  # the finish had grown it
        net.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        rng.load_state_dict(ckpt["rng"])
        start = int(ckpt["iteration"])
        finished_json = ckpt.get("finished")
    run_dir.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(run_dir)
    write_text_atomic(run_dir / CONFIG_NAME, config_json(config, run_dir))
    log = MetricsLog(run_dir, resume_from=start, tensorboard=tensorboard)
    began = time.perf_counter()
    try:
        for iteration in range(start, config.iterations):
            for group in optimizer.param_groups[:1]:
                group["lr"] = lr_at(config, iteration)
            epsilon = epsilon_at(config, iteration)
            metrics = train_iteration(net, env, optimizer, config, epsilon, rng)
            metrics.update({"schedule/epsilon": epsilon, "schedule/lr": lr_at(config, iteration)})
            log.log(iteration + 1, metrics)
            done = iteration + 1
            if done % config.checkpoint_every == 0 or done == config.iterations:
                _checkpoint(run_dir, net, optimizer, rng, done)
            if progress is not None:
                progress(done, config.iterations, metrics)
    finally:
        log.close()
    main_loop_seconds = time.perf_counter() - began
    if finished_json is None:
        finished = finish(net, config, store, held_out, env)
        _checkpoint(run_dir, net, optimizer, rng, config.iterations, json.dumps(finished))
    else:
        finished = json.loads(finished_json)
    save_weights(run_dir, net)
    summary = {
        "iterations": config.iterations,
        "seconds_this_session": time.perf_counter() - began,
        "seconds_iterations": main_loop_seconds,
        "images_per_iteration": config.batch_size * config.moves * 2,
        "final": _last_metrics(run_dir),
        "classes": env.class_names,
        "actions": list(env.actions),
        "image_shape": list(env.observations.shape[1:]),
        **finished,
    }
    write_text_atomic(run_dir / SUMMARY_NAME, json.dumps(summary, indent=2))
    return run_dir
