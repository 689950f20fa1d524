"""Bounds on trained figures, shared by the tests that assert one and `benchmarks/trained_tests_matrix.py`.

A trained figure (a linear-probing margin, a loss that falls) is not bit-reproducible across machines:
another CPU makes torch pick other kernels, another thread count splits the reductions differently,
and training amplifies the last-bit differences (README "Reproducibility"). So a test that asserts
one computes it with a function the matrix script calls too, under every `ATEN_CPU_CAPABILITY` x
thread setting and other seeds, and states its bounds as `TrainedCheck`s: the script then prints the
value, the bound and pass/fail of exactly what the test asserts. Bounds are set from that spread with
room to spare, not from one machine's digits.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class TrainedCheck:
    """One asserted figure: ``value`` must lie above ``bound`` (``above``) or below it."""

    name: str
    value: float
    bound: float
    above: bool

    @property
    def margin(self) -> float:
        """How far ``value`` lies inside its bound (negative: out of bounds), in the figure's units."""
        return self.value - self.bound if self.above else self.bound - self.value

    @property
    def passed(self) -> bool:
        return self.margin > 0

    def __str__(self) -> str:
        return f"{self.name} {self.value:.4g} {'>' if self.above else '<'} {self.bound:g}"


def assert_checks(checks: Sequence[TrainedCheck], context: str = "") -> None:
    """Fail naming every check out of bounds, then all of them and ``context`` (e.g. the run's report)."""
    assert checks, "no trained figure was checked"
    failed = [str(c) for c in checks if not c.passed]
    assert not failed, f"out of bounds: {'; '.join(failed)} (all: {'; '.join(map(str, checks))})\n{context}"


def epoch_mean(rows: Sequence[Mapping[str, str]], column: str, epoch: int) -> float:
    """Mean of ``column`` over the metrics.csv rows of ``epoch``."""
    values = [float(r[column]) for r in rows if int(r["epoch"]) == epoch]
    assert values, f"no row of epoch {epoch} in metrics.csv"
    return sum(values) / len(values)


def loss_falls(rows: Sequence[Mapping[str, str]], terms: Sequence[str], below: float) -> list[TrainedCheck]:
    """Per term, the last epoch's mean loss over the first epoch's, which must be under ``below``.

    Whole epochs, not a few rows: every epoch visits every sample once, so both means average the
    same samples, and the sample-to-sample spread of the loss does not enter the ratio.
    """
    first, last = int(rows[0]["epoch"]), int(rows[-1]["epoch"])
    assert last > first, "one epoch only: nothing to compare"
    return [TrainedCheck(f"{term} last/first epoch", epoch_mean(rows, f"loss_{term}", last)
                         / epoch_mean(rows, f"loss_{term}", first), below, above=False) for term in terms]
