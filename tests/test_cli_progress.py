"""Every command of the CLI that draws a progress bar runs to the end with it on.

`daor demo` draws the bars of `daor data sim` and `daor reproduce` (the same code) and is
left out: it simulates the whole `small` store.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from daor.cli import main


def run_with_bar(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """Run `daor ARGV`; its stderr, which must show a progress bar."""
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 0, err
    assert "|" in err and ("it/s" in err or "s/it" in err or "frame" in err), err
    return err


def test_every_command_runs_with_its_progress_bar(toy_path: Path, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    sized = ["--trunk-epochs", "2", "--head-iterations", "2", "--head-batch", "16"]
    err = run_with_bar(["train", "--data", str(toy_path), "--out", str(run), "--no-revisit",
                        *sized], capsys)
    assert "cl=" in err  # the trunk phase shows its loss
    said = [line for line in err.splitlines() if line.startswith("daor: value phase: ")]
    assert said == ["daor: value phase: temperature fitted on validation tracks; alpha fitted "
                    "on validation tracks; action heads fitted on all training tracks "
                    "(validation tracks among them)"], err
    paper = tmp_path / "paper"
    err = run_with_bar(["train", "--preset", "paper", "--data", str(toy_path), "--out",
                        str(paper), "--iterations", "2", "--batch-size", "4"], capsys)
    assert "loss=" in err and "eps=" in err
    err = run_with_bar(["plan", str(run), "--depth", "2", "--iterations", "5"], capsys)
    assert "loss=" in err
    err = run_with_bar(["reproduce", "--data", str(toy_path), "--out", str(tmp_path / "exp"),
                        "--arms", "left", "--variants", "NB", "--set", "trunk_epochs=1",
                        "--set", "head_iterations=1", "--set", "head_batch=8"], capsys)
    assert "value phase" not in err  # everything fitted: said in each run's summary.json
    run_with_bar(["data", "sim", str(tmp_path / "sim.h5"), "--preset", "tiny", "--objects",
                  "3", "--frames", "8", "--workers", "1"], capsys)


#: A tqdm bar as it is drawn: its elapsed time in brackets.
BAR = re.compile(r"\[\d\d:\d\d[<,\]]")


def test_the_demo_writes_nothing_but_progress_bars_on_stderr(
        toy_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """No library warning (matplotlib's empty legend, a torch note) and no stray print reaches
    stderr; the toy store stands in for the small one (the demo reuses a store it finds), and
    its one note, that a toy trunk learns next to nothing, is the only other line allowed."""
    out = tmp_path / "demo"
    (out / "data").mkdir(parents=True)
    shutil.copy(toy_path, out / "data" / "sim-small-seed0.h5")
    code = main(["demo", "--out", str(out), "--seeds", "1", "--variants", "NB", "DN",
                 "--set", "trunk_epochs=1", "--set", "head_iterations=1",
                 "--set", "head_batch=8"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    pieces = [p.strip() for p in re.split(r"[\r\n]", captured.err) if p.strip()]
    assert pieces and any(BAR.search(p) for p in pieces)
    stray = [p for p in pieces if not BAR.search(p)
             and not p.startswith("daor: the trunk reads")]
    assert stray == [], stray
    assert "report:" in captured.out
