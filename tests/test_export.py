"""`daor export` and the onnxruntime backend: the same decisions as torch, episode after
episode (the same action and label, beliefs within 1e-4), for both belief layers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from daor.cli import main
from daor.data.store import TrackStore
from daor.errors import InputError
from daor.recognizer import ActiveRecognizer
from daor.train import preset, train

pytest.importorskip("onnxruntime", reason="the onnx extra (onnxruntime) is not installed")
pytest.importorskip("onnx", reason="the onnx extra (onnx) is not installed")


@pytest.mark.parametrize("encoding", ["dirichlet", "nb"])
def test_onnx_decisions_equal_torch_decisions(encoding: str, toy_path: Path,
                                              tmp_path: Path, capsys) -> None:
    run = train(preset("quick", data=str(toy_path), out=str(tmp_path / "r"), trunk_epochs=1,
                       trunk_batch=32, head_iterations=3, head_batch=16, encoding=encoding,
                       no_revisit=True), tensorboard=False)
    assert main(["export", str(run)]) == 0
    assert "the same action" in capsys.readouterr().out
    torch_rec = ActiveRecognizer.load(run)
    onnx_rec = ActiveRecognizer.load(run, backend="onnxruntime", threads=1)
    with TrackStore(toy_path, in_memory=True) as store:
        a = store.arrays
        test_tracks = np.flatnonzero((a.track_split == "test") & (a.track_arm == "left"))
        for track in test_tracks[:4]:
            frames = np.flatnonzero(a.frame_track == track)[:6]
            torch_rec.reset()
            onnx_rec.reset()
            for frame in frames:  # the recorded views in order, whatever the policy picks
                image, angle = store.images(np.array([frame]))[0], float(a.frame_angle[frame])
                d_torch, d_onnx = torch_rec.observe(image, angle), onnx_rec.observe(image, angle)
                assert d_onnx.action == d_torch.action and d_onnx.label == d_torch.label
                np.testing.assert_allclose(d_onnx.belief, d_torch.belief, atol=1e-4)


def test_the_onnx_backend_needs_an_export(toy_path: Path, tmp_path: Path) -> None:
    run = train(preset("quick", data=str(toy_path), out=str(tmp_path / "r"), trunk_epochs=1,
                       trunk_batch=32, head_iterations=1, head_batch=8), tensorboard=False)
    with pytest.raises(InputError, match="daor export"):
        ActiveRecognizer.load(run, backend="onnxruntime")
    with pytest.raises(InputError, match="unknown `backend`"):
        ActiveRecognizer.load(run, backend="tensorrt")
    (run / "model.onnx").write_bytes(b"not onnx")
    with pytest.raises(InputError, match="not a readable ONNX model"):
        ActiveRecognizer.load(run, backend="onnxruntime")
