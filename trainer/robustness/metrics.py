"""Robo3D's robustness metrics (``docs/GET_STARTED.md`` of Robo3D), on mIoU fractions in [0, 1].

* CE_i = sum_l (1 - mIoU_{i,l}) / sum_l (1 - mIoU^ref_{i,l})   (corruption error against a reference model)
* RR_i = sum_l mIoU_{i,l} / (L * mIoU_clean)                   (resilience rate against the model's clean score)
* mCE = mean_i CE_i, mRR = mean_i RR_i over the corruptions evaluated (N = 8 for the full benchmark).

l runs over the severities evaluated (L of them; 3 for the full benchmark).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from superflow.trainer.robustness.base import CorruptionError


def corruption_error(miou: Sequence[float], reference: Sequence[float]) -> float:
    """CE of one corruption from the model's and the reference's mIoU at the same severities."""
    if len(miou) != len(reference) or not miou:
        raise CorruptionError(f"CE needs the same, non-empty severities for model and reference; got {len(miou)}, {len(reference)}")
    denominator = sum(1.0 - m for m in reference)
    if denominator <= 0:
        raise CorruptionError("the reference model scores mIoU 1 on every severity: CE is undefined")
    return sum(1.0 - m for m in miou) / denominator


def resilience_rate(miou: Sequence[float], clean: float) -> float:
    """RR of one corruption from the model's mIoU per severity and its clean mIoU."""
    if not miou:
        raise CorruptionError("RR needs at least one severity")
    if clean <= 0:
        raise CorruptionError("the model's clean mIoU is 0: RR is undefined")
    return sum(miou) / (len(miou) * clean)


@dataclass(frozen=True)
class RobustnessScores:
    """CE and RR per corruption, and their means (CE None without a reference)."""

    ce: dict[str, float] | None
    rr: dict[str, float]
    mce: float | None
    mrr: float


def summarize(miou: Mapping[str, Sequence[float]], clean: float,
              reference: Mapping[str, Sequence[float]] | None) -> RobustnessScores:
    """Scores of one model: ``miou[corruption]`` per severity (same order as ``reference[corruption]``)."""
    if not miou:
        raise CorruptionError("no corruption was evaluated")
    rr = {name: resilience_rate(values, clean) for name, values in miou.items()}
    ce = None
    if reference is not None:
        missing = sorted(set(miou) - set(reference))
        if missing:
            raise CorruptionError(f"the reference model has no scores for {missing}")
        ce = {name: corruption_error(values, reference[name]) for name, values in miou.items()}
    return RobustnessScores(ce=ce, rr=rr, mce=sum(ce.values()) / len(ce) if ce else None,
                            mrr=sum(rr.values()) / len(rr))
