"""Motion blur and crosstalk: Gaussian noise on positions (Robo3D)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from superflow.trainer.robustness.base import INTENSITY, Corrupted, CorruptionError, ScanContext, check_points, unchanged_rows

CROSSTALK_STD = 3.0


def motion_blur(points: NDArray[np.float32], labels: NDArray[np.uint8], rng: np.random.Generator, *,
                trans_std: float, context: ScanContext) -> Corrupted:
    """Ego motion during the sweep: one offset ~ N(0, trans_std) per axis added to every point, plus
    per-point jitter x, y ~ N(0, 0.1 trans_std), z ~ N(0, 0.05 trans_std), each clipped to +-3 trans_std.

    Labels are kept (Robo3D keeps them: the whole scan moves, no point is a new one); ``moved`` is all
    False for that reason.
    """
    check_points(points, labels)
    if trans_std < 0:
        raise CorruptionError(f"motion blur trans_std must be >= 0; got {trans_std}")
    n = points.shape[0]
    shift = rng.normal(0.0, trans_std, 3)
    jitter = rng.normal(0.0, 1.0, (n, 3)) * np.array([0.1, 0.1, 0.05]) * trans_std
    jitter = np.clip(jitter, -3 * trans_std, 3 * trans_std)
    out = points.astype(np.float64).copy()
    out[:, :3] += shift + jitter
    return unchanged_rows(points, labels, out, np.zeros(n, dtype=bool))


def crosstalk(points: NDArray[np.float32], labels: NDArray[np.uint8], rng: np.random.Generator, *,
              fraction: float, context: ScanContext) -> Corrupted:
    """Light of another LiDAR: ``int(fraction * N)`` points drawn without replacement get N(0, 1) * 3.0
    added to x, y, z (metres) and intensity (0..255 units); they take the ignore label."""
    check_points(points, labels)
    if not 0.0 <= fraction <= 1.0:
        raise CorruptionError(f"crosstalk fraction must lie in [0, 1]; got {fraction}")
    n = points.shape[0]
    chosen = rng.choice(n, int(fraction * n), replace=False)
    out = points.astype(np.float64).copy()
    out[chosen, : INTENSITY + 1] += rng.normal(0.0, 1.0, (chosen.size, INTENSITY + 1)) * CROSSTALK_STD
    moved = np.zeros(n, dtype=bool)
    moved[chosen] = True
    return unchanged_rows(points, labels, out, moved)
