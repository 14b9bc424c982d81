"""The benchmarks' report: the headline keys of the results and the table, from the results
dictionary alone (torch-free, so that a stored result renders anywhere). A section missing from
the results (one that ran before it existed, say) has no rows.

    python benchmarks/report.py benchmarks/results/bench_full_2026-12-12_idle.json
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from goals import DECISION_MEDIAN, ENV_TRANSITIONS, LIVE_STEPS, ONNX_DECISION_MEDIAN, Goal
from goals import TRAIN_VS_BARE_CNN as TRAIN_GOAL

ROW = "{:<44} {:>16} {:>16}"
BATCH_ROW = "{:>6} {:>12} {:>16}"
CLASSES_ROW = "{:>6} {:>8} {:>22} {:>10} {:>20} {:>10}"


def headline(results: dict) -> dict:
    """The top-level keys of the JSON (dirichlet on CPU for the training ones)."""
    cpu = results["train"]["cpu"]
    return {
        "train_images_per_s": cpu["dirichlet"]["train_images_per_s"],
        "bare_cnn_images_per_s": cpu["bare_cnn_images_per_s"],
        "train_vs_bare_cnn": cpu["dirichlet"]["train_vs_bare_cnn"],
        "cnn_fraction_of_matmul": cpu["cnn_fraction_of_matmul"],
        **{k: results["quick_model"][k] for k in ("quick_model_seconds",
                                                  "trunk_fraction_of_matmul",
                                                  "head_phase_seconds")},
        "env_transitions_per_s": {k: results["env"][k] for k in ("plain", "no_revisit")},
        "decision_latency_ms": {k: results["latency"][k] for k in ("median", "p99")},
        "sim_frames_per_s": results["sim"].get("frames_per_s"),
        "live_steps_per_s": results["live"].get("steps_per_s"),
        "live_vector_steps_per_s": results["live"].get("vector_steps_per_s"),
        "store_open_s": results["store"]["open_s"],
        "store_load_s": results["store"]["load_s"],
    }


def _fmt(x: float | None) -> str:
    """A measured number for the table: whole above 100, 3 significant digits below."""
    if x is None:
        return "unavailable"
    return f"{x:,.0f}" if abs(x) >= 100 else f"{x:.3g}"


def _row(label: str, value: str, goal: Goal | None = None) -> str:
    """One line of the measures: label, value and, for a goal's row, the goal."""
    return ROW.format(label, value, goal.shown if goal is not None else "")


def _header(results: dict) -> list[str]:
    """Date, machine, load average and what an image is, then the measures' header."""
    m = results["meta"]
    return [f"daor benchmarks ({'quick' if m['quick'] else 'full'}) {m['date']}",
            f"{m['machine']['cpu']}, {m['machine']['cores']} cores, "
            f"torch {m['machine']['torch']}, {m['machine']['threads']} threads; "
            f"load average {m['load_average_start']} -> "
            f"{m['load_average_end']}", results["image_definition"], "",
            ROW.format("measure", "value", "goal")]


def _train_rows(train: dict) -> list[str]:
    """Section `train`: each device's rows, or `unavailable`."""
    return [line for device, r in train.items()
            for line in (_device_rows(device, r) if r is not None
                         else [_row(f"train [{device}]", "unavailable")])]


def _device_rows(device: str, r: dict) -> list[str]:
    """One device: each encoding's full step against the bare CNN step, and the CNN's FLOP/s."""
    lines = [line for enc in ("dirichlet", "nb") for line in (
        _row(f"train images/s, batch 128 [{device}, {enc}]", _fmt(r[enc]["train_images_per_s"])),
        _row(f"  {TRAIN_GOAL.label} [{enc}]", f"{r[enc]['train_vs_bare_cnn']:.3f}", TRAIN_GOAL))]
    return [*lines,
            _row(f"bare CNN images/s [{device}]", _fmt(r["bare_cnn_images_per_s"])),
            _row(f"CNN GFLOP/s / matmul GFLOP/s [{device}]",
                 f"{r['cnn_flops_per_s'] / 1e9:.1f} / {r['matmul_flops_per_s'] / 1e9:.1f}"),
            _row("  CNN fraction of matmul", f"{r['cnn_fraction_of_matmul']:.3f}")]


def _quick_model_rows(q: dict) -> list[str]:
    """Section `quick_model`: the model end to end and its phases."""
    return [_row(f"quick model s, end to end ({q['store']})", f"{q['quick_model_seconds']:.1f}"),
            _row("  trunk phase s / value phase s / heads s",
                 f"{q['trunk_seconds']:.1f} / {q['value_phase_seconds']:.1f} / "
                 f"{q['head_phase_seconds']:.1f}"),
            _row("  trunk phase fraction of matmul", f"{q['trunk_fraction_of_matmul']:.3f}")]


def _env_rows(e: dict) -> list[str]:
    """Section `env`: plain and no-revisit transitions per second."""
    return [_row(f"{ENV_TRANSITIONS.label}, plain", _fmt(e["plain"]), ENV_TRANSITIONS),
            _row(f"{ENV_TRANSITIONS.label}, no-revisit", _fmt(e["no_revisit"]), ENV_TRANSITIONS)]


def _latency_rows(lat: dict) -> list[str]:
    """Section `latency`: torch's best mode, its p99, and onnxruntime where it ran."""
    lines = [_row(f"{DECISION_MEDIAN.label} ({lat['mode']})", f"{lat['median']:.3f}",
                  DECISION_MEDIAN),
             _row("decision latency ms, p99", f"{lat['p99']:.3f}")]
    if lat.get("onnxruntime"):
        lines.append(_row(ONNX_DECISION_MEDIAN.label, f"{lat['onnxruntime']['median']:.3f}",
                          ONNX_DECISION_MEDIAN))
    return lines


def _sim_rows(sim: dict) -> list[str]:
    """Section `sim`: the simulator's frames per second."""
    return [_row("sim frames/s (1 process)", _fmt(sim.get("frames_per_s")))]


def _live_rows(live: dict) -> list[str]:
    """Section `live`: one process, then the vector environment."""
    return [_row(LIVE_STEPS.label, _fmt(live.get("steps_per_s")), LIVE_STEPS),
            _row(f"live env steps/s ({live.get('vector_processes')} processes, vector)",
                 _fmt(live.get("vector_steps_per_s")))]


def _store_rows(s: dict) -> list[str]:
    """Section `store`: opening and loading."""
    return [_row(f"store open s ({s['frames']} frames)", f"{s['open_s']:.4f}"),
            _row(f"store load s ({s['frames']} frames)", f"{s['load_s']:.3f}")]


def _scaling_lines(scaling: dict) -> list[str]:
    """Section `scaling`: its two tables, by batch and by classes."""
    lines = ["", "scaling with batch (full step, dirichlet, C=10):",
             BATCH_ROW.format("batch", "images/s", "peak RSS MiB")]
    lines += [BATCH_ROW.format(r["batch"], _fmt(r.get("images_per_s")),
                               r.get("peak_rss_delta_mib", "; ".join(r.get("error", []))))
              for r in scaling["by_batch"]]
    lines += ["", "scaling with classes (dirichlet, H=10 actions):",
              CLASSES_ROW.format("C", "C x H", "belief+head ms/iter", "MiB", "full b16 images/s",
                                 "MiB")]
    return lines + [_classes_line(r) for r in scaling["by_classes"]]


def _classes_line(r: dict) -> str:
    """One class count: the belief layer alone at batch 128 and the full step at batch 16."""
    b, f = r["belief_b128"], r.get("full_b16", {})
    return CLASSES_ROW.format(
        r["classes"], b.get("dirichlet_units", ""),
        f"{b['seconds_per_iteration'] * 1e3:.1f}" if "seconds_per_iteration" in b else "error",
        b.get("peak_rss_delta_mib", ""), _fmt(f.get("images_per_s")) if f else "-",
        f.get("peak_rss_delta_mib", "-"))


#: The table's sections in order: the results' key and its rows.
SECTION_ROWS: tuple[tuple[str, Callable[[dict], list[str]]], ...] = (
    ("train", _train_rows), ("quick_model", _quick_model_rows), ("env", _env_rows),
    ("latency", _latency_rows), ("sim", _sim_rows), ("live", _live_rows),
    ("store", _store_rows),
)


def table(results: dict) -> str:
    """The human-readable summary: the sections' rows, the scaling tables, the goals met."""
    lines = _header(results)
    for name, rows in SECTION_ROWS:
        if name in results:
            lines += rows(results[name])
    if "scaling" in results:
        lines += _scaling_lines(results["scaling"])
    if "goals" in results:
        lines += ["", "goals: " + ", ".join(f"{k}={'met' if v else 'NOT met'}"
                                            for k, v in results["goals"].items())]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description="the table of a stored benchmark result")
    parser.add_argument("json", type=Path, help="a JSON written by benchmarks/run.py --json")
    print(table(json.loads(parser.parse_args().json.read_text())))


if __name__ == "__main__":
    main()
