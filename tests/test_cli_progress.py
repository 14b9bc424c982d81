"""The progress a user sees: a bar for each phase of a training run, named after it, and the
bars of the other long commands.

`daor demo` draws the bars of `daor data sim` and `daor reproduce` (the same code as `daor
train`'s, one set of bars per model) and is checked for stray output below.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from daor.cli import main
from daor.cli.train import training_bars
from daor.data.store.tracks import TrackStore


def bars_on(err: str) -> dict[str, str]:
    """The last drawing of each bar on stderr: its name → its count ("done/total")."""
    drawn = re.findall(r"([a-z][\w -]*?): *\d+%\|[^|]*\| *(\d+/\d+)", err)
    return dict(drawn)


def test_each_phase_has_a_bar_of_its_own(capsys: pytest.CaptureFixture[str]) -> None:
    """A bar per phase, with the phase's own total, closed when the next phase begins."""
    bars, update = training_bars("train dirichlet")
    for done in (1, 2, 3):
        update("trunk", done, 3, {"losses/cl": 1.5})
    for done in (1, 2):
        update("values", done, 2, {"head/rl": 0.25})
    bars.close()
    err = capsys.readouterr().err
    assert bars_on(err) == {"train dirichlet trunk": "3/3", "train dirichlet values": "2/2"}
    assert "cl=1.5" in err and "rl=0.25" in err


@pytest.mark.slow
def test_training_shows_every_phase_and_other_commands_their_bar(
        toy_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    code = main(["train", "--data", str(toy_path), "--out", str(run), "--no-revisit",
                 "--trunk-epochs", "2", "--head-iterations", "2", "--head-batch", "16"])
    err = capsys.readouterr().err
    assert code == 0, err[-2000:]
    steps = json.loads((run / "summary.json").read_text())["trunk"]["steps"]
    assert bars_on(err) == {"train dirichlet trunk": f"{steps}/{steps}",  # α's 300, 2 heads'
                            "train dirichlet values": "302/302"}, err[-2000:]
    said = [line for line in err.splitlines() if line.startswith("daor: value phase: ")]
    assert said == ["daor: value phase: temperature fitted on validation tracks; alpha fitted "
                    "on validation tracks; action heads fitted on all training tracks "
                    "(validation tracks among them)"], err
    assert main(["plan", str(run), "--depth", "2", "--iterations", "5"]) == 0
    assert bars_on(capsys.readouterr().err) == {"plan bts": "5/5"}
    assert main(["data", "sim", str(tmp_path / "sim.h5"), "--preset", "tiny", "--objects", "3",
                 "--frames", "8", "--workers", "1"]) == 0
    with TrackStore(tmp_path / "sim.h5") as store:  # one bar, counting every frame rendered
        frames = store.arrays.num_frames
        assert bars_on(capsys.readouterr().err) == {"daor data sim": f"{frames}/{frames}"}


#: A tqdm bar as it is drawn: its elapsed time in brackets.
BAR = re.compile(r"\[\d\d:\d\d[<,\]]")


@pytest.mark.slow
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


def test_no_progress_reaches_the_demo_store_and_its_runs(monkeypatch, tmp_path: Path) -> None:
    """`daor demo --no-progress` turns off the simulator's bar as well as the runs'."""
    import daor.cli.demo as demo_module

    seen = {}
    monkeypatch.setattr(demo_module, "demo", lambda *a, **kw: seen.update(kw))
    assert main(["demo", "--out", str(tmp_path / "d"), "--no-progress"]) == 0
    assert seen["progress"] is False
    assert main(["demo", "--out", str(tmp_path / "d")]) == 0
    assert seen["progress"] is True
