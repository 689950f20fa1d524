"""CE, RR, mCE, mRR against a direct formula on hand-picked numbers."""

from __future__ import annotations

import pytest

from superflow.trainer.robustness.base import CorruptionError
from superflow.trainer.robustness.metrics import corruption_error, resilience_rate, summarize

MODEL = {"fog": [0.60, 0.50, 0.40], "snow": [0.30, 0.20, 0.10]}
REFERENCE = {"fog": [0.50, 0.40, 0.30], "snow": [0.40, 0.30, 0.20]}
CLEAN = 0.70


def test_ce_and_rr_equal_the_formula() -> None:
    assert corruption_error(MODEL["fog"], REFERENCE["fog"]) == pytest.approx((0.4 + 0.5 + 0.6) / (0.5 + 0.6 + 0.7))
    # Robo3D's own code: (100 - average) / (100 - reference average), the same number
    assert corruption_error(MODEL["snow"], REFERENCE["snow"]) == pytest.approx((100 - 20) / (100 - 30))
    assert resilience_rate(MODEL["fog"], CLEAN) == pytest.approx(1.5 / (3 * 0.7))


def test_summary_means() -> None:
    scores = summarize(MODEL, CLEAN, REFERENCE)
    ce_fog, ce_snow = 1.5 / 1.8, 2.4 / 2.1
    assert scores.ce == pytest.approx({"fog": ce_fog, "snow": ce_snow})
    assert scores.mce == pytest.approx((ce_fog + ce_snow) / 2)
    assert scores.mrr == pytest.approx((1.5 / 2.1 + 0.6 / 2.1) / 2)
    assert summarize(MODEL, CLEAN, None).mce is None


def test_bad_inputs_are_refused() -> None:
    with pytest.raises(CorruptionError, match="same, non-empty severities"):
        corruption_error([0.5], [0.5, 0.4])
    with pytest.raises(CorruptionError, match="no scores for"):
        summarize(MODEL, CLEAN, {"fog": [0.5, 0.4, 0.3]})
    with pytest.raises(CorruptionError, match="clean mIoU is 0"):
        resilience_rate([0.1], 0.0)
