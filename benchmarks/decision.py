"""Decision benchmarks: the latency of one robot decision at batch 1 on one thread, by torch
(under no_grad and under inference_mode) and by onnxruntime on the exported decision step.

Section `latency` of benchmarks/run.py.
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from common import Sizes, train_setup

from daor.data.store.tracks import TrackStore
from daor.env.rotation import RotationEnv

if TYPE_CHECKING:
    import onnxruntime

    from daor.model.network import DAORNetwork


def _decisions(store: Path, count: int, context: Callable[[], object]) -> tuple[list, list]:
    """Latency (ms) of `count` decisions at batch 1, episodes of 5, and the Q values seen."""
    s = train_setup(store, 1, "dirichlet")
    net, env = s.net.eval(), RotationEnv(TrackStore(store, in_memory=True), "train", "left")
    gen = torch.Generator().manual_seed(1)
    times, qs = [], []
    with context():
        for i in range(count + 10):
            if i % 5 == 0:
                env.reset(1, generator=gen)
                state, prev = net.initial_state(1), None
            began = time.perf_counter()
            out = net.step(env.observe(), state, prev)
            action = out.q.masked_fill(~env.allowed(), -math.inf).argmax(-1)
            env.step(action)
            state, prev = out.state, action
            times.append((time.perf_counter() - began) * 1e3)
            qs.append(out.q.clone())
    return times[10:], qs


def _onnx_decisions(store: Path, count: int) -> dict | None:
    """Median and p99 latency (ms) of `count` decisions by onnxruntime on one thread, the
    network `_decisions` uses exported (`daor/model/decision.py`); None without onnxruntime."""
    try:
        import onnxruntime  # noqa: F401  (whether it is there; `_onnx_session` uses it)
    except ModuleNotFoundError:
        return None
    from daor.model.decision import action_weights, first_view_weights, session_feeds

    s = train_setup(store, 1, "dirichlet")
    net = s.net.eval()
    env = RotationEnv(TrackStore(store, in_memory=True), "train", "left")
    session = _onnx_session(net)
    gen, times, h = torch.Generator().manual_seed(1), [], env.num_actions
    for i in range(count + 10):
        if i % 5 == 0:
            env.reset(1, generator=gen)
            state, weights = net.initial_state(1).numpy(), first_view_weights(h).numpy()
        obs = env.observe().numpy()
        began = time.perf_counter()
        state, _, q = session.run(None, session_feeds(session, obs, state, weights))
        times.append((time.perf_counter() - began) * 1e3)
        action = int(np.where(env.allowed()[0].numpy(), q[0], -np.inf).argmax())
        env.step(torch.tensor([action]))
        weights = action_weights(action, h).numpy()
    t = times[10:]
    return {"median": float(np.median(t)), "p99": float(np.percentile(t, 99))}


def _onnx_session(net: DAORNetwork) -> onnxruntime.InferenceSession:
    """`net` exported (`daor/model/decision.py`) and loaded by onnxruntime on one thread."""
    import onnxruntime

    from daor.model.decision import export_onnx

    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "model.onnx")
        export_onnx(net, path)
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads, options.inter_op_num_threads = 1, 1
        return onnxruntime.InferenceSession(path, options, providers=["CPUExecutionProvider"])


def bench_latency(store: Path, sizes: Sizes) -> dict:
    """One robot decision on one thread: torch under no_grad and under inference_mode, and
    the exported decision step under onnxruntime."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        results = {name: _decisions(store, sizes.decisions, ctx)
                   for name, ctx in (("no_grad", torch.no_grad),
                                     ("inference_mode", torch.inference_mode))}
        onnx = _onnx_decisions(store, sizes.decisions)
    finally:
        torch.set_num_threads(threads)
    (_, q_a), (_, q_b) = results.values()
    identical = all(torch.equal(a, b) for a, b in zip(q_a, q_b, strict=True))
    summary = {
        name: {"median": float(np.median(t)), "p99": float(np.percentile(t, 99))}
        for name, (t, _) in results.items()
    }
    best = min(summary, key=lambda k: summary[k]["median"]) if identical else "no_grad"
    return {**summary[best], "mode": best, "by_mode": summary, "identical_outputs": identical,
            "onnxruntime": onnx, "decisions": sizes.decisions, "threads": 1}
