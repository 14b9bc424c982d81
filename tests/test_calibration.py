"""Calibration: the expected calibration error and temperature scaling, by known answers."""

from __future__ import annotations

import math

import pytest
import torch

from daor.model.calibration import expected_calibration_error, fit_temperature


def _log(p: list[list[float]]) -> torch.Tensor:
    return torch.tensor(p).log()


def test_ece_known_answer() -> None:
    # confidences 0.9 (right), 0.9 (wrong), 0.6 (right)
    log_b = _log([[0.9, 0.1], [0.1, 0.9], [0.6, 0.4]])
    labels = torch.tensor([0, 0, 0])
    # bin (0.8667, 0.9333]: two samples, accuracy 1/2, confidence 0.9 -> gap 0.4, weight 2/3
    # bin (0.5333, 0.6]: one sample, accuracy 1, confidence 0.6 -> gap 0.4, weight 1/3
    assert expected_calibration_error(log_b, labels) == pytest.approx(0.4)


def test_ece_is_zero_when_calibrated_and_large_when_overconfident() -> None:
    # 10 samples at confidence 0.7 of which exactly 7 are right: calibrated
    log_b = _log([[0.7, 0.3]] * 10)
    labels = torch.tensor([0] * 7 + [1] * 3)
    assert expected_calibration_error(log_b, labels) == pytest.approx(0.0, abs=1e-6)
    sure = _log([[0.99, 0.01]] * 10)
    assert expected_calibration_error(sure, labels) == pytest.approx(0.29, abs=1e-5)
    assert expected_calibration_error(torch.zeros(0, 2), torch.zeros(0, dtype=torch.long)) == 0.0


def test_temperature_recovers_the_generating_one() -> None:
    g = torch.Generator().manual_seed(0)
    true_logits = 2.0 * torch.randn(20000, 5, generator=g)
    labels = torch.multinomial(true_logits.softmax(-1), 1, generator=g).squeeze(1)
    over = 3.0 * true_logits  # an overconfident classifier: T = 3 undoes it
    t = fit_temperature(over, labels)
    assert t == pytest.approx(3.0, rel=0.05)
    before = expected_calibration_error(over.log_softmax(-1), labels)
    after = expected_calibration_error((over / t).log_softmax(-1), labels)
    assert after < 0.02 < before
    assert (over / t).argmax(-1).equal(over.argmax(-1))  # scaling never changes the label
    assert math.isclose(fit_temperature(torch.zeros(0, 3), torch.zeros(0, dtype=torch.long)), 1)
