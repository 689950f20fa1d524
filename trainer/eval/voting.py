"""Temporal voting segmentation (paper Sec. 4.4, Algorithm 1).

Algorithm 1: the three consecutive scans t-1, t, t+1 are moved into one unified frame (here: the global
frame, `to_global`). For every point i of scan t, the nearest point of scan t-1 and of scan t+1 is
found; a neighbour closer than ``sigma`` adds its class probabilities to ``P_t[i]``, and the sum is
divided by n = 1 + the number of neighbours used. The labels are the argmax of the result.

The nearest-neighbour search (`superflow.trainer.eval.neighbours`) is exact, not approximate: the
voted probabilities equal those of the pseudo-code's brute-force loop up to ties between equidistant
neighbours.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor

from superflow.schemas.errors import ConfigError
from superflow.trainer.errors import TrainerError
from superflow.trainer.eval.neighbours import check_xyz, nearest_within_radius

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class VotingResult:
    """Output of `temporal_voting` for scan t.

    Attributes:
        probs: (N_t, C) the refined probabilities, same type, dtype and device as ``probs_t``.
        labels: (N_t,) int64 argmax of ``probs`` (torch or numpy, like ``probs_t``).
        votes: (N_t,) int64 numpy, n of Algorithm 1: 1 + the number of neighbour frames that voted.
    """

    probs: Tensor | NDArray[np.floating]
    labels: Tensor | NDArray[np.int64]
    votes: NDArray[np.int64]


def to_global(xyz_lidar: NDArray[np.floating], global_from_lidar: NDArray[np.floating]) -> NDArray[np.float64]:
    """Move points from a LiDAR frame into the global frame (the T of Algorithm 1, line 4).

    Args:
        xyz_lidar: (N, 3) float, points in the scan's LiDAR frame.
        global_from_lidar: (4, 4) float, rigid transform global <- lidar (e.g. global_from_ego @
            ego_from_lidar for nuScenes, or the SemanticKITTI velodyne pose).
    Returns:
        (N, 3) float64 points in the global frame. float64 matters: global coordinates of nuScenes are
        in the thousands of metres, where float32 keeps only millimetres.
    """
    points = check_xyz("xyz_lidar", xyz_lidar)
    transform = np.asarray(global_from_lidar, dtype=np.float64)
    if transform.shape != (4, 4) or not np.isfinite(transform).all():
        raise TrainerError(f"global_from_lidar must be a finite (4, 4) matrix; got shape {transform.shape}")
    if not np.allclose(transform[3], (0.0, 0.0, 0.0, 1.0)):
        raise TrainerError(f"global_from_lidar must be affine with last row [0, 0, 0, 1]; got {transform[3]}")
    return points @ transform[:3, :3].T + transform[:3, 3]


def _vote_source(
    name: str, probs: Tensor | NDArray | None, xyz: NDArray | None, like: Tensor | NDArray
) -> tuple[Tensor | NDArray, NDArray[np.float64]] | None:
    """Validate one neighbour frame; ``None`` for a missing one (the first or last scan of a scene)."""
    if probs is None and xyz is None:
        return None
    if probs is None or xyz is None:
        raise TrainerError(f"give both probs_{name} and xyz_{name}, or neither (no {name} scan)")
    if isinstance(probs, Tensor) != isinstance(like, Tensor):
        raise TrainerError(f"probs_{name} and probs_t must both be torch tensors or both numpy arrays")
    points = check_xyz(f"xyz_{name}", xyz)
    if probs.ndim != 2 or probs.shape[0] != points.shape[0] or probs.shape[1] != like.shape[1]:
        raise TrainerError(
            f"probs_{name} must be ({points.shape[0]}, {like.shape[1]}) to match xyz_{name} and probs_t; "
            f"got {tuple(probs.shape)}"
        )
    return probs, points


def temporal_voting(
    *,
    probs_t: Tensor | NDArray[np.floating],
    xyz_t: NDArray[np.floating],
    probs_prev: Tensor | NDArray[np.floating] | None = None,
    xyz_prev: NDArray[np.floating] | None = None,
    probs_next: Tensor | NDArray[np.floating] | None = None,
    xyz_next: NDArray[np.floating] | None = None,
    sigma: float,
) -> VotingResult:
    """Refine the class probabilities of scan t with its neighbour scans (Algorithm 1, lines 5-16).

    Pass softmax *probabilities*, not logits: Algorithm 1 averages scores, and an average of logits is a
    different (unnormalised) vote. Keyword-only, because six same-shaped arguments are easy to swap.

    Args:
        probs_t: (N_t, C) float, torch (any device) or numpy; P^t of the network.
        xyz_t: (N_t, 3) float, scan t in the unified frame (see `to_global`).
        probs_prev, xyz_prev: (N_p, C) and (N_p, 3) for scan t-1, or both ``None`` at a scene start.
        probs_next, xyz_next: (N_n, C) and (N_n, 3) for scan t+1, or both ``None`` at a scene end.
        sigma: distance threshold in metres (same units as xyz); a neighbour votes when ``d < sigma``.
    Returns:
        `VotingResult` with the averaged probabilities, their argmax and the vote count n per point.
    """
    if not isinstance(probs_t, (Tensor, np.ndarray)) or probs_t.ndim != 2:
        raise TrainerError(f"probs_t must be an (N, C) tensor or array; got {type(probs_t).__name__}")
    floating = probs_t.is_floating_point() if isinstance(probs_t, Tensor) else np.issubdtype(probs_t.dtype, np.floating)
    if not floating:
        raise TrainerError(f"probs_t must hold float probabilities (softmax of the logits); got {probs_t.dtype}")
    points_t = check_xyz("xyz_t", xyz_t)
    if probs_t.shape[0] != points_t.shape[0]:
        raise TrainerError(f"probs_t has {probs_t.shape[0]} rows but xyz_t has {points_t.shape[0]} points")
    if isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or math.isnan(sigma) or sigma < 0:
        raise ConfigError(f"sigma must be a non-negative distance; got {sigma!r}")
    total = probs_t.clone() if isinstance(probs_t, Tensor) else np.array(probs_t, copy=True)
    votes = np.ones(points_t.shape[0], dtype=np.int64)
    for name, probs, xyz in (("prev", probs_prev, xyz_prev), ("next", probs_next, xyz_next)):
        source = _vote_source(name, probs, xyz, probs_t)
        if source is None:
            continue
        neighbour, _ = nearest_within_radius(points_t, source[1], float(sigma))
        used = np.flatnonzero(neighbour >= 0)
        votes[used] += 1
        if isinstance(total, Tensor):
            # The neighbour frame may sit on another device (e.g. cached on the CPU): gather there.
            cols = torch.from_numpy(neighbour[used]).to(source[0].device)
            total[torch.from_numpy(used).to(total.device)] += source[0][cols].to(total.device, total.dtype)
        else:
            total[used] += source[0][neighbour[used]]
        logger.debug("temporal voting: %d of %d points matched a %s point", used.size, votes.size, name)
    if isinstance(total, Tensor):
        refined = total / torch.from_numpy(votes).to(device=total.device, dtype=total.dtype)[:, None]
        return VotingResult(probs=refined, labels=refined.argmax(dim=1), votes=votes)
    refined_np = total / votes[:, None].astype(total.dtype)
    return VotingResult(probs=refined_np, labels=refined_np.argmax(axis=1).astype(np.int64), votes=votes)
