"""A pilot of a joint phase: a trained trunk trained further on the C_CL of the Naive Bayes
posterior after every view of random episodes (Naive Bayes is the Dirichlet layer at its
NB point), with per-frame C_CL beside it or alone (the control). Scores, before and after:
single test views, validation accuracy, and Naive Bayes-fused test accuracy after 0..5
random actions on 4,096 fixed episodes. docs/results.md (2026-12-24, machine E) has what it
gave on the paper-scale store:

    python examples/joint_trunk_pilot.py STORE TRUNK STEPS LR PER_FRAME [EPISODES] [FUSED]

TRUNK is a reproduce experiment's shared trunk (EXP/trunks/left-s0); STEPS Adam steps at LR
of EPISODES (32) augmented episodes of 5 actions; the loss is FUSED (1) × fused C_CL +
PER_FRAME × per-frame C_CL. Prints one JSON line before, one every 50 steps, one after.
"""

from __future__ import annotations

import json
import sys
import time

import torch
import torch.nn.functional as F

from daor.data.store.tracks import open_store
from daor.data.store.validation import validation_tracks
from daor.env.rotation import RotationEnv
from daor.evaluation.trained_run import TrainedRun
from daor.model.calibration import fit_temperature
from daor.model.trunk import preprocess
from daor.train.augment import augment_as
from daor.train.belief_fit import random_episode_beliefs

VIEWS = 6  # a first view and 5 actions


def score(net, test, val, frames, labels, tag: str) -> None:
    """One JSON line: single test views, fused test accuracy per action, validation accuracy."""
    net.eval()
    with torch.no_grad():
        lb, _, _ = net.perceive_frames(test.observations)
        fused = lb[frames].cumsum(1).argmax(-1) == labels
        vb, _, _ = net.perceive_frames(val.observations[::2])
        out = {"tag": tag,
               "test_single": float((lb.argmax(-1) == test.frame_label).float().mean()),
               "test_fused": [round(100 * float(x), 2) for x in fused.float().mean(0)],
               "val_acc": float((vb.argmax(-1) == val.frame_label[::2]).float().mean())}
    print(json.dumps(out), flush=True)


def main() -> None:
    store_path, trunk_path = sys.argv[1], sys.argv[2]
    steps, lr, per_frame = int(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5])
    episodes = int(sys.argv[6]) if len(sys.argv) > 6 else 32
    fused_weight = float(sys.argv[7]) if len(sys.argv) > 7 else 1.0
    torch.manual_seed(0)
    store = open_store(store_path, in_memory=True)
    run = TrainedRun.load(trunk_path, store=store)
    net, config = run.net, run.config
    held = validation_tracks(store.arrays, config.arm, config.validation_tracks, config.seed)
    train = RotationEnv(store, "train", config.arm, exclude_tracks=held)
    val = RotationEnv(store, "train", config.arm, only_tracks=held)
    test = RotationEnv(store, "test", config.arm)
    frames, _, labels = random_episode_beliefs(test, VIEWS - 1, 4096,
                                               torch.Generator().manual_seed(123))
    score(net, test, val, frames, labels, "warm")
    net.temperature.fill_(1.0)
    optimizer = torch.optim.Adam(net.trunk.parameters(), lr=lr)
    g = torch.Generator().manual_seed(7)
    began = time.perf_counter()
    for step in range(steps):
        net.train()
        seen, _, y = random_episode_beliefs(train, VIEWS - 1, episodes, g)
        images = augment_as(config, train.observations[seen.reshape(-1)], g)
        _, logits = net.trunk(preprocess(images))
        log_p = torch.log_softmax(logits, -1).view(episodes, VIEWS, -1)
        fused = torch.log_softmax(log_p.cumsum(1), -1)
        target = y[:, 0].repeat_interleave(VIEWS)
        c_fused = F.nll_loss(fused.reshape(-1, fused.shape[-1]), target)
        c_frame = F.nll_loss(log_p.reshape(-1, log_p.shape[-1]), target)
        loss = fused_weight * c_fused + per_frame * c_frame
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if (step + 1) % 50 == 0:
            print(json.dumps({"step": step + 1, "fused_cl": float(c_fused.detach()),
                              "frame_cl": float(c_frame.detach()),
                              "seconds": round(time.perf_counter() - began)}), flush=True)
    net.eval()
    with torch.no_grad():
        _, scores, _ = net.perceive_frames(val.observations)
    net.temperature.fill_(fit_temperature(scores, val.frame_label))  # as the value phase does
    score(net, test, val, frames, labels,
          f"steps={steps} lr={lr} per_frame={per_frame} episodes={episodes} fused={fused_weight}")


if __name__ == "__main__":
    main()
