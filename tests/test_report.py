"""`daor report`: the figures and the self-contained HTML page of an experiment directory."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from daor.cli import main
from daor.common.errors import InputError
from daor.evaluation.document import Cell, Heading, Paragraph, Table, to_markdown
from daor.evaluation.results import eval_name
from daor.evaluation.table import long_rows, results_csv
from daor.report import write_report
from daor.report.html_page import document_html
from daor.report.policy_graph import pooled, transition_widths

ACTIONS = [s * math.pi / d for s in (-1, 1) for d in (4, 8, 16, 32, 64)]
ACTIONS.sort()
STEPS, H = 3, len(ACTIONS)
POLICIES = ("random", "daor", "sequential", "infogain", "oracle")


def _evaluation(policy: str, split: str, no_revisit: bool, rng: np.random.Generator) -> dict:
    episodes = 12
    actions = rng.integers(0, H, size=(episodes, STEPS))
    counts = [np.bincount(actions[:, t], minlength=H).tolist() for t in range(STEPS)]
    trans = [np.bincount(actions[:, t] * H + actions[:, t + 1], minlength=H * H)
             .reshape(H, H).tolist() for t in range(STEPS - 1)]
    samples = [{"frames": [int(f) for f in rng.integers(0, 48, STEPS + 1)],
                "angles": rng.uniform(-3, 3, STEPS + 1).tolist(),
                "actions": actions[i].tolist(), "label": i % 4,
                "predicted": rng.integers(0, 4, STEPS + 1).tolist(),
                "true_posterior": rng.uniform(0, 1, STEPS + 1).tolist()} for i in range(8)]
    acc = np.clip(0.3 + 0.05 * np.arange(STEPS + 1) + rng.normal(0, 0.02, STEPS + 1), 0, 1)
    return {"policy": policy, "no_revisit": no_revisit, "horizon": STEPS, "split": split,
            "episodes": episodes, "accuracy": acc.tolist(), "action_counts": counts,
            "transitions": trans, "actions": ACTIONS,
            "class_names": ["toy0", "toy1", "toy2", "toy3"], "samples": samples}


def _run(root: Path, variant: str, seed: int, rng: np.random.Generator) -> str:
    name = f"{variant}-left-s{seed}"
    run = root / "runs" / name
    (run / "eval").mkdir(parents=True)
    no_revisit = variant == "DN"
    (run / "config.json").write_text(json.dumps({"arm": "left", "seed": seed,
                                                 "no_revisit": no_revisit}))
    lines = ["iteration,losses/total,losses/rl,losses/cl,losses/dirichlet_nll,train/accuracy"]
    lines += [f"{i},{3 - i / 10},{1 - i / 30},{2 - i / 20},"
              f"{0 if variant == 'NB' else -i / 5 + rng.normal()},{0.25 + i / 50}"
              for i in range(1, 21)]
    (run / "metrics.csv").write_text("\n".join(lines) + "\n")
    evals = [(p, "test") for p in POLICIES] + [("daor", "train")]
    for policy, split in evals:
        path = run / "eval" / f"{eval_name(policy, no_revisit, split)}.json"
        path.write_text(json.dumps(_evaluation(policy, split, no_revisit, rng)))
    return name


@pytest.fixture(scope="module")
def experiment(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A hand-written experiment directory: NB, DR and DN, two seeds, the left arm."""
    from daor.data.sim.toy import make_toy
    from daor.data.store.tracks import write_store

    root = tmp_path_factory.mktemp("exp")
    store = write_store(root / "toy.h5", make_toy(seed=0, frames_per_track=6))
    rng = np.random.default_rng(0)
    runs = [_run(root, v, s, rng) for v in ("NB", "DR", "DN") for s in (0, 1)]
    (root / "experiment.json").write_text(json.dumps({
        "data": str(store), "seeds": 2, "arms": ["left"], "preset": "quick",
        "variants": ["NB", "DR", "DN"], "policies": list(POLICIES), "overrides": {},
        "runs": runs}))
    return root


@pytest.fixture(scope="module", autouse=True)
def _low_dpi():
    """Small PNGs: the tests check what is drawn, not how sharp it is."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("daor.report.style.DPI", 40)
        yield


@pytest.fixture(scope="module")
def page(experiment: Path) -> str:
    return write_report(experiment).read_text()


FIGURES = ("accuracy-left", "policy-train-left", "policy-test-left", "training-curves",
           "views-left")


def test_page_is_self_contained_and_has_every_figure(experiment: Path, page: str) -> None:
    assert page.startswith("<!DOCTYPE html>")
    sources = re.findall(r'src="([^"]*)"', page)
    text = re.sub(r'src="data:image/png;base64,[A-Za-z0-9+/=]+"', "", page)
    assert "http" not in text and "src=" not in text and "<link" not in text
    assert len(sources) == len(FIGURES)
    assert all(s.startswith("data:image/png;base64,") for s in sources)
    for name in FIGURES:
        assert f'id="{name}"' in page
        png = experiment / "figures" / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "<table>" in page and "DN-DAOR" in page and "<strong>" in page
    assert not list(experiment.rglob(".*.tmp"))


def test_table_md_is_rewritten_from_the_runs(experiment: Path, page: str) -> None:
    md = (experiment / "table.md").read_text()
    assert "| DN-DAOR |" in md and "mean ± 95% CI over 2 seeds" in md
    assert (experiment / "results.csv").read_text().startswith("arm,variant,policy")


def test_transition_widths_are_proportional_to_counts() -> None:
    counts = np.array([[[0, 2], [4, 8]], [[1, 0], [0, 0]]])
    widths = transition_widths(counts, max_width=10.0)
    assert widths.shape == counts.shape
    assert widths.max() == 10.0 and widths[0, 0, 0] == 0.0
    nonzero = counts > 0
    assert np.allclose(widths[nonzero] / counts[nonzero], 10.0 / 8)
    assert not transition_widths(np.zeros((1, 2, 2))).any()


def test_pooled_sums_over_seeds() -> None:
    rng = np.random.default_rng(1)
    a, b = (_evaluation("daor", "test", True, rng) for _ in range(2))
    p = pooled([a, b])
    assert p["episodes"] == 24
    assert np.array_equal(p["transitions"], np.add(a["transitions"], b["transitions"]))
    assert p["action_counts"].sum() == 24 * STEPS


def test_a_results_document_renders_as_html_and_markdown() -> None:
    doc = [Heading("T"), Table(["a", "b"], [[Cell("x"), Cell("1 < 2", bold=True)]]),
           Paragraph("end `code`")]
    out = document_html(doc)
    assert out.splitlines()[0] == "<h3>T</h3>" and "<th>a</th>" in out
    assert "<td><strong>1 &lt; 2</strong></td>" in out and "<p>end <code>code</code></p>" in out
    assert to_markdown(doc) == "# T\n\n| a | b |\n|---|---|\n| x | **1 < 2** |\n\nend `code`\n"


def test_results_csv_alone_gives_the_accuracy_figure(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    summaries = [{"variant": v, "arm": "right", "seed": s,
                  **{p: _evaluation(p, "test", False, rng)["accuracy"] for p in POLICIES}}
                 for v in ("NB", "DR") for s in (0, 1)]
    (tmp_path / "results.csv").write_text(results_csv(long_rows(summaries)))
    out = write_report(tmp_path, tmp_path / "elsewhere" / "page.html")
    text = out.read_text()
    assert 'id="accuracy-right"' in text and "no run directories" in text
    assert (tmp_path / "figures" / "accuracy-right.png").exists()


def test_missing_or_empty_directory_is_an_input_error(tmp_path: Path, capsys) -> None:
    with pytest.raises(InputError, match="no such experiment directory"):
        write_report(tmp_path / "nope")
    with pytest.raises(InputError, match="holds no results"):
        write_report(tmp_path)
    assert main(["report", str(tmp_path / "nope")]) == 2
    assert "no such experiment directory" in capsys.readouterr().err


def test_live_evaluations_sit_beside_the_recorded_ones(experiment: Path, tmp_path: Path) -> None:
    """Known answer: recorded, live and their paired difference, mean ± CI over two runs."""
    import shutil

    from daor.report.experiment import Experiment
    from daor.report.live_table import live_table

    root = tmp_path / "exp"
    shutil.copytree(experiment, root)
    assert live_table(Experiment.load(root)) is None  # no run has a live evaluation yet
    for seed, live in ((0, [0.5, 0.6, 0.7, 0.8]), (1, [0.3, 0.4, 0.5, 0.6])):
        run = root / "runs" / f"DN-left-s{seed}"
        rec = json.loads((run / "eval" / f"{eval_name('daor', True, 'test')}.json").read_text())
        rec["accuracy"] = [0.4, 0.5, 0.6, 0.7]
        (run / "eval" / f"{eval_name('daor', True, 'test')}.json").write_text(json.dumps(rec))
        (run / "eval" / f"{eval_name('daor', True, 'live')}.json").write_text(json.dumps(
            {"policy": "daor", "no_revisit": True, "steps": 3,  # the key under its older name
             "split": "live", "episodes": 10, "accuracy": live}))
    table = live_table(Experiment.load(root))
    lines = table.splitlines()
    assert lines[0] == "### Left arm: recorded and live accuracy (%)"
    assert "| DN-DAOR recorded | 2 | 40.0 ± 0.0 | 50.0 ± 0.0 | 60.0 ± 0.0 | 70.0 ± 0.0 |" in lines
    # live: means 40, 50, 60, 70 with sd 14.14 → half-width 12.706 · 14.14 / √2 = 127.1
    wide = " | ".join(f"{m:.1f} ± 127.1" for m in (40, 50, 60, 70))
    assert f"| DN-DAOR live | 2 | {wide} |" in lines
    assert any(line.startswith("| DN-DAOR live − recorded | 2 | +0.0 ± 127.1") for line in lines)
    assert "Recorded tracks and the live simulator" in write_report(root).read_text()


@pytest.mark.slow
def test_a_deleted_run_keeps_its_rows_and_is_named(experiment: Path, tmp_path: Path,
                                                   capsys) -> None:
    """A run folder deleted after results.csv was written: its rows stay, the report and one
    stderr line say so; a run of the manifest never made is named as missing."""
    import shutil

    root = tmp_path / "exp"
    shutil.copytree(experiment, root)
    write_report(root)
    before = (root / "results.csv").read_text()
    shutil.rmtree(root / "runs" / "DR-left-s1")
    manifest = json.loads((root / "experiment.json").read_text())
    manifest["runs"].append("DN-left-s2")
    (root / "experiment.json").write_text(json.dumps(manifest))
    (root / "runs" / "NB-left-s0" / "eval" / f"{eval_name('random', False, 'test')}.json").unlink()
    capsys.readouterr()
    assert main(["report", str(root)]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err == ["daor: warning: NB-left-s0: no evaluation of random in its run folder; "
                   "those rows are those of results.csv",
                   "daor: warning: DR-left-s1: its run folder is missing or not evaluated; its "
                   "rows are those of results.csv",
                   "daor: warning: DN-left-s2: in the manifest, with no results in runs/ or "
                   "results.csv"]
    assert sorted((root / "results.csv").read_text().splitlines()) == sorted(before.splitlines())
    page = (root / "report.html").read_text()
    assert "DR-left-s1: its run folder is missing" in page and "DN-left-s2: in the manifest" in page


@pytest.mark.slow
def test_no_legend_of_any_figure_covers_data(experiment: Path, monkeypatch) -> None:
    """Every figure the report draws, checked before it is saved."""
    from daor.report import figures as figure_module
    from daor.report.experiment import Experiment
    from daor.report.style import legend_overlaps, png_bytes

    checked: list[list[str]] = []

    def checked_png(fig) -> bytes:
        checked.append(legend_overlaps(fig))
        return png_bytes(fig)

    monkeypatch.setattr(figure_module, "png_bytes", checked_png)
    built = figure_module.build_figures(Experiment.load(experiment))
    assert len(checked) == len(built.items) == len(FIGURES)
    assert checked == [[] for _ in checked]


def test_the_legend_check_sees_a_legend_over_a_curve() -> None:
    from daor.report.style import legend_overlaps, report_style

    with report_style() as plt:
        fig, ax = plt.subplots()
        ax.plot([0, 1, 2], [1, 1, 1], label="flat")
        ax.legend(loc="center")  # on the line
        assert len(legend_overlaps(fig)) == 1
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2))
        assert legend_overlaps(fig) == []
        plt.close(fig)


def test_a_read_only_experiment_reports_to_out_and_is_left_as_it_is(
        experiment: Path, tmp_path: Path) -> None:
    """Another's experiment on a read-only share: without --out, one line naming the folder
    (exit 2); with it, the page (which holds the figures) goes there and the folder is
    left byte for byte as it was."""
    import shutil

    from read_only import digests, read_only

    src = tmp_path / "src"
    shutil.copytree(experiment, src)
    with read_only(src, tmp_path / "ro") as folder:
        before = digests(folder)
        with pytest.raises(InputError, match=r"cannot be written \(read-only\); pass --out"):
            write_report(folder)
        page = write_report(folder, tmp_path / "page.html")
        assert page == tmp_path / "page.html" and "<img" in page.read_text()
        assert digests(folder) == before
