"""One decision of a trained network as a pure function of tensors, for export to ONNX.

`DecisionStep` computes what `DAORNetwork.step` computes (the view's belief, its fusion into
the state, the label posterior and the action values) from inputs that need no Python
branch: the observation (uint8 1×S×S×3, or a belief 1×C for belief runs), the state, and the
weights of the action that led to the view (one-hot, or 1/H for the first view, as
`DirichletFusion.action_weights`). With the network fixed, the Dirichlet normaliser
lgamma(Σα) − Σ lgamma(α) is a constant, and the belief's floor (`floored_log`) is taken as
log(B + ε) − log(1 + Cε), so the graph holds only matrix products and
elementwise operations that ONNX has.
"""

from __future__ import annotations

import hashlib
import logging
import math
import warnings
from typing import Any

import numpy as np
import torch
from torch import nn

from daor.model.dirichlet import DirichletFusion
from daor.model.network import DAORNetwork, weights_digest

INPUT_NAMES = ("observation", "state", "action_weights")
OUTPUT_NAMES = ("next_state", "label_log_posterior", "q")
#: The ONNX metadata entry that names the weights an export was made from (`weights_digest`).
WEIGHTS_DIGEST_KEY = "daor_weights_sha256"
#: The ONNX metadata entry that holds the digest of the file's own weights (its initializers,
#: `initializers_digest`): what the file holds, where WEIGHTS_DIGEST_KEY names what it was
#: made from.
FILE_DIGEST_KEY = "daor_initializers_sha256"
#: How far an export's beliefs may lie from torch's on the probe view (float32 rounding).
PROBE_TOLERANCE = 1e-4


class DecisionStep(nn.Module):
    """(observation, state, action weights) → (next state, label log posterior, Q)."""

    def __init__(self, net: DAORNetwork) -> None:
        super().__init__()
        self.net = net.eval()
        fusion = net.fusion
        self.dirichlet = isinstance(fusion, DirichletFusion)
        if self.dirichlet:
            with torch.no_grad():
                alpha = fusion.alpha
                c, h = fusion.num_classes, fusion.num_actions
                self.register_buffer("norm", torch.lgamma(alpha.sum(-1)) -
                                     torch.lgamma(alpha).sum(-1))
                self.register_buffer("alpha_minus_1", (alpha - 1.0).reshape(c * h, c).T.clone())
            self.floor = fusion.floor

    def forward(self, observation: torch.Tensor, state: torch.Tensor,
                action_weights: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        net = self.net
        log_belief, _, features = net.perceive(observation)
        if self.dirichlet:
            c, h = self.norm.shape
            # floored_log, as log(B + ε) − log(1 + Cε): ONNX has no logaddexp
            log_b = torch.log(log_belief.exp() + self.floor) - math.log1p(c * self.floor)
            ll = (log_b @ self.alpha_minus_1).view(-1, c, h)
            next_state = state + (ll + self.norm) * action_weights
        else:
            next_state = net.fusion.update(state, log_belief, None)
        q = net.head(net.fusion.action_input(next_state), features)
        return next_state, net.fusion.label_log_posterior(next_state), q


def session_feeds(session: Any, observation: Any, state: Any, weights: Any) -> dict[str, Any]:
    """The inputs of an onnxruntime `session` of the decision step, as numpy arrays (a Naive
    Bayes step has no action weights: its fusion does not read the action)."""
    given = dict(zip(INPUT_NAMES, (observation, state, weights), strict=True))
    return {i.name: np.asarray(given[i.name]) for i in session.get_inputs()}


def first_view_weights(num_actions: int) -> torch.Tensor:
    """(1, 1, H) action weights of the first view: 1/H for every action."""
    return torch.full((1, 1, num_actions), 1.0 / num_actions)


def action_weights(action: int, num_actions: int) -> torch.Tensor:
    """(1, 1, H) one-hot weights of the action that led to the view."""
    out = torch.zeros(1, 1, num_actions)
    out[0, 0, action] = 1.0
    return out


def export_onnx(net: DAORNetwork, path: str, opset: int = 18) -> None:
    """Write the decision step of `net` to `path`: ONNX, batch of one, weights inside the one
    file (so that it can be written to a temporary name and renamed). torch.export's
    exporter (onnxscript), whose own opset is 18."""
    step = DecisionStep(net)
    c, h = net.num_classes, net.num_actions
    size = net.constructor_args.get("image_size")
    observation = (torch.zeros(1, size, size, 3, dtype=torch.uint8) if size is not None
                   else torch.full((1, c), 1.0 / c))
    state = net.initial_state(1)
    exporter_log = logging.getLogger("torch.onnx")  # its notes on what it skips and folds
    level = exporter_log.level
    exporter_log.setLevel(logging.ERROR)
    try:
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(step, (observation, state, first_view_weights(h)), path,
                              input_names=list(INPUT_NAMES), output_names=list(OUTPUT_NAMES),
                              opset_version=opset, dynamo=True, external_data=False,
                              verbose=False)
    finally:
        exporter_log.setLevel(level)
    import onnx

    model = onnx.load(path)
    for key, value in ((WEIGHTS_DIGEST_KEY, weights_digest(net)),
                       (FILE_DIGEST_KEY, initializers_digest(model))):
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(model, path)


def initializers_digest(model: Any) -> str:
    """SHA-256 of an ONNX model's initializers (name, type, shape and bytes of each, by
    name): any byte of its weights changed changes it."""
    from onnx import numpy_helper

    h = hashlib.sha256()
    for init in sorted(model.graph.initializer, key=lambda i: i.name):
        array = numpy_helper.to_array(init)
        h.update(f"{init.name}|{array.dtype.str}|{array.shape}|".encode())
        h.update(array.tobytes())
    return h.hexdigest()


def recorded_file_digest(model: Any) -> str | None:
    """The digest of its own weights an ONNX model records (None where it records none)."""
    return {p.key: p.value for p in model.metadata_props}.get(FILE_DIGEST_KEY)


def exported_digest(session: Any) -> str | None:
    """The weights digest an onnxruntime `session`'s model records (None: it records none,
    so it is no export of daor's)."""
    return session.get_modelmeta().custom_metadata_map.get(WEIGHTS_DIGEST_KEY)


def probe_gap(net: DAORNetwork, session: Any) -> tuple[float, bool]:
    """(largest belief difference, same action) between `net` and an onnxruntime `session`
    of its export, on one fixed random first view."""
    size, c = net.constructor_args.get("image_size"), net.num_classes
    obs = (torch.randint(0, 256, (1, size, size, 3), dtype=torch.uint8,
                         generator=torch.Generator().manual_seed(0))
           if size is not None else torch.full((1, c), 1.0 / c))
    device = next(net.parameters()).device
    with torch.no_grad():
        ref = net.step(obs.to(device), net.initial_state(1).to(device), None)
    _, log_post, q = session.run(None, session_feeds(
        session, obs.numpy(), net.initial_state(1).numpy(),
        first_view_weights(net.num_actions).numpy()))
    gap = float((torch.from_numpy(log_post).exp()
                 - ref.label_log_posterior.cpu().exp()).abs().max())
    return gap, int(q.argmax()) == int(ref.q.cpu().argmax())
