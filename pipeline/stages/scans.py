"""The stages of the scans layout: labelled, camera-free scans for downstream training and evaluation.

`points` checks each scan's labels against the dataset's classes; `write` packs the unit's scans into
one `superflow.scans` group (by the schema's declaration, `superflow.schemas.pack_group`) and gives
their frame rows (prev/next: the adjacent scans of the unit, which is a time-ordered chunk of one
scene). The group is the declared output "shard", which the run's sink writes under OUT/scans/. Its
attr `poses` is "dataset" when the adapter has poses (`DatasetAdapter.has_poses`), else "none": the
records then carry the identity, and the trainer's evaluation does not vote with it.
"""

from __future__ import annotations

from collections.abc import Mapping
import numpy as np

from superflow.pipeline.base.errors import DatasetError
from superflow.pipeline.base.records import DatasetInfo, KeyframeRecord, LidarScan
from superflow.pipeline.stages.write import frame_rows
from superflow.schemas import SCANS, FrameRow, pack_group
from superflow.schemas.packing import GroupContent
from superflow.schemas.scans import POSES_DATASET, POSES_NONE


def check_scan(scan: LidarScan, dataset_info: DatasetInfo) -> LidarScan:
    """Stage `points`: the scan, once its labels are known to lie within the dataset's classes."""
    top = int(scan.label.max(initial=0))
    if top > len(dataset_info.class_names):
        raise DatasetError(f"label {top} exceeds the dataset's {len(dataset_info.class_names)} classes; "
                           "the label file or the adapter's learning map is wrong")
    return scan


def write_scans(samples: tuple[str, ...], shard_path: str, record: Mapping[str, KeyframeRecord],
                points: Mapping[str, LidarScan], dataset_info: DatasetInfo) -> tuple[GroupContent | None, list[FrameRow]]:
    """Stage `write` of the scans layout: the unit's group (None when every scan was quarantined) and rows."""
    if not samples:
        return None, []
    per_scan = [{"points/xyz": points[t].xyz, "points/intensity": points[t].intensity, "points/ring": points[t].ring,
                 "points/label": points[t].label,
                 "calib/global_from_lidar": np.asarray(record[t].global_from_lidar, dtype=np.float64),
                 "calib/timestamp_us": np.int64(record[t].timestamp_us)} for t in samples]
    attrs = {"dataset": dataset_info.name, "sample_tokens": list(samples), "class_names": list(dataset_info.class_names),
             "poses": POSES_DATASET if dataset_info.has_poses else POSES_NONE}
    prev = {t: samples[i - 1] for i, t in enumerate(samples) if i > 0}
    next_ = {t: samples[i + 1] for i, t in enumerate(samples) if i + 1 < len(samples)}
    rows = frame_rows(samples, record, dataset=dataset_info.name, shard=shard_path, prev=prev, next_=next_,
                      counts={t: (len(points[t]), 0, 0) for t in samples}, backend="", teacher="")
    return GroupContent(SCANS.id, shard_path, pack_group(SCANS, per_scan), attrs), rows
