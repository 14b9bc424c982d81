"""View strips: the views a policy chose in a few test episodes, with what it concluded."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from daor.env.actions import action_label
from daor.report.style import CORRECT, WRONG, report_style


def pick_samples(samples: list[dict[str, Any]], count: int) -> list[dict[str, Any]]:
    """`count` of the sample episodes, spread over the list (the samples span the split)."""
    if len(samples) <= count:
        return list(samples)
    idx = np.round(np.linspace(0, len(samples) - 1, count)).astype(int)
    return [samples[i] for i in idx]


def episode_images(store: Any, sample: dict[str, Any]) -> np.ndarray:
    """The views of one sample episode, read from the store (uint8, steps + 1 images)."""
    return store.images(np.asarray(sample["frames"], dtype=np.int64))


def _prob(p: float) -> str:
    return f"= {p:.2f}" if p >= 0.005 else "< 0.01"


def _cell(ax: Any, image: np.ndarray, sample: dict[str, Any], t: int,
          actions: list[float], names: list[str]) -> None:
    ax.imshow(image, interpolation="nearest")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.grid(False)
    right = sample["predicted"][t] == sample["label"]
    colour = CORRECT if right else WRONG
    for spine in ax.spines.values():
        spine.set_visible(True)
        spine.set_color(colour)
        spine.set_linewidth(2.6)
    move = "first view" if t == 0 else f"after {action_label(actions[sample['actions'][t - 1]])}"
    ax.set_title(f"t={t}: {move}\n{math.degrees(sample['angles'][t]):+.0f}°", fontsize=7.5,
                 pad=3)
    ax.set_xlabel(f"{'✓' if right else '✗'} {names[sample['predicted'][t]]}\n"
                  f"p(true) {_prob(sample['true_posterior'][t])}", fontsize=7.5, color=colour,
                  labelpad=3)


def strips_figure(store: Any, evaluation: dict[str, Any], title: str, count: int = 4) -> Any:
    """Rows: sample episodes; columns: the view after each step, framed green when the label
    read from the state is right and red when wrong."""
    samples = pick_samples(evaluation["samples"], count)
    names, actions = evaluation["class_names"], evaluation["actions"]
    cols = len(samples[0]["frames"])
    with report_style() as plt:
        fig, axes = plt.subplots(len(samples), cols, figsize=(1.45 * cols + 0.9,
                                                               2.15 * len(samples) + 0.4),
                                 squeeze=False)
        for r, sample in enumerate(samples):
            images = episode_images(store, sample)
            for t in range(cols):
                _cell(axes[r, t], images[t], sample, t, actions, names)
            axes[r, 0].set_ylabel(f"true:\n{names[sample['label']]}", fontsize=8.5,
                                  rotation=0, ha="right", va="center", labelpad=8)
        fig.suptitle(title, fontsize=11)
        fig.tight_layout(h_pad=1.2, w_pad=0.4)
    return fig
