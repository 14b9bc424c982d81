"""Pilots of the value phase's action heads on a trained run, which is left as it was:
heads trained again on the beliefs of augmented training frames (beliefs that read like a
test track's), and the run's policies evaluated with and without revisits. docs/results.md
(2026-12-25, machine E, "action heads") has what they gave on the paper-scale store:

    python examples/heads_pilot.py augmented RUN SHIFT GAIN OFFSET
    python examples/heads_pilot.py revisits RUN

`augmented`: every training frame of the run's arm augmented once (seed 12345; SHIFT GAIN
OFFSET as `augment_shift`, `augment_gain`, `augment_offset`; 0 0 0: the cached clean
outputs, which must give the run's own heads again), the run's heads fitted afresh on their
beliefs and features with the run's options and seeds, and DAOR evaluated on the test split.
`revisits`: DAOR, InfoGain and random turns on the test split, revisits allowed and not.
Each prints JSON lines.
"""

from __future__ import annotations

import json
import sys
import time

import torch

from daor.data.store.tracks import open_store
from daor.env.rotation import RotationEnv
from daor.evaluation.accuracy import evaluate
from daor.evaluation.trained_run import TrainedRun
from daor.run.frame_cache import frame_outputs
from daor.train.augment import augment_images
from daor.train.value_phase import _fit_heads


def percent(values: list[float]) -> list[float]:
    return [round(100 * v, 1) for v in values]


def augmented(run_dir: str, shift: int, gain: float, offset: float) -> None:
    run = TrainedRun.load(run_dir)
    config, net = run.config, run.net
    env = RotationEnv(open_store(config.data, in_memory=True), "train", config.arm,
                      config.actions, config.no_revisit)
    began = time.perf_counter()
    if shift == 0 and gain == 0 and offset == 0:
        scores, features = frame_outputs(net, env, run_dir)
    else:
        generator = torch.Generator().manual_seed(12345)
        parts = []
        net.eval()
        with torch.no_grad():
            for lo in range(0, env.num_frames, 512):
                images = augment_images(env.observations[lo:lo + 512], generator, shift, gain,
                                        offset)
                s, _, f = net.scores(images)
                parts.append((s, f))
        scores, features = (torch.cat([p[i] for p in parts]) for i in (0, 1))
    reads = float((scores.argmax(-1) == env.frame_label).float().mean())
    _fit_heads(net, config, env, net.log_beliefs(scores), features, None)
    evaluations, _ = evaluate(TrainedRun(run.path, config, net), ["daor"], config.no_revisit)
    print(json.dumps({"run": run_dir, "augmentation": [shift, gain, offset],
                      "training_beliefs_read": round(100 * reads, 1),
                      "daor": percent(evaluations[0].accuracy),
                      "seconds": round(time.perf_counter() - began)}))


def revisits(run_dir: str) -> None:
    run = TrainedRun.load(run_dir)
    for no_revisit in (False, True):
        evaluations, _ = evaluate(run, ["daor", "infogain", "random"], no_revisit)
        for policy, e in zip(["daor", "infogain", "random"], evaluations, strict=True):
            print(json.dumps({"run": run_dir, "no_revisit": no_revisit, "policy": policy,
                              "accuracy": percent(e.accuracy)}))


if __name__ == "__main__":
    if sys.argv[1:2] == ["augmented"] and len(sys.argv) == 6:
        augmented(sys.argv[2], int(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5]))
    elif sys.argv[1:2] == ["revisits"] and len(sys.argv) == 3:
        revisits(sys.argv[2])
    else:
        sys.exit(__doc__.split("\n\n")[1])
