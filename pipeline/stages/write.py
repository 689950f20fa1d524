"""Stage `write`: one unit's samples packed into one training shard, and the unit's frame rows.

A shard holds one work unit (a time-ordered chunk of one scene), so a temporal triplet is local to one
shard. The shard's arrays are packed from the per-sample outputs by the schema's own declaration
(`superflow.schemas.pack_group`: offsets, concatenation and dtypes all come from `SHARD`); the stage
returns the shard as a `GroupContent`, its declared output "shard", which the run's sink writes
atomically under the output root, and the unit's `frames.parquet` rows, which the run merges.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from superflow.pipeline.dag.fingerprint import digest
from superflow.pipeline.base.records import DatasetInfo, KeyframeRecord, LidarScan
from superflow.pipeline.stages.calibrate import Calibration
from superflow.pipeline.stages.features import SampleFeatures
from superflow.pipeline.stages.neighbours import Neighbours
from superflow.pipeline.base.projection import PixelPairs
from superflow.pipeline.stages.sweeps import DenseCloud
from superflow.pipeline.stages.unify import Superpoints
from superflow.schemas import SHARD, STATUS_OK, FrameRow, pack_group
from superflow.schemas.packing import GroupContent


@dataclass(frozen=True)
class WriteSettings:
    """What the shard records about its run besides its dataset: `dataset.cameras`, `superpixels.backend`."""

    cameras: tuple[str, ...]
    backend: str


def shard_sample(scan: LidarScan, pairs: PixelPairs, superpoints: Superpoints, dense: DenseCloud,
                 features: SampleFeatures, calibration: Calibration, record: KeyframeRecord) -> dict[str, np.ndarray]:
    """One sample's rows of every shard array ("subgroup/name" -> array; offsets are derived)."""
    table = superpoints.table
    return {
        "points/xyz": scan.xyz, "points/intensity": scan.intensity, "points/ring": scan.ring,
        "points/label": scan.label, "points/superpoint": superpoints.superpoint,
        "dense/xyz": dense.xyz, "dense/intensity": dense.intensity, "dense/time_lag_s": dense.time_lag_s,
        "dense/superpoint": dense.superpoint,
        "pairs/point_index": pairs.point_index, "pairs/camera": pairs.camera, "pairs/uv": pairs.uv,
        "superpixels/camera": table.camera, "superpixels/class_id": table.class_id,
        "superpixels/pixel_count": table.pixel_count, "superpixels/point_count": superpoints.point_count,
        "features/pooled": features.pooled,
        "calib/cam_from_lidar": calibration.cam_from_lidar, "calib/intrinsics": calibration.intrinsics,
        "calib/image_size": calibration.image_size, "calib/global_from_lidar": calibration.global_from_lidar,
        "calib/timestamp_us": np.int64(record.timestamp_us),
    }


def frame_rows(samples: Sequence[str], record: Mapping[str, KeyframeRecord], *, dataset: str, shard: str,
               prev: Mapping[str, str], next_: Mapping[str, str], counts: Mapping[str, tuple[int, int, int]],
               backend: str, teacher: str) -> list[FrameRow]:
    """The frame rows of one group's samples, in storage order; a neighbour outside the group is None."""
    in_group = set(samples)
    rows = []
    for i, token in enumerate(samples):
        r = record[token]
        rows.append(FrameRow(
            sample_token=token, scene_token=r.scene_token, scene_name=r.scene_name, dataset=dataset,
            timestamp_us=int(r.timestamp_us), shard=shard, index_in_shard=i,
            prev_sample_token=prev.get(token) if prev.get(token) in in_group else None,
            next_sample_token=next_.get(token) if next_.get(token) in in_group else None,
            num_points=counts[token][0], num_dense_points=counts[token][1], num_superpixels=counts[token][2],
            global_from_lidar=np.asarray(r.global_from_lidar, dtype=np.float64).reshape(16),
            superpixel_backend=backend, teacher=teacher, status=STATUS_OK,
        ))
    return rows


def write_shard(samples: tuple[str, ...], shard_path: str, dataset_info: DatasetInfo, record: Mapping[str, KeyframeRecord],
                calibration: Mapping[str, Calibration], neighbours: Mapping[str, Neighbours],
                scan: Mapping[str, LidarScan], pairs: Mapping[str, PixelPairs], superpoints: Mapping[str, Superpoints],
                dense: Mapping[str, DenseCloud], features: Mapping[str, SampleFeatures],
                settings: WriteSettings) -> tuple[GroupContent | None, list[FrameRow]]:
    """Stage `write`: the unit's shard (None when every sample was quarantined upstream) and frame rows.
    The shard and its rows name their dataset as its adapter does (`DatasetInfo.name`, e.g.
    "nuscenes/v1.0-trainval"); its cameras are `dataset.cameras` and its classes the dataset's."""
    if not samples:
        return None, []
    dataset = dataset_info.name
    first = features[samples[0]]
    arrays = pack_group(SHARD, [shard_sample(scan[t], pairs[t], superpoints[t], dense[t], features[t], calibration[t],
                                             record[t]) for t in samples], dims={"E": first.feature_dim})
    attrs = {
        "dataset": dataset,
        "sample_tokens": list(samples),
        "camera_channels": list(settings.cameras),
        "class_names": list(dataset_info.class_names),
        "num_sweeps": max(dense[t].num_sweeps for t in samples),
        "superpixel_backend": settings.backend,
        "teacher": first.teacher,
        "feature_dim": first.feature_dim,
        "config_fingerprint": digest({"dataset": dataset, "config": settings, "samples": list(samples)}),
    }
    counts = {t: (len(scan[t]), int(dense[t].xyz.shape[0]), len(superpoints[t].table)) for t in samples}
    rows = frame_rows(samples, record, dataset=dataset, shard=shard_path, prev={t: neighbours[t].prev for t in samples},
                      next_={t: neighbours[t].next for t in samples}, counts=counts, backend=settings.backend,
                      teacher=first.teacher)
    return GroupContent(SHARD.id, shard_path, arrays, attrs), rows
