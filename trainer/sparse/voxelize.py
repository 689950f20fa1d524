"""Voxelisation of batched points into a `SparseTensor` (cubic or cylindrical grid).

Frames: points are (N, 3) float ``(x, y, z)`` in metres in the LiDAR (sensor) frame; the cylindrical
grid is centred on the sensor, so it must not be fed points already moved to a global frame. Its
azimuth axis is not wrapped: cells at -180 and +179 degrees are not kernel neighbours (as in the
peers' cylindrical voxelisation).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor

from superflow.trainer.errors import TrainerError
from superflow.trainer.sparse import hashing
from superflow.trainer.sparse.tensor import SparseTensor, batch_index_from_offsets, check_offsets

GridKind = Literal["cubic", "cylindrical"]


@dataclass(frozen=True)
class VoxelSpec:
    """Voxel grid definition.

    Attributes:
        kind: ``"cubic"`` (x, y, z cells) or ``"cylindrical"`` (rho, phi, z cells).
        size: cell edge per axis: metres for cubic; ``(rho m, phi degrees, z m)`` for cylindrical.
    """

    kind: GridKind = "cubic"
    size: tuple[float, float, float] = (0.1, 0.1, 0.1)

    def __post_init__(self) -> None:
        if self.kind not in ("cubic", "cylindrical"):
            raise TrainerError(f"unknown voxel grid kind {self.kind!r}; known: cubic, cylindrical")
        if len(self.size) != 3 or min(self.size) <= 0:
            raise TrainerError(f"voxel size must be three positive numbers, got {self.size}")

    @classmethod
    def cubic(cls, size: float = 0.1) -> VoxelSpec:
        """Cubic cells of ``size`` metres (default 0.1 m)."""
        return cls("cubic", (size, size, size))

    @classmethod
    def cylindrical(cls, rho: float = 0.1, phi_deg: float = 1.0, z: float = 0.1) -> VoxelSpec:
        """Cylindrical cells: 0.1 m in radius, 1 degree in azimuth, 0.1 m in height by default."""
        return cls("cylindrical", (rho, phi_deg, z))


@dataclass(frozen=True, eq=False)
class Voxelized:
    """Result of `voxelize`.

    Attributes:
        coords: (M, 4) int64 ``(batch, i, j, k)`` unique voxels sorted by (batch, i, j, k).
        features: (M, F) float, the mean of the features of the points in each voxel.
        inverse: (N,) int64 voxel row of every point (``voxel_values[inverse]`` -> per point).
        counts: (M,) int64 points per voxel (>= 1).
        offsets: (B + 1,) int64 voxel offsets per sample.
    """

    coords: Tensor
    features: Tensor
    inverse: Tensor
    counts: Tensor
    offsets: Tensor

    def to_sparse(self) -> SparseTensor:
        """The voxels as a stride-1 `SparseTensor`."""
        return SparseTensor(self.features, self.coords, 1)


def grid_coordinates(points: Tensor, spec: VoxelSpec) -> Tensor:
    """Integer cell of every point.

    Args:
        points: (N, 3) float (x, y, z), metres, sensor frame.
    Returns:
        (N, 3) int64: ``floor(xyz / size)`` (cubic) or ``floor((rho, phi_deg, z) / size)`` with
        ``phi_deg`` in [-180, 180) (cylindrical).
    """
    p = points.double()  # float32 would misplace points near cell faces far from the sensor
    if spec.kind == "cylindrical":
        rho = torch.linalg.vector_norm(p[:, :2], dim=1)
        phi = torch.rad2deg(torch.atan2(p[:, 1], p[:, 0]))
        phi = torch.remainder(phi + 180.0, 360.0) - 180.0  # atan2 can return exactly +180
        p = torch.stack([rho, phi, p[:, 2]], dim=1)
    size = torch.tensor(spec.size, dtype=torch.float64, device=points.device)
    return torch.floor(p / size).long()


def voxelize(points: Tensor, features: Tensor, offsets: Tensor, spec: VoxelSpec | None = None) -> Voxelized:
    """Quantise a batch of point clouds and mean-pool point features per voxel.

    Args:
        points: (N, 3) float (x, y, z) in metres, sensor frame; rows of sample b at
            ``offsets[b]:offsets[b + 1]``.
        features: (N, F) float per-point input features (e.g. intensity, or xyz + intensity).
        offsets: (B + 1,) int64 point offsets.
        spec: the grid; defaults to cubic 0.1 m.
    Returns:
        `Voxelized` with voxels sorted by (batch, i, j, k).
    """
    spec = spec or VoxelSpec.cubic()
    if points.dim() != 2 or points.shape[1] != 3 or not points.is_floating_point():
        raise TrainerError(f"points must be (N, 3) float; got {tuple(points.shape)} {points.dtype}")
    if features.dim() != 2 or features.shape[0] != points.shape[0] or not features.is_floating_point():
        raise TrainerError(
            f"features must be (N={points.shape[0]}, F) float; got {tuple(features.shape)} {features.dtype}"
        )
    check_offsets(offsets, points.shape[0])
    if not bool(torch.isfinite(points).all()):
        raise TrainerError("points contain NaN or inf; drop them before voxelising")
    batch = batch_index_from_offsets(offsets).to(points.device)
    coords = torch.cat([batch.unsqueeze(1), grid_coordinates(points, spec)], dim=1)
    hashing.check_coords(coords)
    unique_keys, inverse, counts = torch.unique(hashing.encode(coords), return_inverse=True, return_counts=True)
    voxel_coords = torch.empty((unique_keys.numel(), 4), dtype=torch.int64, device=points.device)
    voxel_coords[inverse] = coords
    sums = features.new_zeros((unique_keys.numel(), features.shape[1])).index_add_(0, inverse, features)
    mean = sums / counts.unsqueeze(1).to(features.dtype)
    num_samples = offsets.numel() - 1
    voxel_offsets = torch.cat(
        [counts.new_zeros(1), torch.cumsum(torch.bincount(voxel_coords[:, 0], minlength=num_samples), 0)]
    )
    return Voxelized(voxel_coords, mean, inverse, counts, voxel_offsets)

