"""Test accuracy against the number of actions, per arm (the paper's Figures 3 and 4)."""

from __future__ import annotations

from typing import Any

import numpy as np

from daor.common.vocabulary import DAOR, POLICY_CHOICES, RANDOM, REFERENCE_POLICIES, VARIANT_NAMES
from daor.evaluation.table import aggregate, long_rows, row_name
from daor.report.style import (
    POLICY_LINES,
    POLICY_NAMES,
    POLICY_STYLES,
    legend_below,
    report_style,
    variant_colour,
)

Curves = dict[str, dict[str, np.ndarray]]  # row name ("DN-DAOR") → {"mean", "ci", "n", ...}
#: (title, variants compared) of the variant panels, as in the paper's Figures 3 and 4.
VARIANT_PANELS = (("NB vs DR: state encoding", ("NB", "DR")),
                  ("DR vs DN: revisits", ("DR", "DN")))
BASELINES = POLICY_CHOICES


def accuracy_by_arm(summaries: list[dict[str, Any]]) -> dict[str, Curves]:
    """arm → row → mean, 95% CI half-width (percent, over seeds) and n, from per-run
    summaries."""
    return aggregate(long_rows(summaries))


row = row_name


def baseline_variant(curves: Curves) -> str | None:
    """The variant whose extra baselines are shown: DN (the paper's best), else the last."""
    present = [v for v in VARIANT_NAMES if row(v, DAOR) in curves]
    return present[-1] if present else None


def _plot(ax: Any, curve: dict[str, np.ndarray], shift: float, label: str,
          **style: Any) -> None:
    x = np.arange(len(curve["mean"])) + shift
    style = {"capsize": 2.5, "markersize": 4.5, "linewidth": 1.6, "elinewidth": 0.9, **style}
    ax.errorbar(x, curve["mean"], yerr=curve["ci"] if curve["n"] > 1 else None, label=label,
                **style)


def _variant_panel(ax: Any, curves: Curves, variants: tuple[str, ...]) -> bool:
    series = [(v, p) for v in variants for p in POLICY_LINES if row(v, p) in curves]
    for i, (v, p) in enumerate(series):
        ls, marker = POLICY_LINES[p]
        _plot(ax, curves[row(v, p)], 0.05 * (i - (len(series) - 1) / 2), row(v, p),
              color=variant_colour(v), linestyle=ls, marker=marker,
              markerfacecolor="white" if p == RANDOM else variant_colour(v))
    return bool(series)


def _baseline_panel(ax: Any, curves: Curves, variant: str) -> bool:
    series = [p for p in BASELINES if row(variant, p) in curves]
    for i, p in enumerate(series):
        style = dict(POLICY_STYLES[p])
        if p in REFERENCE_POLICIES:
            style.update(alpha=0.75, linewidth=1.2)
        _plot(ax, curves[row(variant, p)], 0.05 * (i - (len(series) - 1) / 2),
              f"{variant}-{POLICY_NAMES[p]}", **style)
    return bool(series)


def _finish_axes(ax: Any, steps: int, chance: float | None, title: str) -> None:
    if chance is not None:
        ax.axhline(chance, color="#999999", linewidth=0.8, linestyle=":", zorder=0)
        ax.annotate("chance", (-0.25, chance), xytext=(0, 2), textcoords="offset points",
                    fontsize=7.5, color="#777777", ha="left", va="bottom")
    ax.set_xticks(range(steps))
    ax.set_xlim(-0.3, steps - 0.7)
    ax.set_xlabel("Number of actions (views after the first)")
    ax.set_ylabel("Test accuracy (%)")
    ax.set_title(title, loc="left")
    if ax.get_legend_handles_labels()[1]:
        legend_below(ax)


def accuracy_figure(curves: Curves, arm: str, chance: float | None = None) -> Any:
    """One figure for `arm`: NB vs DR and DR vs DN (DAOR and Rnd) where both of a pair were
    run, and the extra baselines."""
    panels: list[tuple[str, Any]] = [(t, ("variants", vs)) for t, vs in VARIANT_PANELS
                                     if all(row(v, DAOR) in curves for v in vs)]
    base = baseline_variant(curves)
    if base is not None:
        panels.append((f"{base}: all policies", ("baselines", base)))
    steps = len(next(iter(curves.values()))["mean"])
    seeds = max(int(c["n"]) for c in curves.values())
    with report_style() as plt:
        n = max(len(panels), 1)  # one panel is widened to hold the figure's title
        fig, axes = plt.subplots(1, n, figsize=(max(4.3 * n, 7.0), 4.6),
                                 squeeze=False, sharey=True)
        for k, (ax, (title, (kind, what))) in enumerate(zip(axes[0], panels, strict=False)):
            if kind == "variants":
                _variant_panel(ax, curves, what)
            else:
                _baseline_panel(ax, curves, what)
            _finish_axes(ax, steps, chance, f"({'abc'[k]}) {title}")
            if k:
                ax.set_ylabel("")
                ax.tick_params(labelleft=True)
        spread = f"mean ± 95% CI over {seeds} seeds" if seeds > 1 else "one seed"
        fig.suptitle(f"{arm.capitalize()} arm: test accuracy against the number of actions "
                     f"({spread})", fontsize=11.5)
        fig.tight_layout()
    return fig
