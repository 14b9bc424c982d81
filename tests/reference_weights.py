"""Stored references of trained weights (tests/data/*_reference.json): what a recipe gave at
the commit that made them, described per tensor, and the one check against them.

A tensor is described by its shape, sum, sum of absolute values, ten sampled values and the
SHA-256 of its bytes. On the machine that made a reference the weights match it bit for bit
(the digests); on CPUs whose kernels round differently, within float rounding (the sums and
samples). `python tests/reference_weights.py quick` makes the `quick` reference again: a
change to the default recipe updates it in the same commit, with the paired evidence in
docs/results.md.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

DATA = Path(__file__).resolve().parent / "data"
REFERENCE = {"paper": DATA / "paper_reference.json", "quick": DATA / "quick_reference.json"}
#: The `quick` reference: the default recipe on the toy store, cut to a few seconds, for the
#: Dirichlet model without revisits and the Naive Bayes model with them (the grid's DN, NB).
QUICK = {
    "preset": "quick", "seed": 0, "threads": 1, "store": "make_toy(seed=0)",
    "options": {"trunk_epochs": 2, "trunk_batch": 32, "head_iterations": 3, "head_batch": 16,
                "head_members": 2},
    "runs": {"dirichlet": {"encoding": "dirichlet", "no_revisit": True},
             "nb": {"encoding": "nb", "no_revisit": False}},
}


def digest(tensor: torch.Tensor) -> str:
    return hashlib.sha256(tensor.contiguous().numpy().tobytes()).hexdigest()


def describe(weights: dict[str, torch.Tensor]) -> dict[str, dict[str, Any]]:
    """Each tensor's shape, sums, ten sampled values (indices drawn by seed 0) and digest."""
    out = {}
    for key in sorted(weights):
        flat = weights[key].double().flatten()
        index = np.random.default_rng(0).choice(len(flat), min(10, len(flat)), replace=False)
        out[key] = {"shape": list(weights[key].shape), "sum": float(flat.sum()),
                    "abs_sum": float(flat.abs().sum()), "index": sorted(int(i) for i in index),
                    "values": [float(flat[int(i)]) for i in sorted(index)],
                    "sha256": digest(weights[key])}
    return out


def check(got: dict[str, torch.Tensor], want: dict[str, dict[str, Any]]) -> int:
    """Assert `got` matches the described `want` within float rounding; how many tensors
    are bit-identical to it."""
    assert sorted(got) == sorted(want)
    identical = 0
    for key, expect in want.items():
        flat = got[key].double().flatten()
        assert list(got[key].shape) == expect["shape"], key
        torch.testing.assert_close(flat[expect["index"]], torch.tensor(
            expect["values"], dtype=torch.float64), rtol=1e-4, atol=1e-6, msg=key)
        assert float(flat.abs().sum()) == pytest.approx(expect["abs_sum"], rel=1e-5), key
        identical += digest(got[key]) == expect["sha256"]
    return identical


def train_quick(folder: Path, run: str) -> dict[str, torch.Tensor]:
    """The weights of one `quick` reference run, trained in `folder` with the reference's
    thread count."""
    from safetensors.torch import load_file

    from daor.data.sim.toy import make_toy
    from daor.data.store.tracks import write_store
    from daor.train import preset, train

    store = folder / "toy.h5"
    if not store.exists():
        write_store(store, make_toy(seed=0))
    threads = torch.get_num_threads()
    torch.set_num_threads(QUICK["threads"])
    try:
        config = preset("quick", data=str(store), out=str(folder / run), seed=QUICK["seed"],
                        **QUICK["options"], **QUICK["runs"][run])
        done = train(config, tensorboard=False)
    finally:
        torch.set_num_threads(threads)
    return load_file(str(Path(done) / "model.safetensors"))


def make_quick() -> None:
    """Write tests/data/quick_reference.json from this checkout's code."""
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, cwd=DATA).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        weights = {run: describe(train_quick(Path(tmp), run)) for run in QUICK["runs"]}
    text = json.dumps({"made_on_top_of": commit, **QUICK, "weights": weights}, indent=1)
    REFERENCE["quick"].write_text(text + "\n")
    print(f"wrote {REFERENCE['quick']}")


if __name__ == "__main__":
    if sys.argv[1:] != ["quick"]:
        sys.exit("usage: python tests/reference_weights.py quick")
    make_quick()
