"""Planning a run's BTS policy: belief tree search on its training tracks, distilled into a
recurrent policy (Malmir & Cottrell, "Belief Tree Search for Active Object Recognition", IROS 2017).

1. The trained run's network gives every training frame's belief once (the trunk runs once
   per frame). From every training start frame, `daor.bts.search.search` expands
   the tree of action sequences to `depth`, under the run's action set and revisit rule,
   with the true label known: each node's best next action is a target.
2. A GRU (`daor.bts.policy`) reads the label posterior after each view and the
   action that led to it, and is trained by cross-entropy over the allowed actions to pick
   the searched best actions: at every node of each start's best path, and at `off_path`
   other nodes per level, so that it also sees states its own mistakes lead to. Where
   several actions tie for the best value (frequent: ±1 rewards, saturated posteriors), the
   target is the set of them, and the loss is −log P(policy picks one of them).

Everything goes into RUN/policies/bts/ (file names in `daor.run.directory`): the searched
examples and their statistics, a checkpoint, the policy's weights with its constructor
arguments, its config and a summary. Like `daor train`, an interrupted plan resumes: a
finished search is not redone, and training carries on from its last checkpoint to the same
weights as an uninterrupted run (on CPU).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from daor.bts.policy import RecurrentPolicyNet
from daor.bts.search import (
    OBJECTIVES,
    SearchResult,
    beam_width,
    best_child,
    search,
    top_per_start,
)
from daor.common.atomic import write_text_atomic
from daor.common.errors import InputError, RunError
from daor.common.options import check_fields, from_values, option
from daor.data.store.tracks import open_store
from daor.env.frame_index import positions
from daor.env.rotation import RotationEnv
from daor.model.network import DAORNetwork
from daor.run.checkpoint import load_checkpoint, save_checkpoint
from daor.run.config import BELIEF_SOURCES, OUT_OF_FOLD, TrainConfig
from daor.run.directory import (
    BTS_CHECKPOINT,
    BTS_CONFIG,
    BTS_EXAMPLES,
    BTS_SUMMARY,
    BTS_WEIGHTS,
    NETWORK_METADATA,
    OUT_OF_FOLD_FORMAT,
    OUT_OF_FOLD_NAME,
    bts_dir,
    check_store_fits,
    read_config,
)
from daor.run.frame_cache import frame_beliefs
from daor.run.resume import writing
from daor.run.weights import load_network, read_safetensors, write_safetensors

PLAN_FORMAT = "daor-bts"
PLAN_TRACKS = ("train", "validation")


@dataclass
class PlanConfig:
    """The search and the training of the recurrent policy. Field docs are the CLI's help."""

    depth: int = option(5, None, "actions per searched sequence", minimum=1)
    budget: int = option(4000, None, "nodes expanded per start: exhaustive while H^k fits, "
                         "then a beam", minimum=1)
    objective: str = option("reward", None, "value of a sequence: eq. 11 summed with γ "
                            "(reward) or the true label's log posterior summed with γ "
                            "(posterior)", choices=OBJECTIVES)
    tracks: str = option("train", None, "tracks searched: the whole training split (train), "
                         "or only the run's validation tracks, which Algorithm 1 did not "
                         "train on (validation)", choices=PLAN_TRACKS)
    beliefs: str = option("in_fold", None, "beliefs searched: the run's trunk's on its own "
                          "training tracks (in_fold), or the run's out-of-fold table "
                          "(out_of_fold: each frame scored by a fold trunk that did not train "
                          "on it; needs a run trained with folds)", choices=BELIEF_SOURCES)
    off_path: int = option(8, None, "nodes off the best path per start and level to imitate",
                           minimum=0)
    hidden: int = option(64, None, "GRU hidden units", minimum=1)
    iterations: int = option(400, None, "Adam steps of the policy", minimum=1)
    batch_size: int = option(256, None, "examples per step", minimum=1)
    lr: float = option(3e-3, None, "Adam learning rate of the policy")
    seed: int = option(0, None, "fixes every random choice of the plan")
    max_starts: int = option(4096, None, "starts searched at most: every frame of the tracks, "
                             "or every k-th frame in store order where there are more "
                             "(neighbouring frames of a track are near copies)", minimum=1)
    chunk: int = option(128, None, "starts searched at once, at most (fewer where their "
                        "states would pass 512 MiB a level)", minimum=1)
    checkpoint_every: int = option(100, None, "steps between checkpoints", minimum=1)

    def validate(self) -> None:
        check_fields(self)
        if not self.lr > 0:
            raise InputError(f"`lr` must be positive, got {self.lr}")

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> PlanConfig:
        return from_values(cls, values, "plan")


@dataclass
class Examples:
    """Searched nodes to imitate: the path to each (posteriors and actions) and its targets."""

    log_posterior: torch.Tensor  # (M, D, C) along the path, zero-padded after `length`
    prev_action: torch.Tensor  # (M, D) the action before each view (-1: first view, padding)
    length: torch.Tensor  # (M,) views on the path (node level + 1)
    allowed: torch.Tensor  # (M, H) actions allowed at the node
    optimal: torch.Tensor  # (M, H) the actions of the best searched value

    def tensors(self) -> dict[str, torch.Tensor]:
        return {f.name: getattr(self, f.name).contiguous() for f in dataclasses.fields(self)}


def fuse_with(net: DAORNetwork) -> Callable:
    """The network's belief fusion as the search's `fuse`."""
    def fuse(state, log_belief, action):
        new = net.fusion.update(state, log_belief, action)
        return new, net.fusion.label_log_posterior(new)

    return fuse


def _path(result: SearchResult, level: int, nodes: torch.Tensor, depth: int,
          classes: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(posteriors (n, D, C), previous actions (n, D)) along the paths to `nodes` of `level`."""
    n = nodes.shape[0]
    posts = torch.zeros(n, depth, classes)
    prev = torch.full((n, depth), -1, dtype=torch.long)
    for k in range(level, -1, -1):
        lv = result.levels[k]
        posts[:, k] = lv.log_posterior[nodes]
        prev[:, k] = lv.action[nodes]
        nodes = lv.parent[nodes]
    return posts, prev


def examples_of(result: SearchResult, off_path: int, generator: torch.Generator) -> Examples:
    """The nodes to imitate: every internal node on a best path, and up to `off_path` random
    others per start and level (nodes whose children were all pruned have no target)."""
    depth = len(result.levels) - 1
    classes = result.levels[0].log_posterior.shape[1]
    parts: list[tuple] = []
    on_path = torch.arange(result.levels[0].start.shape[0])
    for k in range(depth):
        lv = result.levels[k]
        chosen = torch.zeros(lv.start.shape[0], dtype=torch.bool)
        chosen[on_path] = True
        if off_path:
            key = torch.rand(lv.start.shape[0], generator=generator)
            key[chosen | (lv.best < 0)] = -1.0  # not drawn again, and never without a target
            extra = top_per_start(lv.start, key, off_path)
            chosen[extra[key[extra] >= 0]] = True
        nodes = torch.nonzero(chosen & (lv.best >= 0)).squeeze(1)
        posts, prev = _path(result, k, nodes, depth, classes)
        parts.append((posts, prev, torch.full((nodes.shape[0],), k + 1), lv.allowed[nodes],
                      lv.optimal[nodes]))
        on_path = best_child(lv, result.levels[k + 1])[on_path]  # the best path goes on
    return Examples(*(torch.cat([p[i] for p in parts]) for i in range(5)))


def search_starts(frames: int, max_starts: int) -> torch.Tensor:
    """The local frames a plan searches from: all `frames`, or every k-th (k the smallest
    that leaves at most `max_starts`)."""
    stride = max(1, -(-frames // max_starts))
    return torch.arange(0, frames, stride)


#: The most bytes the states of one level of one chunk of searches may take: a level of a
#: chunk holds up to chunk × beam × H nodes, each with the fusion's state (C × H floats for
#: Dirichlet fusion; 1,360 at the paper's 136 classes), and every level is kept for the
#: back-up.
LEVEL_STATE_BYTES = 512 * 2**20


def search_chunk(chunk: int, beam: int, actions: int, state_dim: int) -> int:
    """Starts searched at once: `chunk`, or fewer where one level's states would pass
    LEVEL_STATE_BYTES (the `paper` store's Dirichlet runs; a `small` run keeps 128)."""
    per_start = 4 * beam * actions * state_dim
    return max(1, min(chunk, LEVEL_STATE_BYTES // per_start))


def run_search(net: DAORNetwork, env: RotationEnv, config: PlanConfig, gamma: float,
               log_beliefs: torch.Tensor) -> tuple[Examples, dict[str, Any]]:
    """Search from every frame of `env`, or from every k-th where it has more than
    `max_starts` (`search_starts`); the examples and the search's statistics."""
    h = env.num_actions
    beam = beam_width(config.depth, h, config.budget)
    exhaustive = h ** config.depth <= beam * h
    generator = torch.Generator().manual_seed(config.seed)
    fuse = fuse_with(net)
    init = net.initial_state(1)
    parts, correct, nodes = [], torch.zeros(config.depth + 1), 0
    began = time.perf_counter()
    every = search_starts(env.num_frames, config.max_starts)
    chunk = search_chunk(config.chunk, beam if not exhaustive else h ** config.depth // h, h,
                         net.fusion.state_dim)
    with torch.no_grad():
        for lo in range(0, len(every), chunk):
            starts = every[lo : lo + chunk]
            result = search(fuse, init, log_beliefs, env.next_frame, env.frame_label, starts,
                            config.depth, gamma, config.objective, env.no_revisit,
                            None if exhaustive else beam)
            nodes += result.nodes
            _, posts = result.best_sequence()
            correct += (posts.argmax(-1) == env.frame_label[starts][:, None]).float().sum(0)
            parts.append(examples_of(result, config.off_path, generator))
    seconds = time.perf_counter() - began
    examples = Examples(*(torch.cat([getattr(p, f.name) for p in parts])
                          for f in dataclasses.fields(Examples)))
    stats = {
        "frames": env.num_frames, "starts": len(every), "nodes": nodes,
        "nodes_per_start": nodes / len(every),
        "beam": None if exhaustive else beam, "search_seconds": seconds,
        "nodes_per_second": nodes / max(seconds, 1e-9), "examples": int(examples.optimal.shape[0]),
        "tied_share": float((examples.optimal.sum(1) > 1).float().mean()),
        # the searched best path, with the true label: an upper reference on these tracks
        "search_accuracy": (correct / len(every)).tolist(),
    }
    return examples, stats


def _loss(net: RecurrentPolicyNet, ex: Examples, index: torch.Tensor) -> tuple[torch.Tensor, float]:
    """−log P(the policy picks an optimal action) at each example's node (its last view), and
    the share of nodes where its pick is optimal."""
    scores, _ = net(ex.log_posterior[index], ex.prev_action[index])
    last = scores[torch.arange(index.shape[0]), ex.length[index] - 1]
    last = last.masked_fill(~ex.allowed[index], -1e9)
    optimal = ex.optimal[index]
    loss = (last.logsumexp(-1) - last.masked_fill(~optimal, -1e9).logsumexp(-1)).mean()
    picked = optimal[torch.arange(index.shape[0]), last.argmax(-1)]
    return loss, float(picked.float().mean())


def _save_examples(path: Path, examples: Examples, stats: dict[str, Any],
                   config: PlanConfig) -> None:
    meta = {"format": PLAN_FORMAT, "stats": json.dumps(stats),
            "config": json.dumps(dataclasses.asdict(config), sort_keys=True)}
    write_safetensors(path, examples.tensors(), meta)


def _load_examples(path: Path) -> tuple[Examples, dict[str, Any], dict[str, Any]]:
    try:
        meta, tensors = read_safetensors(path)
        examples = Examples(**tensors)
        return examples, json.loads(meta["stats"]), json.loads(meta["config"])
    except Exception as err:  # damaged file: any of many exception types
        raise RunError(f"{path}: unreadable search results ({type(err).__name__})") from None


def out_of_fold_log_beliefs(run_dir: Path, net: DAORNetwork, env: RotationEnv) -> torch.Tensor:
    """(N, C) log beliefs of `env`'s frames from the run's out-of-fold table, at the run's
    temperature."""
    path = run_dir / OUT_OF_FOLD_NAME
    try:
        meta, tensors = read_safetensors(path)
        global_frame, scores = tensors["global_frame"], tensors["scores"]
    except Exception as err:  # damaged file: any of many exception types
        raise RunError(f"{path}: unreadable out-of-fold beliefs ({type(err).__name__})") from None
    if meta.get("format") != OUT_OF_FOLD_FORMAT:
        raise RunError(f"{path}: not a table of out-of-fold beliefs")
    picked = positions(global_frame, env.global_frame.cpu())
    if (picked < 0).any():
        raise RunError(f"{path}: has no beliefs for some of the searched frames")
    with torch.no_grad():
        return net.log_beliefs(scores[picked])


def plan(run_dir: str | Path, config: PlanConfig | None = None, resume: bool = False,
         progress: Callable[[int, int, dict[str, float]], None] | None = None,
         network: DAORNetwork | None = None,
         training: tuple[RotationEnv, torch.Tensor] | None = None) -> Path:
    """Search on the run's training split and train its BTS policy; return RUN/policies/bts.

    With `resume`, an interrupted plan carries on; without it, a finished or started plan of
    the run is an error. `network` and `training` (the run's arm's training split, with its
    per-frame log beliefs, from a store checked to be the run's): where the caller has them
    (`daor.experiments.planning`), so that neither the network nor the store is read again.
    """
    config = config or PlanConfig()
    config.validate()
    run_dir = Path(run_dir)
    run_config = read_config(run_dir)
    net = load_network(run_dir) if network is None else network
    if config.beliefs == OUT_OF_FOLD and not (run_dir / OUT_OF_FOLD_NAME).exists():
        raise InputError(f"{run_dir}: no out-of-fold beliefs ({OUT_OF_FOLD_NAME}); train the "
                         "run with `folds` of at least 2")
    out = bts_dir(run_dir)
    with writing(out, config, resume, lambda: _plan_parts(out), lambda: _saved_plan(out),
                 "plan", "pass `resume` to carry it on", lock=run_dir) as config:
        return _plan(run_dir, run_config, net, config, progress, training)


def _plan_parts(out: Path) -> list[str]:
    """What of a plan `out` holds (empty for a new plan)."""
    return sorted(p.name for p in out.iterdir()) if out.is_dir() else []


def _saved_plan(out: Path) -> PlanConfig | None:
    """The config the plan in `out` was started with (None: none yet)."""
    path = out / BTS_CONFIG
    return PlanConfig.from_dict(json.loads(path.read_text())) if path.exists() else None


def _searched(run_dir: Path, run_config: TrainConfig, net: DAORNetwork, config: PlanConfig,
              training: tuple[RotationEnv, torch.Tensor] | None,
              ) -> tuple[RotationEnv, torch.Tensor]:
    """(the environment of the searched tracks, their per-frame log beliefs): `training`
    where it is what is searched, else from the run's store, checked to be the one it was
    trained on."""
    if training is not None and config.tracks == "train" and config.beliefs != OUT_OF_FOLD:
        return training
    store = open_store(run_config.data)  # the arm's frames are read, not the store
    check_store_fits(run_dir, store)
    held_out, _ = run_config.validation_split(store.arrays)
    if config.tracks == "validation" and held_out.size == 0:
        raise InputError(f"{run_dir}: the run held out no validation tracks to search")
    env = RotationEnv(store, "train", run_config.arm, run_config.actions, run_config.no_revisit,
                      only_tracks=held_out if config.tracks == "validation" else None)
    if config.beliefs == OUT_OF_FOLD:
        return env, out_of_fold_log_beliefs(run_dir, net, env)
    return env, frame_beliefs(net, env, run_dir)[0]


def _plan(run_dir: Path, run_config: TrainConfig, net: DAORNetwork, config: PlanConfig,
          progress: Callable[[int, int, dict[str, float]], None] | None,
          training: tuple[RotationEnv, torch.Tensor] | None) -> Path:
    """`plan`, with the run directory's writer lock held and the plan checked to carry on
    (or start) in RUN/policies/bts."""
    out = bts_dir(run_dir)
    if plan_finished(out):  # a resume of a finished plan: nothing left to do
        return out
    searched = None  # what is needed is read before anything is written
    if not (out / BTS_EXAMPLES).exists():
        searched = _searched(run_dir, run_config, net, config, training)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / BTS_CONFIG, json.dumps(dataclasses.asdict(config), indent=2,
                                                   sort_keys=True))
    if searched is None:
        examples, stats, _ = _load_examples(out / BTS_EXAMPLES)
    else:
        examples, stats = run_search(net, searched[0], config, run_config.gamma, searched[1])
        _save_examples(out / BTS_EXAMPLES, examples, stats, config)
    with torch.random.fork_rng(devices=[]):  # the policy's first weights, from the seed alone
        torch.manual_seed(config.seed)
        policy = RecurrentPolicyNet(net.num_classes, net.num_actions, config.hidden)
    optimizer = torch.optim.Adam(policy.parameters(), lr=config.lr)
    generator = torch.Generator().manual_seed(config.seed)
    start = 0
    if (out / BTS_CHECKPOINT).exists():  # `writing` let only a resume reach a started plan
        ckpt = load_checkpoint(out)
        policy.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        generator.set_state(ckpt["generator"])
        start = int(ckpt["iteration"])
    began, metrics = time.perf_counter(), {"loss": float("nan"), "accuracy": float("nan")}
    m = examples.optimal.shape[0]
    policy.train()
    for i in range(start, config.iterations):
        index = torch.randint(m, (min(config.batch_size, m),), generator=generator)
        loss, acc = _loss(policy, examples, index)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        metrics = {"loss": float(loss.detach()), "accuracy": acc}
        done = i + 1
        if done % config.checkpoint_every == 0 or done == config.iterations:
            save_checkpoint(out, {"model": policy.state_dict(),
                                  "optimizer": optimizer.state_dict(),
                                  "generator": generator.get_state(), "iteration": done})
        if progress is not None:
            progress(done, config.iterations, metrics)
    policy.eval()
    with torch.no_grad():
        every = torch.arange(m)
        _, imitation = _loss(policy, examples, every)
    write_safetensors(out / BTS_WEIGHTS, policy.state_dict(),
                      {"format": PLAN_FORMAT,
                       NETWORK_METADATA: json.dumps(policy.constructor_args, sort_keys=True)})
    summary = {**stats, "train_seconds_this_session": time.perf_counter() - began,
               "final_loss": metrics["loss"], "imitation_accuracy": imitation}
    write_text_atomic(out / BTS_SUMMARY, json.dumps(summary, indent=2))
    for name in (BTS_EXAMPLES, BTS_CHECKPOINT):  # only a resume reads them (402 MB a
        (out / name).unlink(missing_ok=True)     # paper-scale Dirichlet model's examples)
    return out


def plan_finished(out: Path) -> bool:
    """Whether the plan in `out` is done: its policy's weights and summary are written (the
    summary last)."""
    return (out / BTS_WEIGHTS).exists() and (out / BTS_SUMMARY).exists()
