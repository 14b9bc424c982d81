"""Training curves: the Dirichlet negative log-likelihood (the paper's Figure 6), with the
training accuracy and the two other losses in small panels."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from daor.report.style import report_style, variant_colour

NLL = "losses/dirichlet_nll"
SMALL_PANELS = (("train/accuracy", "Training accuracy (%)", 100.0),
                ("losses/cl", "Classification loss $C_{CL}$", 1.0),
                ("losses/rl", "Action-value loss $C_{RL}$", 1.0))
ARM_LINES = {"left": "-", "right": "--"}


def smooth(y: np.ndarray, window: int) -> np.ndarray:
    """Centred running mean over `window` points (NaN-aware; shorter at the ends)."""
    y = np.asarray(y, dtype=float)
    if window <= 1 or y.size == 0:
        return y
    ok = np.isfinite(y)
    kernel = np.ones(window)
    total = np.convolve(np.where(ok, y, 0.0), kernel, mode="same")
    count = np.convolve(ok.astype(float), kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan)


def smoothing_window(iterations: int) -> int:
    """About 1/40 of the run, odd, at least 1."""
    w = max(1, iterations // 40)
    return w + 1 - w % 2


Metrics = dict[str, np.ndarray]  # one run's metrics.csv: column → values


def seed_curves(runs: list[Metrics], column: str, scale: float = 1.0
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int] | None:
    """iteration, mean and std over seeds of the smoothed `column`, and the window; None if
    no run logged it."""
    series = [(m["iteration"], m[column]) for m in runs
              if column in m and "iteration" in m and len(m[column])]
    if not series:
        return None
    n = max(len(y) for _, y in series)  # runs still training are shorter: padded with NaN
    window = smoothing_window(n)
    stack = np.full((len(series), n), np.nan)
    for k, (_, y) in enumerate(series):
        stack[k, :len(y)] = smooth(y * scale, window)
    iteration = max((x for x, _ in series), key=len)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return iteration, np.nanmean(stack, 0), np.nanstd(stack, 0), window


def _draw(ax: Any, groups: dict[tuple[str, str], list[Metrics]], column: str, scale: float,
          arms: int) -> int:
    window = 1
    for (arm, variant), runs in groups.items():
        got = seed_curves(runs, column, scale)
        if got is None:
            continue
        x, mean, std, window = got
        colour = variant_colour(variant)
        label = variant if arms == 1 else f"{variant}, {arm} arm"
        ax.plot(x, mean, color=colour, linestyle=ARM_LINES.get(arm, ":"), linewidth=1.5,
                label=f"{label} ({len(runs)} seed{'s' if len(runs) != 1 else ''})")
        if len(runs) > 1:
            ax.fill_between(x, mean - std, mean + std, color=colour, alpha=0.18, linewidth=0)
    return window


def training_figure(groups: dict[tuple[str, str], list[Metrics]]) -> Any:
    """`groups`: (arm, variant) → the metrics of its runs (seeds). Big panel: the Dirichlet
    NLL of the DR/DN runs; small panels: training accuracy, C_CL and C_RL of every variant."""
    arms = len({arm for arm, _ in groups})
    dirichlet = {k: v for k, v in groups.items() if k[1] != "NB"}
    with report_style() as plt:
        from matplotlib.ticker import MaxNLocator

        fig = plt.figure(figsize=(11.5, 6.2))
        grid = fig.add_gridspec(3, 2, width_ratios=(1.7, 1.0))
        big = fig.add_subplot(grid[:, 0])
        big.xaxis.set_major_locator(MaxNLocator(integer=True))
        window = _draw(big, dirichlet, NLL, 1.0, arms)
        big.set_xlabel("Training iteration")
        big.set_ylabel(r"Mean $-\log \mathrm{Dir}(B_t;\ \alpha_{y,a})$ (nats)")
        big.set_title("(a) Negative log-likelihood of the beliefs under the Dirichlet "
                      "belief-update layer", loc="left", fontsize=10.5)
        # no DR/DN run, or runs of the two-phase recipe, which log no such NLL
        if not big.get_legend_handles_labels()[1]:
            big.text(0.5, 0.5, "no Dirichlet NLL logged" if dirichlet else
                     "no Dirichlet (DR/DN) runs", ha="center", va="center",
                     transform=big.transAxes, color="#777777")
        for k, (column, label, scale) in enumerate(SMALL_PANELS):
            ax = fig.add_subplot(grid[k, 1], sharex=big)
            _draw(ax, groups, column, scale, arms)
            ax.set_ylabel(label, fontsize=8.5)
            ax.set_title(f"({'bcd'[k]})", loc="left", fontsize=9.5, pad=2)
            if k == len(SMALL_PANELS) - 1:
                ax.set_xlabel("Training iteration")
            else:
                ax.tick_params(labelbottom=False)
        spread = ", mean ± std over seeds" if any(len(v) > 1 for v in groups.values()) else ""
        smooth_note = f", running mean over {window} iterations" if window > 1 else ""
        fig.suptitle(f"Training curves{spread}{smooth_note}", fontsize=11.5)
        labelled: dict[str, Any] = {}  # label → its first handle, over every panel
        for ax in fig.axes:
            for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
                labelled.setdefault(label, handle)
        if labelled:  # one legend for every panel, under them all, where it covers nothing
            fig.legend(list(labelled.values()), list(labelled), loc="lower center",
                       ncol=min(len(labelled), 4))
            fig.tight_layout(rect=(0, 0.07, 1, 1))
        else:
            fig.tight_layout()
    return fig
