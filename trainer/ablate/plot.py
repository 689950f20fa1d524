"""``OUT/ablation.png``: one panel per probe, every seed as a dot and each row's mean ± std.

matplotlib is not a core dependency (it comes with the ``test`` extra): without it the plot is skipped
with one log line, and the table is written all the same.
"""

from __future__ import annotations

import logging
from pathlib import Path

from superflow.schemas.atomic import atomic_path
from superflow.trainer.ablate.table import RowResult, probe_title

logger = logging.getLogger(__name__)

PLOT_FILE = "ablation.png"


def plot_table(results: list[RowResult], probes: tuple[str, ...], path: Path, *, title: str,
               fraction: float) -> Path | None:
    """Write the PNG; returns its path, or None when matplotlib is missing or no cell is finished."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        logger.warning("matplotlib is not installed: no %s (pip install matplotlib, or the 'test' extra)", path.name)
        return None
    if not any(r.scores for r in results):
        return None
    labels = [r.planned.row.title for r in results]
    figure, axes = plt.subplots(1, len(probes), figsize=(1.2 + 1.1 * len(results) * len(probes), 4.2), squeeze=False)
    for axis, mode in zip(axes[0], probes):
        _panel(axis, results, mode)
        axis.set_xticks(range(len(results)), labels, rotation=30, ha="right", fontsize=8)
        axis.set_title(f"{probe_title(mode, fraction)} mIoU (%)", fontsize=10)
        axis.grid(axis="y", alpha=0.3)
    figure.suptitle(title, fontsize=10)
    figure.tight_layout()
    with atomic_path(path) as tmp:
        figure.savefig(tmp, dpi=120, format="png")
    plt.close(figure)
    return path


def _panel(axis, results: list[RowResult], mode: str) -> None:  # type: ignore[no-untyped-def]
    reference = None
    for x, result in enumerate(results):
        values = list(result.scores.get(mode, {}).values())
        if not values:
            continue
        axis.scatter([x] * len(values), values, s=14, color="0.45", zorder=3)
        spread = result.spread(mode)
        if spread is not None:
            axis.errorbar([x], [spread.mean], yerr=[spread.std or 0.0], fmt="o", color="tab:blue", capsize=4, zorder=4)
            reference = spread.mean if reference is None else reference
    if reference is not None:
        axis.axhline(reference, color="tab:red", linestyle="--", linewidth=0.8, label="first row")
        axis.legend(fontsize=7, loc="best")
