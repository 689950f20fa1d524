"""A frame's point cloud: the selected returns of the selected LiDARs, converted (`range_image.py`) and
concatenated, with TOP's labels gathered at the same pixels.

Order: TOP's returns (in `dataset.waymo.returns` order), then each further LiDAR's, each in row-major
pixel order. Every point keeps its intensity, elongation and no-label-zone channel, its pixel (row: the
beam, `ring`; column), its LiDAR and its return; the adapter hands xyz, intensity, ring and label on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from superflow.pipeline.base.errors import DataFileError
from superflow.pipeline.datasets.label_config import learning_labels
from superflow.pipeline.datasets.waymo import columns as col
from superflow.pipeline.datasets.waymo.options import LIDAR_NAMES, WaymoOptions
from superflow.pipeline.datasets.waymo.range_image import ReturnPoints, range_image_points
from superflow.pipeline.datasets.waymo.reader import SegmentReader

SEMANTIC = 1  # channel of a lidar_segmentation image: (instance_id, semantic_class)


@dataclass(frozen=True)
class FramePoints:
    """One frame's points in its vehicle frame (see the module docstring); (N,) arrays but `xyz` (N, 3).

    `label` is the learning class (0 = ignore; 0 for every point of an unlabelled frame and of a LiDAR
    other than TOP); `raw_label` the stored Waymo type 0..22 (0 where there is none)."""

    xyz: np.ndarray
    intensity: np.ndarray
    elongation: np.ndarray
    nlz: np.ndarray
    ring: np.ndarray
    column: np.ndarray
    laser: np.ndarray
    ret: np.ndarray
    raw_label: np.ndarray
    label: np.ndarray

    def __len__(self) -> int:
        return int(self.xyz.shape[0])


def laser_ids(options: WaymoOptions) -> tuple[int, ...]:
    """LaserName numbers of `options.lidars` (TOP = 1 first)."""
    return tuple(LIDAR_NAMES.index(name) + 1 for name in options.lidars)


def _laser_returns(reader: SegmentReader, timestamp: int, laser: int, options: WaymoOptions,
                   world_from_vehicle: np.ndarray) -> list[ReturnPoints]:
    images = reader.range_images(col.LIDAR, timestamp, laser, options.returns, np.float32)
    pose = None
    if laser == col.TOP:  # only TOP has per-pixel poses (lidar_pose); return 2 uses return 1's
        pose = reader.range_images(col.LIDAR_POSE, timestamp, laser, (1,), np.float32)[1]
    calibration = reader.laser(laser)
    where = reader.where(col.LIDAR, timestamp) + f" laser {col.LASER_NAMES[laser]}"
    return [range_image_points(images[ret], calibration, pixel_pose=pose, world_from_vehicle=world_from_vehicle,
                               where=f"{where} return {ret}") for ret in options.returns]


def _top_labels(reader: SegmentReader, timestamp: int, options: WaymoOptions,
                top: list[ReturnPoints]) -> list[np.ndarray]:
    """TOP's raw semantic class per point of each return, gathered at that return's mask."""
    images = reader.range_images(col.LIDAR_SEGMENTATION, timestamp, col.TOP, options.returns, np.int32)
    out = []
    for ret, points in zip(options.returns, top):
        image = images[ret]
        if image.ndim != 3 or image.shape[2] != 2 or image.shape[:2] != points.mask.shape:
            raise DataFileError(f"{reader.where(col.LIDAR_SEGMENTATION, timestamp)}: the return {ret} label image has "
                                f"shape {list(image.shape)}, the range image {list(points.mask.shape)} pixels")
        out.append(image[points.mask][:, SEMANTIC])
    return out


def frame_points(reader: SegmentReader, timestamp: int, options: WaymoOptions, *, labelled: bool,
                 lut: np.ndarray) -> FramePoints:
    """The frame's points (module docstring); `lut` maps raw Waymo types to learning classes.

    Raises:
        DataFileError: a component lacks the frame, images disagree in shape, or a label is outside the map.
    """
    world_from_vehicle = reader.world_from_vehicle(timestamp)
    parts: list[tuple[int, int, ReturnPoints, np.ndarray | None]] = []
    for laser in laser_ids(options):
        returns = _laser_returns(reader, timestamp, laser, options, world_from_vehicle)
        raw = _top_labels(reader, timestamp, options, returns) if laser == col.TOP and labelled else [None] * len(returns)
        parts += [(laser, ret, points, labels) for ret, points, labels in zip(options.returns, returns, raw)]
    raw_label = np.concatenate([np.zeros(len(p.row), np.int64) if labels is None else labels.astype(np.int64)
                                for _, _, p, labels in parts])
    label = learning_labels(raw_label, lut, where=reader.where(col.LIDAR_SEGMENTATION, timestamp))
    return FramePoints(
        xyz=np.concatenate([p.xyz for _, _, p, _ in parts]).reshape(-1, 3),
        intensity=np.concatenate([p.intensity for _, _, p, _ in parts]),
        elongation=np.concatenate([p.elongation for _, _, p, _ in parts]),
        nlz=np.concatenate([p.nlz for _, _, p, _ in parts]),
        ring=np.concatenate([np.clip(p.row, 0, 255).astype(np.uint8) for _, _, p, _ in parts]),
        column=np.concatenate([p.column for _, _, p, _ in parts]),
        laser=np.concatenate([np.full(len(p.row), laser, np.uint8) for laser, _, p, _ in parts]),
        ret=np.concatenate([np.full(len(p.row), ret, np.uint8) for _, ret, p, _ in parts]),
        raw_label=raw_label.astype(np.int32), label=label)
