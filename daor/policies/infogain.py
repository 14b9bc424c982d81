"""Information gain: the action with the largest expected drop in label entropy
(Borotschnig et al. 2000).

Observation model: P(ŷ | o, view) is the classifier's confusion on the training tracks,
where ŷ is the arg-max of the trained network's belief on one image and the view is the
gripper's angle in one of `bins` equal bins over the store's angle range. For each action,
the angle it leads to is known, so the expected posterior entropy after the move is

    E[H] = Σ_ŷ P(ŷ | s) H(P(O | s, ŷ)),   P(O | s, ŷ) ∝ P(O | s) P(ŷ | O, bin(θ')),

with P(O | s) the network's current label posterior.
"""

from __future__ import annotations

import torch

from daor.common.vocabulary import INFOGAIN
from daor.env.allowed import best_allowed
from daor.policies.base import Situation


def confusion_by_view(
    predicted: torch.Tensor,
    labels: torch.Tensor,
    view_bin: torch.Tensor,
    num_classes: int,
    bins: int,
    smoothing: float = 1.0,
) -> torch.Tensor:
    """(bins, C, C) P(ŷ | o, bin) from training frames, with Laplace `smoothing`."""
    counts = torch.full((bins, num_classes, num_classes), smoothing, dtype=torch.float64)
    index = (view_bin * num_classes + labels) * num_classes + predicted
    counts.view(-1).index_add_(0, index, torch.ones_like(index, dtype=torch.float64))
    return (counts / counts.sum(-1, keepdim=True)).float()


def angle_bins(angle: torch.Tensor, low: float, high: float, bins: int) -> torch.Tensor:
    """Equal bins over [low, high]."""
    width = max(high - low, 1e-9) / bins
    return ((angle - low) / width).long().clamp(0, bins - 1)


class InfoGainPolicy:
    """The allowed action with the smallest expected posterior entropy."""

    name = INFOGAIN

    def __init__(
        self, confusion: torch.Tensor, candidate_bins: torch.Tensor, chunk: int = 4096
    ) -> None:
        self.confusion = confusion  # (bins, C, C)
        self.frame_bin = candidate_bins  # (num_frames,) view bin of each local frame
        self.chunk = chunk
        bins, c, _ = confusion.shape
        self._by_bin = confusion.permute(1, 0, 2).reshape(c, bins * c)  # (C, bins · Ŷ)
        # H(Ŷ | o, bin), (bins, C)
        self._row_entropy = -(confusion * confusion.clamp_min(1e-30).log()).sum(-1)

    def expected_entropy(self, log_post: torch.Tensor, candidates: torch.Tensor) -> torch.Tensor:
        """(B, H) expected entropy of the label posterior after each action.

        E[H] = H(O | Ŷ) = H(O) + E_O[H(Ŷ | O)] − H(Ŷ) under P(O | s) and the confusion of the
        view bin the action leads to: per bin one matrix product, where the direct sum over
        (O, Ŷ) holds a C × C array per episode and action."""
        bins, c = self._row_entropy.shape
        out = []
        for lo in range(0, log_post.shape[0], self.chunk):
            log_prior = log_post[lo : lo + self.chunk]
            prior = log_prior.exp()  # (b, C)
            h_prior = -torch.where(prior > 0, prior * log_prior, 0.0).sum(-1, keepdim=True)
            p_obs = (prior @ self._by_bin).view(-1, bins, c)  # P(ŷ) per bin
            h_obs = -(p_obs * p_obs.clamp_min(1e-30).log()).sum(-1)  # H(Ŷ), (b, bins)
            per_bin = h_prior + prior @ self._row_entropy.T - h_obs  # (b, bins)
            out.append(per_bin.gather(1, self.frame_bin[candidates[lo : lo + self.chunk]]))
        return torch.cat(out)

    def act(self, s: Situation) -> torch.Tensor:
        return best_allowed(-self.expected_entropy(s.label_log_posterior, s.candidates), s.allowed)
