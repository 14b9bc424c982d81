"""One scaling measurement in a fresh process: throughput and peak memory of one setting.

    python benchmarks/memory_probe.py full STORE --batch 16 --encoding dirichlet
    python benchmarks/memory_probe.py belief STORE --batch 128

Prints one JSON object. Peak memory is VmHWM at the end minus VmRSS before the network and
environment are built (torch already imported), so each setting starts from a clean slate.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from collections.abc import Callable
from pathlib import Path

import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import (
    TrainSetup,
    best_seconds,
    full_step,
    images_per_iteration,
    peak_rss_mib,
    rss_mib,
    train_setup,
)


def belief_step(s: TrainSetup) -> Callable[[], None]:
    """The belief layer and action head alone, as in `train_iteration` but with precomputed
    log beliefs and features (leaves with gradients, as the trunk's outputs would be)."""
    b, c, net, config = s.config.batch_size, s.env.num_classes, s.net, s.config
    gen = torch.Generator().manual_seed(0)
    logits = torch.randn(2, config.horizon, b, c, generator=gen) * 3
    log_beliefs = torch.log_softmax(logits, -1).requires_grad_()
    features = torch.rand(2, config.horizon, b, 256, generator=gen).requires_grad_()
    labels = torch.randint(c, (b,), generator=gen)

    def run() -> None:
        state, prev = net.initial_state(b), None
        for t in range(config.horizon):
            out = net.step_from_belief(log_beliefs[0, t], None, features[0, t], state, prev)
            action = out.q.detach().argmax(-1)
            with torch.no_grad():
                look = net.step_from_belief(
                    log_beliefs[1, t], None, features[1, t], out.state.detach(), action
                )
                target = look.q.max(-1).values
            q_taken = out.q.gather(1, action[:, None]).squeeze(1)
            loss = F.mse_loss(q_taken, target)
            if config.encoding == "dirichlet":
                loss = loss + net.fusion.negative_log_likelihood(out.log_belief, labels, prev)
            s.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            s.optimizer.step()
            state, prev = out.state.detach(), action

    return run


def measure(mode: str, store: Path, batch: int, encoding: str, repeats: int) -> dict:
    """Build the setting, time it, and report throughput and memory."""
    base = rss_mib()
    s = train_setup(store, batch, encoding)
    fn = full_step(s) if mode == "full" else belief_step(s)
    times = best_seconds(fn, repeats, warmup=1)
    images = images_per_iteration(s.config)
    return {
        "mode": mode,
        "batch": batch,
        "classes": s.env.num_classes,
        "encoding": encoding,
        "dirichlet_units": s.env.num_classes * s.env.num_actions,
        "seconds_per_iteration": min(times),
        "seconds_median": statistics.median(times),
        "images_per_s": images / min(times),
        "peak_rss_delta_mib": round(peak_rss_mib() - base, 1),
        "parameters": sum(p.numel() for p in s.net.parameters()),
        "finite": all(math.isfinite(float(p.detach().sum())) for p in s.net.parameters()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", choices=["full", "belief"])
    parser.add_argument("store", type=Path)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--encoding", default="dirichlet", choices=["dirichlet", "nb"])
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    print(json.dumps(measure(args.mode, args.store, args.batch, args.encoding, args.repeats)))


if __name__ == "__main__":
    main()
