"""One exported decision under onnxruntime: its latency at batch 1 on one thread, where its
time goes by operator, and static int8 quantisation against it.

`python benchmarks/onnx_decision.py RUN [--frames 2000] [--quantize NODES ...]` exports
nothing: RUN must hold `model.onnx` (`daor export RUN`). It profiles the fp32 decision
step (median kernel time per operator type over 200 decisions), then for each `--quantize`
choice (comma-separated node names, or `all` for every Conv, Gemm and MatMul) quantises the
step statically (QDQ, per-channel int8 weights, uint8 activations, calibrated on 300 of
the arm's training frames) and decides `--frames` test frames of the arm, as first views,
with both: latency (median), how many label and action decisions differ, and accuracy.
Prints one JSON object. docs/performance.md tables what it gave.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np


def session(path: Path, profile: bool = False) -> Any:
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.log_severity_level = 3
    options.intra_op_num_threads = options.inter_op_num_threads = 1
    if profile:
        options.enable_profiling = True
        options.profile_file_prefix = str(Path(tempfile.gettempdir()) / "daor-ort-profile")
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def feed(s: Any, image: np.ndarray) -> dict[str, np.ndarray]:
    """A first view's inputs: the image, the uniform state, the first view's 1/H weights."""
    out = {}
    for i in s.get_inputs():
        shape = [d if isinstance(d, int) else 1 for d in i.shape]
        out[i.name] = (image[None] if "uint8" in i.type
                       else np.full(shape, 1.0 / shape[-1], np.float32))
    return out


def profile_by_operator(path: Path, image: np.ndarray, runs: int = 200) -> dict[str, float]:
    """Milliseconds a decision spends in each operator type (kernels only)."""
    s = session(path, profile=True)
    inputs = feed(s, image)
    for _ in range(runs):
        s.run(None, inputs)
    trace = s.end_profiling()
    events = json.loads(Path(trace).read_text())
    os.remove(trace)
    spent = Counter()
    for e in events:
        if e.get("cat") == "Node" and e["name"].endswith("_kernel_time"):
            spent[e["args"]["op_name"]] += e["dur"]
    return {op: round(us / runs / 1000, 3) for op, us in spent.most_common()}


def decide(s: Any, images: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(label, action) of each image as a first view, and the median latency (ms)."""
    labels, actions, times = [], [], []
    for image in images:
        inputs = feed(s, image)
        began = time.perf_counter()
        _, posterior, q = s.run(None, inputs)
        times.append(time.perf_counter() - began)
        labels.append(int(np.argmax(posterior)))
        actions.append(int(np.argmax(q)))
    return np.array(labels), np.array(actions), float(np.median(times)) * 1e3


def quantized(fp32: Path, out: Path, calibration: np.ndarray, nodes: list[str] | None) -> Path:
    from onnxruntime.quantization import (
        CalibrationDataReader,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    pre = out.with_suffix(".pre.onnx")
    quant_pre_process(str(fp32), str(pre), skip_symbolic_shape=True)
    s = session(pre)

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self.images = iter(calibration)

        def get_next(self) -> dict[str, np.ndarray] | None:
            image = next(self.images, None)
            return None if image is None else feed(s, image)

    quantize_static(str(pre), str(out), Reader(), quant_format=QuantFormat.QDQ,
                    op_types_to_quantize=["Conv", "MatMul", "Gemm"], per_channel=True,
                    nodes_to_quantize=nodes, activation_type=QuantType.QUInt8,
                    weight_type=QuantType.QInt8)
    return out


def main() -> None:
    from daor.data.store.tracks import TrackStore
    from daor.run.directory import ONNX_NAME, read_config

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run")
    p.add_argument("--frames", type=int, default=2000)
    p.add_argument("--quantize", nargs="*", default=["all"])
    args = p.parse_args()
    config = read_config(args.run)
    store = TrackStore(config.data)
    a = store.arrays
    on_arm = a.track_arm[a.frame_track] == config.arm
    split = a.track_split[a.frame_track]
    rng = np.random.default_rng(0)
    calibration = store.images(np.sort(rng.choice(np.flatnonzero(on_arm & (split == "train")),
                                                  300, replace=False)))
    test = np.sort(rng.choice(np.flatnonzero(on_arm & (split == "test")), args.frames,
                              replace=False))
    images, truth = store.images(test), a.track_label[a.frame_track[test]]
    fp32 = Path(args.run) / ONNX_NAME
    labels, actions, ms = decide(session(fp32), images)
    result = {"run": args.run, "frames": args.frames, "fp32_ms": round(ms, 2),
              "fp32_accuracy": round(100 * float((labels == truth).mean()), 1),
              "fp32_ms_by_operator": profile_by_operator(fp32, images[0]), "int8": []}
    with tempfile.TemporaryDirectory() as tmp:
        for choice in args.quantize:
            nodes = None if choice == "all" else choice.split(",")
            s8 = session(quantized(fp32, Path(tmp) / "int8.onnx", calibration, nodes))
            l8, a8, ms8 = decide(s8, images)
            result["int8"].append({"nodes": choice, "ms": round(ms8, 2),
                                   "labels_differ": int((l8 != labels).sum()),
                                   "actions_differ": int((a8 != actions).sum()),
                                   "accuracy": round(100 * float((l8 == truth).mean()), 1)})
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
