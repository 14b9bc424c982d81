"""Every frame through the trunk once: RUN/frame_outputs.safetensors.

A frame's unscaled class scores and ReLU2 features depend on the frame and the trunk's
weights alone, not on the temperature, α or the action heads. So a run keeps them, for every
frame of its arm it has put through its trunk, in one file with a digest of the trunk's
weights: the value phase writes its training frames' (temperature, α, heads), the first
evaluation adds the test frames', and every later reader (each policy's evaluation, the BTS
plan, InfoGain's class model, the live evaluation) reads them from there. A file whose digest
is not the run's trunk's is not read: its frames are computed again and the file replaced.
Runs that share a trunk (`daor reproduce`) share its file, linked where the file system
allows it (the file is only ever replaced, never changed in place).

Scores are kept unscaled, so `DAORNetwork.log_beliefs` (the run's temperature) turns them
into the beliefs it fuses.
"""

from __future__ import annotations

import logging
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import torch

from daor.common.atomic import is_read_only
from daor.env.frame_index import positions
from daor.model.network import FORWARD_BATCH, DAORNetwork, weights_digest
from daor.run.directory import FRAME_OUTPUTS_NAME
from daor.run.weights import read_safetensors, write_safetensors

FRAME_OUTPUTS_FORMAT = "daor-frame-outputs"
log = logging.getLogger(__name__)
_SAID_READ_ONLY: set[str] = set()  # run folders whose read-only note was given


def trunk_digest(net: DAORNetwork) -> str:
    """SHA-256 of the trunk's weights ("" for a network without one)."""
    return "" if net.trunk is None else weights_digest(net.trunk)


@dataclass
class FrameOutputs:
    """Trunk outputs of some store frames, sorted by store frame index."""

    global_frame: torch.Tensor  # (N,) long, ascending
    scores: torch.Tensor  # (N, C) unscaled class scores
    features: torch.Tensor  # (N, F)

    def rows(self, frames: torch.Tensor) -> torch.Tensor:
        """Row of each store frame in `frames` (-1 where this holds none)."""
        return positions(self.global_frame, frames.cpu())

    def merged(self, frames: torch.Tensor, scores: torch.Tensor,
               features: torch.Tensor) -> FrameOutputs:
        """These rows and the given ones (frames not yet held), sorted by frame."""
        g = torch.cat([self.global_frame, frames.cpu()])
        order = torch.argsort(g)
        return FrameOutputs(g[order], torch.cat([self.scores, scores.cpu()])[order],
                            torch.cat([self.features, features.cpu()])[order])


def read_frame_outputs(run_dir: str | Path, digest: str) -> FrameOutputs | None:
    """The run's kept outputs, where the file exists, is readable and was made by the trunk
    of `digest`; else None (the caller computes them again)."""
    path = Path(run_dir) / FRAME_OUTPUTS_NAME
    if not digest or not path.exists():
        return None
    try:
        meta, t = read_safetensors(path)
    except Exception:  # a damaged cache is only a slower evaluation: it is replaced
        return None
    if meta.get("format") != FRAME_OUTPUTS_FORMAT or meta.get("trunk") != digest:
        return None
    if not {"global_frame", "scores", "features"} <= set(t):
        return None
    return FrameOutputs(t["global_frame"].long(), t["scores"], t["features"])


def write_frame_outputs(run_dir: str | Path, outputs: FrameOutputs, digest: str) -> None:
    """Replace the run's kept outputs, atomically."""
    write_safetensors(Path(run_dir) / FRAME_OUTPUTS_NAME,
                      {"global_frame": outputs.global_frame, "scores": outputs.scores,
                       "features": outputs.features},
                      {"format": FRAME_OUTPUTS_FORMAT, "trunk": digest})


class _Frames(Protocol):
    """What is read of an environment here: its observations, store frames and device."""

    observations: torch.Tensor
    global_frame: torch.Tensor
    device: torch.device


def frame_outputs(net: DAORNetwork, env: _Frames, run_dir: str | Path | None = None,
                  batch: int = FORWARD_BATCH) -> tuple[torch.Tensor, torch.Tensor]:
    """(unscaled scores (N, C), features (N, F)) of every frame of `env`, on its device.

    Frames that `run_dir`'s kept outputs hold are read from there; only the rest go through
    the trunk, and are then added to the run's file (where there is a run directory). A
    belief store's network has no trunk: its "outputs" are its stored beliefs, computed
    directly.
    """
    n = len(env.global_frame)
    if net.trunk is None:
        _, scores, features = net.perceive_frames(env.observations, batch)
        return scores, features
    digest = trunk_digest(net) if run_dir is not None else ""
    kept = read_frame_outputs(run_dir, digest) if run_dir is not None else None
    rows = kept.rows(env.global_frame) if kept is not None else torch.full((n,), -1)
    have = rows >= 0
    scores = torch.empty(n, net.num_classes)
    features = torch.empty(n, net.feature_dim)
    if have.any():
        scores[have], features[have] = kept.scores[rows[have]], kept.features[rows[have]]
    todo = ~have
    if todo.any():
        pick = todo.nonzero().squeeze(1).to(env.observations.device)
        _, new_scores, new_features = net.perceive_frames(env.observations[pick], batch)
        scores[todo], features[todo] = new_scores.cpu(), new_features.cpu()
        if run_dir is not None:
            _add(run_dir, kept, FrameOutputs(env.global_frame.cpu()[todo], scores[todo],
                                             features[todo]), digest)
    return scores.to(env.device), features.to(env.device)


def _add(run_dir: str | Path, kept: FrameOutputs | None, new: FrameOutputs,
         digest: str) -> None:
    """Add `new` to the run's file; on a run folder that cannot be written (another's run on
    a read-only share), keep nothing and say so once: the outputs are only computed again."""
    base = kept if kept is not None else FrameOutputs(
        torch.zeros(0, dtype=torch.long), new.scores[:0].cpu(), new.features[:0].cpu())
    try:
        write_frame_outputs(run_dir, base.merged(new.global_frame, new.scores, new.features),
                            digest)
    except OSError as err:
        if not is_read_only(err):
            raise
        if str(run_dir) not in _SAID_READ_ONLY:
            _SAID_READ_ONLY.add(str(run_dir))
            log.warning("daor: %s cannot be written (read-only): its trunk outputs are not "
                        "kept, and are computed again by the next command", run_dir)


def add_frame_outputs(run_dir: str | Path, net: DAORNetwork, outputs: FrameOutputs) -> None:
    """Add `outputs` of `net`'s trunk (frames the run's file does not hold yet) to the run's
    kept outputs: the trunk phase gives the value phase its validation frames this way."""
    digest = trunk_digest(net)
    kept = read_frame_outputs(run_dir, digest)
    frames, scores, features = (t.cpu() for t in (outputs.global_frame, outputs.scores,
                                                  outputs.features))
    new = torch.ones(len(frames), dtype=torch.bool) if kept is None else kept.rows(frames) < 0
    _add(run_dir, kept, FrameOutputs(frames[new], scores[new], features[new]), digest)


def frame_beliefs(net: DAORNetwork, env: _Frames, run_dir: str | Path | None = None,
                  batch: int = FORWARD_BATCH) -> tuple[torch.Tensor, torch.Tensor]:
    """(log beliefs (N, C) at the run's temperature, features (N, F)) of every frame of
    `env`, from `frame_outputs`."""
    scores, features = frame_outputs(net, env, run_dir, batch=batch)
    return net.log_beliefs(scores), features


def share_frame_outputs(source_run: str | Path, run_dir: str | Path) -> None:
    """Give `run_dir` the kept outputs of `source_run` (a run with the same trunk): a hard
    link where the file system allows one, else a copy."""
    src, dst = Path(source_run) / FRAME_OUTPUTS_NAME, Path(run_dir) / FRAME_OUTPUTS_NAME
    if not src.exists():
        return
    tmp = dst.with_name(f".{dst.name}.link.tmp")
    tmp.unlink(missing_ok=True)
    try:
        os.link(src, tmp)
    except OSError:
        shutil.copyfile(src, tmp)
    os.replace(tmp, dst)
