"""Mean, spread and the "beyond the seed spread" test of the ablation table.

The test: a difference of means Δ = mean_b - mean_a is *beyond the seed spread* when

    |Δ| > 2 s_p,   s_p = sqrt( ((n_a - 1) s_a² + (n_b - 1) s_b²) / (n_a + n_b - 2) )

with s_a, s_b the sample standard deviations (ddof 1) over the seeds of each row and s_p their pooled
standard deviation. It asks whether the switch moves the result by more than twice what reseeding
alone moves it, an effect-size rule that does not shrink with more seeds. Read as a test: for n seeds
a row, |Δ| > 2 s_p is Student's pooled two-sample t > 2 sqrt(n / 2) on 2n - 2 degrees of freedom; for
n = 3, t > 2.45 on 4 df, a two-sided p below 0.071. Undecided (None) when n_a + n_b < 3 (no
spread to compare with).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass

SPREAD_FACTOR = 2.0
TEST_DESCRIPTION = ("|Δ| > 2 × pooled std of the two rows (sample std over seeds, ddof 1); for 3 seeds a row "
                    "that is Student's pooled t > 2.45 on 4 df, two-sided p < 0.071")


@dataclass(frozen=True)
class Spread:
    """n values: their mean and sample standard deviation (None below two values)."""

    n: int
    mean: float
    std: float | None


@dataclass(frozen=True)
class Difference:
    """Δ = mean of the other row minus the reference's, the spread 2 s_p, and whether |Δ| exceeds it."""

    delta: float
    spread: float | None
    beyond: bool | None


def summarize(values: Sequence[float]) -> Spread | None:
    """The `Spread` of ``values``; None when there is none."""
    if not values:
        return None
    std = statistics.stdev(values) if len(values) > 1 else None
    return Spread(len(values), statistics.fmean(values), std)


def pooled_std(a: Spread, b: Spread) -> float | None:
    """s_p of the module docstring; None when n_a + n_b < 3."""
    dof = a.n + b.n - 2
    if dof < 1:
        return None
    squares = (a.n - 1) * (a.std or 0.0) ** 2 + (b.n - 1) * (b.std or 0.0) ** 2
    return math.sqrt(squares / dof)


def difference(reference: Spread, other: Spread) -> Difference:
    """Δ of ``other`` against ``reference`` and the beyond-the-spread verdict."""
    delta = other.mean - reference.mean
    spread = pooled_std(reference, other)
    if spread is None:
        return Difference(delta, None, None)
    return Difference(delta, SPREAD_FACTOR * spread, abs(delta) > SPREAD_FACTOR * spread)
