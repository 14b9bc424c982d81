"""The report's look: one colour per variant and per policy, paper-sized fonts, PNG output."""

from __future__ import annotations

import contextlib
import io
from collections.abc import Iterator
from typing import Any

from daor.common.vocabulary import BTS, DAOR, INFOGAIN, ORACLE, POLICIES, RANDOM, SEQUENTIAL

DPI = 160
#: One colour per state encoding (variant), used in every figure.
VARIANT_COLOURS = {"NB": "#1f77b4", "DR": "#d95f02", "DN": "#1b9e77"}
#: One colour and line style per policy, for panels that compare policies of one variant.
POLICY_STYLES: dict[str, dict[str, Any]] = {
    DAOR: {"color": "#222222", "linestyle": "-", "marker": "o"},
    RANDOM: {"color": "#7f7f7f", "linestyle": "--", "marker": "s"},
    SEQUENTIAL: {"color": "#7570b3", "linestyle": "-.", "marker": "^"},
    INFOGAIN: {"color": "#e7298a", "linestyle": ":", "marker": "D"},
    BTS: {"color": "#e6ab02", "linestyle": "-", "marker": "v"},
    ORACLE: {"color": "#66a61e", "linestyle": (0, (5, 2)), "marker": "*"},
}
POLICY_NAMES = {k: p.legend for k, p in POLICIES.items()}
#: Within a variant panel, the policy is told by line style and marker.
POLICY_LINES = {DAOR: ("-", "o"), RANDOM: ("--", "s")}
CORRECT, WRONG = "#1a9850", "#d73027"

RC = {
    "font.size": 10, "axes.titlesize": 11, "axes.labelsize": 10, "legend.fontsize": 8.5,
    "xtick.labelsize": 9, "ytick.labelsize": 9, "axes.spines.top": False,
    "axes.spines.right": False, "axes.grid": True, "grid.alpha": 0.3, "grid.linewidth": 0.6,
    "legend.frameon": False, "savefig.dpi": DPI, "figure.dpi": 100,
}


def legend_below(ax: Any, columns: int = 2, **kwargs: Any) -> None:
    """The axes' legend under its x label, outside the axes, where it can cover no data."""
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=columns, **kwargs)


def _densified(points: Any, per_segment: int = 16) -> Any:
    """Display points along a polyline (N, 2), `per_segment` between each pair."""
    import numpy as np

    if len(points) < 2:
        return points
    t = np.linspace(0.0, 1.0, per_segment, endpoint=False)[None, :, None]
    steps = points[:-1, None, :] + t * (points[1:, None, :] - points[:-1, None, :])
    return np.concatenate([steps.reshape(-1, 2), points[-1:]])


def drawn_points(fig: Any) -> Any:
    """Display coordinates (N, 2) along every line, error bar and marker the figure's axes
    draw: what a legend must not cover."""
    import numpy as np
    from matplotlib.collections import LineCollection, PathCollection

    parts = [np.zeros((0, 2))]
    for ax in fig.axes:
        for line in ax.lines:
            xy = line.get_transform().transform(np.asarray(line.get_xydata(), dtype=float))
            parts.append(_densified(xy[np.isfinite(xy).all(1)]))
        for coll in ax.collections:
            if isinstance(coll, LineCollection):
                for seg in coll.get_segments():
                    parts.append(_densified(coll.get_transform().transform(seg)))
            elif isinstance(coll, PathCollection):
                parts.append(coll.get_offset_transform().transform(coll.get_offsets()))
    return np.concatenate(parts)


def legend_overlaps(fig: Any) -> list[str]:
    """'TITLE: N points' for each legend of `fig` that covers drawn data (none is right)."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    points = drawn_points(fig)
    legends = [(ax.get_title(loc="left") or ax.get_title(), ax.get_legend())
               for ax in fig.axes] + [("figure", leg) for leg in fig.legends]
    out = []
    for title, legend in legends:
        if legend is None:
            continue
        box = legend.get_window_extent(renderer)
        inside = ((points[:, 0] >= box.x0) & (points[:, 0] <= box.x1)
                  & (points[:, 1] >= box.y0) & (points[:, 1] <= box.y1)).sum()
        if inside:
            out.append(f"{title}: {int(inside)} points")
    return out


def variant_colour(variant: str) -> str:
    return VARIANT_COLOURS.get(variant, "#555555")


@contextlib.contextmanager
def report_style() -> Iterator[Any]:
    """matplotlib with the Agg backend and the report's rc settings; yields pyplot."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    with plt.rc_context(RC):
        yield plt


def png_bytes(fig: Any) -> bytes:
    """The figure as PNG bytes at DPI; the figure is closed."""
    from matplotlib import pyplot as plt

    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight", pad_inches=0.08,
                    facecolor="white")
    finally:
        plt.close(fig)
    return buf.getvalue()
