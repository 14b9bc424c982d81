"""The learned policies as graphs of consecutive actions (the paper's Figures 7 and 8).

Rows are the actions (arrows on the left: length ∝ |offset|, pointing right for + and left
for −), columns the time steps 1 … steps; a line joins action a at step t to action b at step
t + 1 with a width proportional to how often that pair occurred, one colour per pair of
columns. Dot areas show how often each action was taken at each step.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from daor.env.actions import action_label
from daor.evaluation.results import horizon_of
from daor.report.style import report_style

MAX_WIDTH = 9.0
#: One colour per pair of consecutive columns (step t → t + 1).
PAIR_COLOURS = ("#1f78b4", "#e31a1c", "#33a02c", "#6a3d9a", "#ff7f00", "#b15928", "#a6cee3",
                "#fb9a99")


def transition_widths(transitions: Any, max_width: float = MAX_WIDTH) -> np.ndarray:
    """Line widths ∝ transition counts (steps−1, H, H): the most frequent pair of the whole
    graph gets `max_width`, a pair never seen 0."""
    counts = np.asarray(transitions, dtype=float)
    top = counts.max() if counts.size else 0.0
    return counts * (max_width / top) if top > 0 else np.zeros_like(counts)


def pooled(evaluations: list[dict[str, Any]]) -> dict[str, Any]:
    """Sum action counts, transitions and episodes over evaluations (e.g. seeds)."""
    first = evaluations[0]
    return {"actions": first["actions"], "horizon": horizon_of(first),
            "episodes": sum(int(e["episodes"]) for e in evaluations),
            "action_counts": sum(np.asarray(e["action_counts"], float) for e in evaluations),
            "transitions": sum(np.asarray(e["transitions"], float).reshape(
                max(horizon_of(first) - 1, 0), len(first["actions"]), len(first["actions"]))
                for e in evaluations)}


def _arrows(ax: Any, offsets: np.ndarray, centre: float, half: float) -> None:
    top = float(np.abs(offsets).max()) or 1.0
    for y, off in enumerate(offsets):
        rel = abs(off) / top
        ax.annotate("", xy=(centre + np.sign(off) * half * rel, y), xytext=(centre, y),
                    arrowprops={"arrowstyle": "-|>", "color": "#333333", "lw": 1.3,
                                "mutation_scale": 5 + 6 * rel, "shrinkA": 0, "shrinkB": 0})
        ax.text(centre - half - 0.12, y, action_label(float(off)), ha="right", va="center",
                fontsize=8.5)
    ax.axvline(centre, color="#bbbbbb", linewidth=0.6, zorder=0)
    ax.text(centre - half - 0.12, len(offsets) - 0.45, "action", ha="right", va="bottom",
            fontsize=8.5, style="italic", color="#555555")


def policy_panel(ax: Any, graph: dict[str, Any], title: str) -> None:
    """Draw one policy graph (a pooled evaluation) on `ax`."""
    offsets = np.asarray(graph["actions"], dtype=float)
    h, steps = len(offsets), int(graph["horizon"])
    widths = transition_widths(graph["transitions"])
    for t in range(widths.shape[0]):
        colour = PAIR_COLOURS[t % len(PAIR_COLOURS)]
        pairs = [(widths[t, a, b], a, b) for a in range(h) for b in range(h) if widths[t, a, b]]
        for w, a, b in sorted(pairs):
            ax.plot([t + 1, t + 2], [a, b], color=colour, linewidth=max(w, 0.4), alpha=0.75,
                    solid_capstyle="round", zorder=2)
    counts = np.asarray(graph["action_counts"], dtype=float).reshape(steps, h)
    share = counts / max(float(graph["episodes"]), 1.0)
    xs, ys = np.meshgrid(np.arange(1, steps + 1), np.arange(h), indexing="ij")
    ax.scatter(xs.ravel(), ys.ravel(), s=6, color="#cccccc", zorder=1, linewidths=0)
    used = share.ravel() > 0
    ax.scatter(xs.ravel()[used], ys.ravel()[used], s=10 + 110 * share.ravel()[used],
               color="#222222", edgecolors="white", linewidths=0.6, zorder=3)
    _arrows(ax, offsets, centre=-0.35, half=0.55)
    ax.set_xlim(-1.55, steps + 0.45)
    ax.set_ylim(-0.7, h - 0.3)
    ax.set_xticks(range(1, steps + 1))
    ax.set_yticks([])
    ax.grid(False)
    for side in ("left", "top", "right"):
        ax.spines[side].set_visible(False)
    ax.spines["bottom"].set_bounds(1, steps)
    ax.set_xlabel("Time step (action number)")
    ax.set_title(title, fontsize=10.5)


def policy_figure(panels: list[tuple[str, dict[str, Any]]], title: str) -> Any:
    """Policy graphs side by side (e.g. NB and DN), one per (panel title, pooled graph)."""
    with report_style() as plt:
        fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.4),
                                 squeeze=False)
        for ax, (name, graph) in zip(axes[0], panels, strict=True):
            policy_panel(ax, graph, name)
        fig.suptitle(title, fontsize=11.5)
        fig.text(0.5, -0.01, "Line width ∝ how often the pair of actions occurred at those two "
                 "steps (widest = most frequent); dot area ∝ share of episodes taking the "
                 "action at that step.", ha="center", va="top", fontsize=8, color="#555555")
        fig.tight_layout()
    return fig
