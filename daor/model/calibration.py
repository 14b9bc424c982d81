"""How far single-view beliefs can be trusted: expected calibration error and temperature.

Fusing views helps only if a belief is as sure as it is right: a classifier that is 70% sure
on views it gets wrong outvotes the views that show the answer. The expected calibration
error (Guo et al., ICML 2017) measures the gap; temperature scaling, fitted on held-out
validation tracks, closes most of it without changing any arg-max.
"""

from __future__ import annotations

import math

import torch

ECE_BINS = 15
TEMPERATURE_GRID = torch.exp(torch.linspace(math.log(0.05), math.log(20.0), 241))


def expected_calibration_error(
    log_beliefs: torch.Tensor, labels: torch.Tensor, bins: int = ECE_BINS
) -> float:
    """Σ_b (n_b / N) |accuracy_b − mean confidence_b| over equal-width confidence bins.

    Confidence is the top belief; bin b holds confidences in ((b−1)/bins, b/bins]. 0 for a
    perfectly calibrated classifier, at most 1.
    """
    if log_beliefs.shape[0] == 0:
        return 0.0
    conf, pred = log_beliefs.float().exp().max(dim=-1)
    correct = (pred == labels).float()
    which = (conf * bins).ceil().long().clamp(1, bins) - 1
    gap = torch.bincount(which, correct - conf, minlength=bins)
    return float(gap.abs().sum() / conf.shape[0])


def nll_at_temperatures(
    logits: torch.Tensor, labels: torch.Tensor, temperatures: torch.Tensor
) -> torch.Tensor:
    """(K,) mean negative log-likelihood of `labels` under softmax(logits / T) for each T."""
    scaled = logits.float()[None] / temperatures.to(logits.device)[:, None, None]
    log_p = torch.log_softmax(scaled, dim=-1)
    index = labels[None, :, None].expand(len(temperatures), -1, 1)
    return -log_p.gather(-1, index).squeeze(-1).mean(-1)


def fit_temperature(logits: torch.Tensor, labels: torch.Tensor) -> float:
    """The T in [0.05, 20] (log grid, 241 points) that minimises the held-out NLL."""
    if logits.shape[0] == 0:
        return 1.0
    nll = nll_at_temperatures(logits, labels, TEMPERATURE_GRID)
    return float(TEMPERATURE_GRID[int(nll.argmin())])
