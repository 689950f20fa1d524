"""LaserMix (Kong et al., CVPR 2023): swap alternating pitch areas between a labelled and an unlabelled scan.

After ``mmdet3d/models/segmentors/lasermix.py::laser_mix_transform`` (ROBUSTNESS.md section 2):

1. every point's pitch ``atan2(z, sqrt(x^2 + y^2))``, clamped to ``[down + 1e-5, up - 1e-5]``;
2. A areas of equal angle, ``edges = linspace(up, down, A + 1)``; area i holds the points with
   ``edges[i + 1] < pitch <= edges[i]`` (area 0 is the top one), so every point lies in exactly one;
3. mix1 = the labelled scan's even areas + the unlabelled scan's odd areas; mix2 = the other halves.

Pure functions: they return the per-point area and boolean masks, never copies of the scans; the
caller gathers points, features and labels with them (`mix_pair`). The number of areas A is drawn by
the caller (uniformly from ``semi.num_areas``) so that these functions stay deterministic.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

_CLAMP_RAD = 1e-5


def pitch_areas(xyz: Tensor, num_areas: int, pitch_deg: tuple[float, float]) -> Tensor:
    """The pitch area 0..A-1 of every point (0 = the highest).

    Args:
        xyz: (N, 3) float, metres, the LiDAR frame (pitch about the sensor origin).
        num_areas: A >= 1.
        pitch_deg: (down, up), degrees.
    Returns:
        (N,) int64 area index.
    """
    down, up = math.radians(pitch_deg[0]), math.radians(pitch_deg[1])
    xyz64 = xyz.double()
    pitch = torch.atan2(xyz64[:, 2], torch.hypot(xyz64[:, 0], xyz64[:, 1])).clamp(down + _CLAMP_RAD, up - _CLAMP_RAD)
    edges = torch.linspace(up, down, num_areas + 1, dtype=torch.float64, device=xyz.device)
    # area i <=> edges[i+1] < p <= edges[i]: the count of inner edges edges[1..A-1] at or above p.
    return (pitch[:, None] <= edges[None, 1:num_areas]).sum(dim=1)


def mix_masks(areas_a: Tensor, areas_b: Tensor) -> tuple[Tensor, Tensor]:
    """Which points of scan A (labelled) and scan B (unlabelled) go to mix1; the rest go to mix2.

    Returns:
        ``(a_in_mix1, b_in_mix1)`` boolean masks: A's even areas, B's odd areas.
    """
    return areas_a % 2 == 0, areas_b % 2 == 1


def mix_pair(a: dict[str, Tensor], b: dict[str, Tensor], num_areas: int,
             pitch_deg: tuple[float, float]) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
    """LaserMix of two scans given as dicts of equal-length per-point tensors (``"xyz"`` required).

    Args:
        a: the labelled scan, e.g. ``{"xyz", "intensity", "label"}`` (label = ground truth).
        b: the unlabelled scan with the same keys (label = pseudo labels).
    Returns:
        (mix1, mix2) with the same keys: mix1 = A's even areas then B's odd areas, mix2 = A's odd areas
        then B's even areas.
    """
    a1, b1 = mix_masks(pitch_areas(a["xyz"], num_areas, pitch_deg), pitch_areas(b["xyz"], num_areas, pitch_deg))
    mix1 = {k: torch.cat([a[k][a1], b[k][b1]]) for k in a}
    mix2 = {k: torch.cat([a[k][~a1], b[k][~b1]]) for k in a}
    return mix1, mix2
