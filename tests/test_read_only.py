"""A run that cannot be written (another's run on a read-only share): commands that only
read it work and say once what they did not keep; a command whose work is to write there
refuses in one line naming the folder, before it starts."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from read_only import digests, read_only

from daor.cli import main
from daor.train import preset, train


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory: pytest.TempPathFactory, toy_path: Path) -> Path:
    out = tmp_path_factory.mktemp("ro") / "run"
    return train(preset("quick", data=str(toy_path), out=str(out), trunk_epochs=1,
                        head_iterations=2, head_batch=8, head_members=1), tensorboard=False)


def test_evaluate_on_a_read_only_run_prints_and_keeps_nothing(
        finished_run: Path, tmp_path: Path, capsys, caplog) -> None:
    src = tmp_path / "src"
    shutil.copytree(finished_run, src)
    capsys.readouterr()
    assert main(["evaluate", str(src), "--horizon", "2", "--json"]) == 0  # the writable copy
    want = json.loads(capsys.readouterr().out)
    shutil.rmtree(src / "eval")
    (src / "frame_outputs.safetensors").unlink()  # so that the trunk runs, and cannot keep
    with read_only(src, tmp_path / "ro") as folder:
        before = digests(folder)
        with caplog.at_level("WARNING", logger="daor"):
            assert main(["evaluate", str(folder), "--horizon", "2", "--json"]) == 0
        out, err = capsys.readouterr()
        assert json.loads(out) == want
        notes = [*(r.getMessage() for r in caplog.records), *err.strip().splitlines()]
        assert len(notes) == 2 and all("cannot be written (read-only)" in x for x in notes)
        assert "trunk outputs are not kept" in notes[0] and "printed, not kept" in notes[1]
        assert digests(folder) == before


def test_plan_on_a_read_only_run_refuses_in_one_line(finished_run: Path, tmp_path: Path,
                                                     capsys) -> None:
    src = tmp_path / "src"
    shutil.copytree(finished_run, src)
    with read_only(src, tmp_path / "ro") as folder:
        before = digests(folder)
        capsys.readouterr()
        assert main(["plan", str(folder), "--iterations", "1", "--no-progress"]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and str(folder) in lines[0]
        assert "cannot be written (read-only)" in lines[0] and "daor plan" in lines[0]
        assert digests(folder) == before
