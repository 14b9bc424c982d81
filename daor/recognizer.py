"""The Python API for a robot program: recognise a held object, one view at a time.

    rec = ActiveRecognizer.load("runs/DN-left-s0")
    rec.reset()                                  # a new object in the gripper
    d = rec.observe(image, angle=joint_angle)    # uint8 H×W×3 (or a belief for belief runs)
    d.label_name, d.belief, d.rotation           # what it is, how sure, how to turn next
    ... rotate the gripper by d.rotation radians, grab the next image, observe again ...

It needs only the run directory (config.json, summary.json, model.safetensors), not the
training data. `backend="onnxruntime"` decides with the run's exported decision step
(`daor export RUN`, RUN/model.onnx) instead of torch: the same actions and labels, beliefs
within 1e-4 (tested); an export of other weights than the run's, or altered since, is
refused at load. The state is carried across calls; `reset()` starts again. In no-revisit
runs, with angles given, actions that would return to an angle already seen (within half
the smallest rotation) are avoided, as in training; with `joint_range` given, a turn past
the end of the range counts as reaching the end.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from daor.common.checks import check_count, check_device, check_joint_range, check_number
from daor.common.errors import InputError, RunError
from daor.common.vocabulary import BACKENDS, ONNXRUNTIME
from daor.env.actions import unseen_turns
from daor.env.allowed import best_allowed, default_revisit_tolerance
from daor.model.decision import (
    PROBE_TOLERANCE,
    action_weights,
    exported_digest,
    first_view_weights,
    initializers_digest,
    probe_gap,
    recorded_file_digest,
    session_feeds,
)
from daor.model.network import DAORNetwork, weights_digest
from daor.run.directory import ONNX_NAME, read_config, read_summary
from daor.run.weights import load_network


def onnx_session(path: Path, threads: int = 0) -> Any:
    """An onnxruntime session of an exported decision step, on CPU."""
    try:
        import onnxruntime
    except ModuleNotFoundError:
        raise InputError("the onnxruntime backend needs onnxruntime: pip install "
                         "\"daor[onnx]\"") from None
    if not path.exists():
        raise InputError(f"{path}: no exported decision step; run `daor export` first")
    options = onnxruntime.SessionOptions()
    options.log_severity_level = 3  # errors only: its warnings are not the user's business
    if threads:
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
    try:
        return onnxruntime.InferenceSession(str(path), options,
                                            providers=["CPUExecutionProvider"])
    except Exception as err:  # onnxruntime raises its own kinds on a damaged file
        raise InputError(f"{path}: not a readable ONNX model ({type(err).__name__})") from None


def check_export(net: DAORNetwork, session: Any, path: Path) -> None:
    """RunError unless the export at `path` is of `net`'s weights, holds the weights it was
    exported with (the digest of its own initializers, recorded by `daor export`), and decides
    as they do: an export of another run, of these weights before the run was trained again,
    or one altered since, is refused rather than trusted."""
    again = f"run `daor export {path.parent}` again"
    recorded = exported_digest(session)
    if recorded is None:
        raise RunError(f"{path}: records no weights it was exported from; {again}")
    if recorded != weights_digest(net):
        raise RunError(f"{path}: exported from other weights than {path.parent}'s (another "
                       f"run's export, or one older than its weights); {again}")
    import onnx

    model = onnx.load(path)
    if recorded_file_digest(model) != initializers_digest(model):
        raise RunError(f"{path}: its weights are not those it was exported with (the file "
                       f"was altered or damaged since `daor export`); {again}")
    gap, same = probe_gap(net, session)
    if not same or gap > PROBE_TOLERANCE:
        raise RunError(f"{path}: does not decide as the weights it records do (beliefs "
                       f"{gap:.1e} apart on a probe view): it was altered; {again}")


@dataclass
class Decision:
    """The recogniser's answer after one view."""

    belief: np.ndarray  # (C,) P(object | all views so far)
    label: int
    label_name: str
    action: int  # id of the next rotation
    rotation: float  # the next rotation, radians (relative)
    q: np.ndarray  # (H,) action values


class ActiveRecognizer:
    """Greedy DAOR policy on a trained network, for one object at a time."""

    def __init__(
        self,
        net: DAORNetwork,
        class_names: list[str],
        actions: list[float],
        no_revisit: bool,
        device: str = "cpu",
        joint_range: tuple[float, float] | None = None,
        onnx_session: Any = None,
    ) -> None:
        self.net = net.to(device).eval()
        self.class_names, self.actions = class_names, torch.tensor(actions)
        self.no_revisit, self.device = no_revisit, torch.device(device)
        self.joint_range = None if joint_range is None else check_joint_range(joint_range)
        self.onnx_session = onnx_session
        self.reset()

    @classmethod
    def load(cls, run_dir: str | Path, device: str = "cpu",
             joint_range: tuple[float, float] | None = None, backend: str = "torch",
             threads: int = 0) -> ActiveRecognizer:
        """The run's network, classes and actions; `joint_range` (radians) lets the
        no-revisit rule see that a turn past the end of the range stays at the end.
        `backend` torch, or onnxruntime (RUN/model.onnx, written by `daor export`; on CPU,
        with `threads` threads, 0: its default)."""
        if backend not in BACKENDS:
            raise InputError(f"unknown `backend` {backend!r} ({'|'.join(BACKENDS)})")
        config, summary = read_config(run_dir), read_summary(run_dir)
        net = load_network(run_dir, check_device(device))
        session = None
        if backend == ONNXRUNTIME:
            session = onnx_session(Path(run_dir) / ONNX_NAME, check_count(threads, "threads"))
            check_export(net, session, Path(run_dir) / ONNX_NAME)
        return cls(net, summary["classes"], summary["actions"], config.no_revisit, device,
                   joint_range, session)

    def _step(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(next state, label log posterior (C,), Q (H,)) of one view, by the backend."""
        if self.onnx_session is None:
            out = self.net.step(obs, self.state, self.last_action)
            return out.state, out.label_log_posterior[0], out.q[0]
        h = self.net.num_actions
        weights = first_view_weights(h) if self.last_action is None else \
            action_weights(int(self.last_action[0]), h)
        state, log_post, q = self.onnx_session.run(None, session_feeds(
            self.onnx_session, obs.cpu().numpy(), self.state.cpu().numpy(), weights.numpy()))
        return (torch.from_numpy(state).to(self.device), torch.from_numpy(log_post[0]),
                torch.from_numpy(q[0]))

    def reset(self) -> None:
        """Forget the current object."""
        self.state = self.net.initial_state(1, self.device)
        self.last_action: torch.Tensor | None = None
        self.seen_angles: list[float] = []

    def _allowed(self, angle: float | None) -> torch.Tensor:
        if not self.no_revisit or angle is None:
            return torch.ones(len(self.actions), dtype=torch.bool)
        tol = default_revisit_tolerance(self.actions.tolist())
        return torch.from_numpy(unseen_turns(angle, self.actions.tolist(), self.seen_angles, tol,
                                             self.joint_range))

    @torch.no_grad()
    def observe(self, observation: np.ndarray, angle: float | None = None) -> Decision:
        """Fuse one view (reached by the last decision's rotation) and decide the next move."""
        # a view with negative strides (img[..., ::-1], OpenCV's BGR flip) is copied once
        obs = torch.as_tensor(np.ascontiguousarray(observation), device=self.device)[None]
        size = self.net.constructor_args.get("image_size")
        if self.net.trunk is not None and (obs.dtype != torch.uint8 or
                                           tuple(obs.shape[1:]) != (size, size, 3)):
            raise InputError(f"expected a uint8 {size}×{size}×3 image, got "
                             f"{tuple(obs.shape[1:])} {str(obs.dtype).removeprefix('torch.')}")
        if self.net.trunk is None and tuple(obs.shape[1:]) != (self.net.num_classes,):
            raise InputError(f"expected a belief of {self.net.num_classes} classes, got shape "
                             f"{tuple(obs.shape[1:])}")
        if angle is not None:
            self.seen_angles.append(check_number(angle, "angle"))
        self.state, log_posterior, q = self._step(obs)
        allowed = self._allowed(angle).to(q.device)
        action = int(best_allowed(q, allowed))
        self.last_action = torch.tensor([action], device=self.device)
        belief = log_posterior.exp().cpu().numpy()
        label = int(belief.argmax())
        return Decision(belief, label, self.class_names[label], action,
                        float(self.actions[action]), q.cpu().numpy())
