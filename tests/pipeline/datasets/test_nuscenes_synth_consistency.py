"""Geometric consistency on the synthetic world: a projected LiDAR point lands on a pixel of its own class.

The synthetic world renders, per camera image, the raw class seen through every pixel centre
(`superflow.synth.ground_truth`). If our calibration chain were wrong (a swapped transform,
the ego pose at the wrong timestamp, a transposed rotation) points would land on other objects and
the agreement would collapse. It is not 1.0 because the LiDAR and the camera see the world from
different places (parallax at object edges) and at different times (moving objects).
"""

from __future__ import annotations

import numpy as np

from superflow.pipeline.datasets.nuscenes.io import read_lidarseg, read_points
from superflow.pipeline.datasets.nuscenes.reader import NuScenesReader
from superflow.pipeline.base.geometry import project_to_image
from superflow.synth.ground_truth import load_camera_gt

MIN_AGREEMENT = 0.95


def test_projected_points_hit_pixels_of_their_class(tiny_world) -> None:
    reader = NuScenesReader(tiny_world.dataroot, tiny_world.version)
    agree, total = 0, 0
    for record in reader.keyframes():
        points = read_points(record.lidar_path)
        labels = reader.labels16(read_lidarseg(record.lidarseg_path, len(points)))
        for cam in record.cameras:
            uv, _, mask = project_to_image(cam.cam_from_lidar, cam.intrinsics, points[:, :3], cam.width, cam.height)
            truth = load_camera_gt(tiny_world.dataroot, tiny_world.version, cam.sample_data_token)
            assert truth.raw_class.shape == (cam.height, cam.width)
            # A point at (u, v) lies in pixel [floor(v), floor(u)] (the ground-truth module's convention).
            cols, rows = np.floor(uv[mask]).astype(np.int64).T
            pixel_labels = reader.labels16(truth.raw_class[rows, cols])
            agree += int(np.count_nonzero(pixel_labels == labels[mask]))
            total += int(mask.sum())
    assert total > 1000, f"only {total} points projected into the cameras; the world or the chain is broken"
    share = agree / total
    assert share >= MIN_AGREEMENT, f"label agreement {share:.4f} ({agree}/{total}) is below {MIN_AGREEMENT}"
