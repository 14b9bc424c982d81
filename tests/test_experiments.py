"""The experiment grid: the Table 3 writer, and reproduce end to end with both executors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from daor.common.vocabulary import POLICY_KEYS
from daor.evaluation.statistics import mean_ci
from daor.evaluation.table import (
    PAPER_TABLE3,
    claim_differences,
    long_rows,
    markdown_table,
    paired_differences,
    read_results_csv,
    results_csv,
)
from daor.experiments.reproduce import reproduce


def summary(variant: str, seed: int, daor: list[float], random: list[float], oracle=None):
    s = {"name": f"{variant}-left-s{seed}", "variant": variant, "arm": "left", "seed": seed,
         "daor": daor, "random": random}
    if oracle is not None:
        s["oracle"] = oracle
    return s


def test_table_means_cis_bold_and_paper_rows() -> None:
    summaries = [
        summary("DN", 0, [0.40, 0.50], [0.40, 0.44], oracle=[0.40, 0.90]),
        summary("DN", 1, [0.42, 0.54], [0.42, 0.46], oracle=[0.42, 0.92]),
        summary("NB", 0, [0.30, 0.35], [0.30, 0.33]),
    ]
    rows = long_rows(summaries)
    assert len(rows) == 2 * 2 * 3 + 2 * 2  # DN: 3 policies × 2 seeds × 2 steps; NB: 2 × 2
    md = markdown_table(rows)
    ours = md.split("Paired difference")[0]
    lines = {line.split(" | ")[0].strip("| "): line for line in ours.splitlines() if "|" in line}
    # two seeds: half-width t(0.975, 1) · s / √2 = 12.706 · s / √2
    assert "**41.0 ± 12.7**" in lines["DN-DAOR"] and "**52.0 ± 25.4**" in lines["DN-DAOR"]
    assert "45.0 ± 12.7" in lines["DN-Rnd"] and "**" not in lines["DN-Rnd"].split("|")[3]
    assert "**" not in lines["DN-Oracle"]  # the oracle sees the label: never bold
    assert "| 30.0 | 33.0 |" in lines["NB-Rnd"]  # one seed: no interval
    assert ours.index("| NB-Rnd |") < ours.index("| DN-DAOR |") < ours.index("| DN-Oracle |")
    for name, values in PAPER_TABLE3["left"].items():
        assert f"| {name} | " + " | ".join(f"{v:.1f}" for v in values) + " |" in md
    assert read_results_csv(results_csv(rows)) == [
        {**r, "accuracy": pytest.approx(r["accuracy"])} for r in rows
    ]


def test_paired_differences_to_random_with_cis() -> None:
    summaries = [
        summary("DN", s, [0.40, 0.40 + d], [0.40, 0.40], oracle=[0.40, 0.30 + d])
        for s, d in enumerate((0.06, 0.08, 0.07))
    ]
    diffs = paired_differences(long_rows(summaries))["left"]
    assert set(diffs) == {"DN-DAOR", "DN-Oracle"}
    assert diffs["DN-DAOR"]["mean"].tolist() == pytest.approx([0.0, 7.0])
    # s = 1 point over 3 seeds: 4.303 · 1 / √3 = 2.484
    assert diffs["DN-DAOR"]["ci"][1] == pytest.approx(4.303 / np.sqrt(3))
    md = markdown_table(long_rows(summaries))
    diff_rows = md.split("Paired difference")[1].split("Paper, GERMS")[0]
    assert "| DN-DAOR | +0.0 ± 0.0 | **+7.0 ± 2.5** |" in diff_rows
    assert "| DN-Oracle | +0.0 ± 0.0 | -3.0 ± 2.5 |" not in diff_rows  # -3 excludes 0: bold
    assert "**-3.0 ± 2.5**" in diff_rows
    assert mean_ci(np.array([[1.0, 2.0]]))[1].tolist() == [pytest.approx(np.nan, nan_ok=True)] * 2


def test_the_papers_claims_as_paired_differences() -> None:
    """(a) DR-Rnd − NB-Rnd and DN-Rnd − NB-Rnd, (b) DN-DAOR − DN-Rnd, (c) each DN row after t
    actions − after 0, paired by seed, with known answers."""
    summaries = []
    for s, d in enumerate((0.02, 0.04, 0.03)):
        summaries += [
            summary("NB", s, [0.30, 0.36], [0.30, 0.35]),
            summary("DR", s, [0.30 + d, 0.40], [0.30 + d, 0.38 + d]),
            summary("DN", s, [0.31 + d, 0.45 + d], [0.31 + d, 0.41 + d]),
        ]
    claims = claim_differences(long_rows(summaries))["left"]
    assert list(claims) == ["(a) DR-Rnd − NB-Rnd", "(a) DN-Rnd − NB-Rnd",
                            "(b) DN-DAOR − DN-Rnd", "(c) DN-Rnd after t − after 0",
                            "(c) DN-DAOR after t − after 0"]
    assert claims["(a) DR-Rnd − NB-Rnd"]["mean"].tolist() == pytest.approx([3.0, 6.0])
    assert claims["(a) DN-Rnd − NB-Rnd"]["mean"].tolist() == pytest.approx([4.0, 9.0])
    assert claims["(a) DN-Rnd − NB-Rnd"]["ci"][0] == pytest.approx(4.303 / np.sqrt(3))
    assert claims["(b) DN-DAOR − DN-Rnd"]["mean"].tolist() == pytest.approx([0.0, 4.0])
    assert claims["(b) DN-DAOR − DN-Rnd"]["ci"][1] == pytest.approx(0.0, abs=1e-9)
    assert claims["(c) DN-Rnd after t − after 0"]["mean"].tolist() == pytest.approx([0.0, 10.0])
    assert claims["(c) DN-DAOR after t − after 0"]["mean"].tolist() == pytest.approx([0.0, 14.0])
    md = markdown_table(long_rows(summaries))
    assert "| (b) DN-DAOR − DN-Rnd | +0.0 ± 0.0 | **+4.0 ± 0.0** |" in md
    only_dn = claim_differences(long_rows([summary("DN", 0, [0.3, 0.4], [0.3, 0.35])]))["left"]
    assert "(a) DN-Rnd − NB-Rnd" not in only_dn and "(b) DN-DAOR − DN-Rnd" in only_dn
    assert "DN-DAOR − DN-InfoGain" not in only_dn  # InfoGain was not run
    heuristic = [{**summary("DN", s, [0.3, 0.4 + d], [0.3, 0.35]), "infogain": [0.3, 0.42]}
                 for s, d in enumerate((0.01, 0.03, 0.05))]
    against = claim_differences(long_rows(heuristic))["left"]["DN-DAOR − DN-InfoGain"]
    assert against["mean"].tolist() == pytest.approx([0.0, 1.0])
    assert against["ci"][1] == pytest.approx(4.303 * 2.0 / np.sqrt(3))


@pytest.fixture()
def keep_threads():
    """Runs with `threads` set change torch's thread count for the process: restore it."""
    import torch

    n = torch.get_num_threads()
    yield
    torch.set_num_threads(n)


@pytest.mark.slow
def test_reproduce_local_then_ray_give_the_same_table(toy_path: Path, tmp_path: Path,
                                                      capsys, keep_threads) -> None:
    # the same thread count in both executors: the same arithmetic, so the same bits
    options = dict(seeds=1, arms=["left"], overrides={"trunk_epochs": 1, "head_iterations": 1,
                                                     "head_batch": 4},
                   variants=("NB", "DN"), threads=1)
    local, md_local = reproduce(str(toy_path), str(tmp_path / "local"), **options)
    assert {s["name"] for s in local} == {"NB-left-s0", "DN-left-s0"}
    for name in ("table.md", "results.csv", "experiment.json"):
        assert (tmp_path / "local" / name).exists()
    assert (tmp_path / "local/runs/DN-left-s0/eval/daor-norevisit-train.json").exists()
    # A rerun finds the finished runs and does not train again.
    before = (tmp_path / "local/runs/NB-left-s0/model.safetensors").stat().st_mtime_ns
    capsys.readouterr()
    _, md_again = reproduce(str(toy_path), str(tmp_path / "local"), **options)
    assert "2 of 2 runs already finished" in capsys.readouterr().err
    assert (tmp_path / "local/runs/NB-left-s0/model.safetensors").stat().st_mtime_ns == before
    assert md_again == md_local
    pytest.importorskip("ray")
    _, md_ray = reproduce(str(toy_path), str(tmp_path / "ray"), executor="ray", **options)
    assert md_ray == md_local
    ray_csv = (tmp_path / "ray/results.csv").read_text()
    assert ray_csv == (tmp_path / "local/results.csv").read_text()


def _files(root: Path) -> dict[str, bytes]:
    """Every file under `root`, by relative path, with its bytes."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != ".daor-lock"}


@pytest.mark.slow
def test_reproduce_into_another_experiment_refuses_or_extends(toy_path: Path, tmp_path: Path,
                                                              capsys) -> None:
    """A folder of other options, store, preset or first seed is refused in one line and left
    as it was; more seeds, arms, variants or policies extend it, and a call asking for less
    runs and tables all of it: no run or row drops out, none of other options is tabled."""
    from daor.common.errors import InputError
    from daor.data.sim.toy import make_toy
    from daor.data.store.tracks import write_store

    exp = tmp_path / "exp"
    tiny = {"trunk_epochs": 1, "head_iterations": 1, "head_batch": 4}
    options = dict(seeds=1, arms=["left"], overrides=tiny, variants=("NB",),
                   policies=("random", "daor"))
    reproduce(str(toy_path), str(exp), **options)
    before = _files(exp)
    other_store = write_store(tmp_path / "other.h5", make_toy(seed=1))
    for change, match in (({"overrides": {**tiny, "trunk_lr": 0.01}}, "training options"),
                          ({"preset_name": "paper"}, "the preset"),
                          ({"base_seed": 3}, "the first seed"),
                          ({"data": str(other_store)}, "another store")):
        data = change.pop("data", str(toy_path))
        with pytest.raises(InputError, match=match):
            reproduce(data, str(exp), **{**options, **change})
        assert _files(exp) == before, change

    summaries, _ = reproduce(str(toy_path), str(exp), **{**options, "variants": ("DN",)})
    assert {s["name"] for s in summaries} == {"NB-left-s0", "DN-left-s0"}
    assert all(_files(exp)[k] == v for k, v in before.items() if k.startswith("runs/NB"))
    capsys.readouterr()
    summaries, _ = reproduce(str(toy_path), str(exp), **options)  # asks for NB alone
    assert {s["name"] for s in summaries} == {"NB-left-s0", "DN-left-s0"}
    assert "holds a larger experiment than asked" in capsys.readouterr().err
    rows = read_results_csv((exp / "results.csv").read_text())
    assert {(r["variant"], r["policy"]) for r in rows} == {
        (v, p) for v in ("NB", "DN") for p in ("random", "daor")}

    config = exp / "runs" / "DN-left-s0" / "config.json"  # a run of other options put there
    config.write_text(config.read_text().replace('"trunk_lr": 0.001', '"trunk_lr": 0.002'))
    with pytest.raises(InputError, match="other options than those given \\(trunk_lr\\)"):
        reproduce(str(toy_path), str(exp), **options)


def test_reproduce_policies_take_keys_or_labels_and_always_keep_daor_and_random() -> None:
    from daor.cli import build_parser
    from daor.cli.experiments import grid_policies

    args = build_parser().parse_args(["reproduce", "--data", "s.h5", "--out", "e",
                                      "--policies", "InfoGain", "seq"])
    assert args.policies == ["infogain", "sequential"]
    assert grid_policies(args.policies) == ("random", "daor", "sequential", "infogain")
    every = build_parser().parse_args(["reproduce", "--data", "s.h5", "--out", "e"]).policies
    assert grid_policies(every) == POLICY_KEYS
