"""Read what a similarity map needs of one sample of a pipeline shard folder, and its backbone features.

Only `superflow.shard` folders qualify: a `superflow.scans` folder has no pairs, superpixels or teacher
features. The arrays are sliced by the sample's offsets as docs/SHARDS.md "Reading the artifacts" shows.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from numpy.typing import NDArray

from superflow.schemas import SHARD, open_group
from superflow.trainer.data.arrays import point_features
from superflow.trainer.downstream.scans import load_scan_index
from superflow.trainer.errors import TrainerError
from superflow.trainer.pretrain.export import load_backbone
from superflow.trainer.sparse.voxelize import voxelize

logger = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class ShardSample:
    """One sample's points, pairs, superpixel features and image sizes (sample-local ids).

    Attributes:
        token: sample token.
        xyz: (N, 3) float32 keyframe points, LiDAR frame; ``intensity`` (N,) float32 as stored.
        superpoint: (N,) int32 superpixel row, -1 = none.
        pooled: (M, E) float32 pooled teacher features.
        pair_point, pair_camera, pair_uv: (P,) int32, (P,) uint8, (P, 2) float32.
        image_size: (C, 2) int32 (width, height) of each of the shard's C cameras.
        teacher: the teacher named by the folder.
        cameras: the camera channel of each camera index (shard attr ``camera_channels``).
    """

    token: str
    xyz: NDArray[np.float32]
    intensity: NDArray[np.float32]
    superpoint: NDArray[np.int32]
    pooled: NDArray[np.float32]
    pair_point: NDArray[np.int32]
    pair_camera: NDArray[np.uint8]
    pair_uv: NDArray[np.float32]
    image_size: NDArray[np.int32]
    teacher: str
    cameras: tuple[str, ...] = ()


def read_shard_sample(data_dir: str | os.PathLike[str], token: str) -> ShardSample:
    """Sample ``token`` of the shard folder ``data_dir``."""
    index = load_scan_index(data_dir)
    if index.schema_id != SHARD.id:
        raise TrainerError(f"{data_dir} is a {index.schema_id} folder: it has no pairs or teacher features; pass the "
                           "pipeline's shard folder (superflow-pipeline run --out ...)")
    ref = index.by_token().get(token)
    if ref is None:
        raise TrainerError(f"--sample {token!r} is not an ok sample of {data_dir}; e.g. {[r.token for r in index.scans[:3]]}")
    group = open_group(index.root / ref.group, SHARD)
    i = ref.index

    def rows(key: str) -> np.ndarray:
        """Sample i's rows of ``key``, split by the offsets array SHARD declares for it."""
        lo, hi = (int(v) for v in group[SHARD.array(key).offsets][i:i + 2])
        return np.asarray(group[key][lo:hi])

    return ShardSample(
        token=token,
        xyz=rows("points/xyz").astype(np.float32),
        intensity=rows("points/intensity").astype(np.float32),
        superpoint=rows("points/superpoint").astype(np.int32),
        pooled=rows("features/pooled").astype(np.float32),
        pair_point=rows("pairs/point_index").astype(np.int32),
        pair_camera=rows("pairs/camera").astype(np.uint8),
        pair_uv=rows("pairs/uv").astype(np.float32),
        image_size=np.asarray(group["calib/image_size"][i], dtype=np.int32),
        teacher=index.teacher,
        cameras=tuple(str(c) for c in group.attrs["camera_channels"]),
    )


def backbone_point_features(backbone_path: str | os.PathLike[str], xyz: NDArray[np.float32],
                            intensity: NDArray[np.float32]) -> NDArray[np.float32]:
    """(N, D) per-point features of an exported backbone (eval mode) on one keyframe cloud.

    The input follows the export (`trainer.pretrain.export`): stored intensity times the recorded scale,
    time lag 0; features are the voxel features gathered back to every point.
    """
    path = Path(backbone_path)
    if path.is_dir():
        path = path / "backbone.pt"
    backbone, info = load_backbone(path)
    backbone.eval()
    scale = float(info.input_features["intensity_scale"])
    feats = torch.from_numpy(point_features(intensity, None, scale))
    points = torch.from_numpy(np.ascontiguousarray(xyz, dtype=np.float32))
    offsets = torch.tensor([0, points.shape[0]], dtype=torch.int64)
    with torch.no_grad():
        vox = voxelize(points, feats, offsets, info.voxel)
        out = backbone(vox.to_sparse()).features[vox.inverse]
    return out.numpy().astype(np.float32)
