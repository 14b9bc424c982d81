"""`daor export` and the onnxruntime backend: the same decisions as torch, episode after
episode (the same action and label, beliefs within 1e-4), for both belief layers; an export
of other weights, altered, or of an unfinished run is refused."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from daor.cli import main
from daor.common.errors import InputError, RunError
from daor.data.store.tracks import TrackStore
from daor.recognizer import ActiveRecognizer
from daor.train import preset, train

pytest.importorskip("onnxruntime", reason="the onnx extra (onnxruntime) is not installed")
pytest.importorskip("onnx", reason="the onnx extra (onnx) is not installed")


@pytest.mark.slow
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


@pytest.mark.slow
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


@pytest.mark.slow
def test_an_export_of_other_weights_or_altered_since_is_refused(toy_path: Path,
                                                                tmp_path: Path) -> None:
    import onnx
    from onnx import numpy_helper

    runs = [train(preset("quick", data=str(toy_path), out=str(tmp_path / name), seed=seed,
                         trunk_epochs=1, trunk_batch=32, head_iterations=1, head_batch=8),
                  tensorboard=False) for name, seed in (("a", 0), ("b", 1))]
    a, b = runs
    for run in runs:
        assert main(["export", str(run)]) == 0
    ActiveRecognizer.load(a, backend="onnxruntime")  # its own export: taken

    def refused(match: str) -> None:
        with pytest.raises(RunError, match=match):
            ActiveRecognizer.load(a, backend="onnxruntime")

    shutil.copy(b / "model.onnx", a / "model.onnx")  # another run's export
    refused("exported from other weights")

    def edit(change) -> None:
        assert main(["export", str(a)]) == 0
        model = onnx.load(a / "model.onnx")
        change(model)
        onnx.save(model, a / "model.onnx")

    def alter_weights(model) -> None:  # the record kept, a weight matrix changed
        init = max(model.graph.initializer, key=lambda i: numpy_helper.to_array(i).size)
        init.CopyFrom(numpy_helper.from_array(numpy_helper.to_array(init) + 1.0, init.name))

    edit(alter_weights)
    refused("its weights are not those it was exported with")

    def flip_bytes() -> None:  # 4 KB inverted inside the largest weight matrix, on disk
        assert main(["export", str(a)]) == 0
        model = onnx.load(a / "model.onnx")
        init = max(model.graph.initializer, key=lambda i: numpy_helper.to_array(i).size)
        data = bytearray((a / "model.onnx").read_bytes())
        at = data.find(numpy_helper.to_array(init).tobytes()[:256]) + 1024
        data[at : at + 4096] = bytes(b ^ 0xFF for b in data[at : at + 4096])
        (a / "model.onnx").write_bytes(bytes(data))

    flip_bytes()
    refused("its weights are not those it was exported with")
    def forget_weights(model) -> None:  # as an export not made by daor's would be
        del model.metadata_props[:]

    edit(forget_weights)
    refused("records no weights")
    assert main(["export", str(a)]) == 0
    shutil.copy(b / "model.safetensors", a / "model.safetensors")  # weights newer than export
    refused("exported from other weights")

    (b / "summary.json").unlink()  # an unfinished run: no export
    (b / "model.onnx").unlink()
    assert main(["export", str(b)]) == 2
    assert not (b / "model.onnx").exists()
