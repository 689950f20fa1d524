"""Which grid rectangle of a sensor's rays each primitive can touch (conservative, never too small).

Camera: the pixel bounding box of the projected bounding-box corners, after clipping the box against the
near plane (a box that straddles the camera plane keeps its edge crossings). LiDAR: the azimuth interval
of the corners seen from the sensor axis; the projection of a convex body onto the LiDAR's x-y plane is
the convex hull of its projected corners, so the extreme azimuths are at corners unless the body
surrounds the axis, in which case every column is tested.
"""

from __future__ import annotations

import numpy as np

_NEAR = 0.05
_EDGES = np.array([(i, i | bit) for i in range(8) for bit in (1, 2, 4) if not i & bit])


def _to_sensor(corners: np.ndarray, sensor_from_global: np.ndarray) -> np.ndarray:
    return corners @ sensor_from_global[:3, :3].T + sensor_from_global[:3, 3]


def camera_rects(corners: np.ndarray, cam_from_global: np.ndarray, intrinsics: np.ndarray, width: int, height: int,
                 max_depth: float, margin_px: int = 0) -> list[tuple[int, int, int, int, int]]:
    """(index, row0, row1, col0, col1) pixel rectangles for primitives with world corners (P, 8, 3);
    `margin_px` widens each (a lens whose pixels lie up to that far from the pinhole's)."""
    cam = _to_sensor(corners, cam_from_global)
    z = cam[..., 2]
    candidate = (z.max(axis=1) > _NEAR) & (z.min(axis=1) < max_depth)
    rects: list[tuple[int, int, int, int, int]] = []
    fx, fy, cx, cy = intrinsics[0, 0], intrinsics[1, 1], intrinsics[0, 2], intrinsics[1, 2]
    for index in np.flatnonzero(candidate):
        points = cam[index]
        front = points[points[:, 2] > _NEAR]
        if len(front) < 8:
            a, b = points[_EDGES[:, 0]], points[_EDGES[:, 1]]
            crossing = (a[:, 2] > _NEAR) != (b[:, 2] > _NEAR)
            a, b = a[crossing], b[crossing]
            w = (_NEAR - a[:, 2]) / (b[:, 2] - a[:, 2])
            front = np.concatenate([front, a + w[:, None] * (b - a)])
        u = fx * front[:, 0] / front[:, 2] + cx
        v = fy * front[:, 1] / front[:, 2] + cy
        # Pixel j is tested when its centre j + 0.5 may lie inside; one pixel of slack absorbs rounding.
        slack = 1 + margin_px
        c0, c1 = max(0, int(np.floor(u.min())) - slack), min(width, int(np.ceil(u.max())) + slack)
        r0, r1 = max(0, int(np.floor(v.min())) - slack), min(height, int(np.ceil(v.max())) + slack)
        if c0 < c1 and r0 < r1:
            rects.append((int(index), r0, r1, c0, c1))
    return rects


def lidar_rects(corners: np.ndarray, lidar_from_global: np.ndarray, rings: int, azimuth_steps: int,
                max_range: float) -> list[tuple[int, int, int, int, int]]:
    """(index, 0, rings, col0, col1) rectangles on the LiDAR grid, where column j looks at azimuth
    2*pi*j/azimuth_steps; an interval that wraps past column 0 yields two rectangles."""
    pts = _to_sensor(corners, lidar_from_global)
    centre = pts.mean(axis=1)
    radius = np.linalg.norm(pts - centre[:, None, :], axis=2).max(axis=1)
    candidate = np.linalg.norm(centre, axis=1) - radius < max_range
    azimuth = np.arctan2(pts[..., 1], pts[..., 0])
    centre_azimuth = np.arctan2(centre[:, 1], centre[:, 0])
    relative = (azimuth - centre_azimuth[:, None] + np.pi) % (2.0 * np.pi) - np.pi
    low, high = relative.min(axis=1), relative.max(axis=1)
    step = 2.0 * np.pi / azimuth_steps
    rects: list[tuple[int, int, int, int, int]] = []
    for index in np.flatnonzero(candidate):
        if high[index] - low[index] >= np.pi * 0.98:
            rects.append((int(index), 0, rings, 0, azimuth_steps))
            continue
        c0 = int(np.floor((centre_azimuth[index] + low[index]) / step)) - 1
        c1 = int(np.ceil((centre_azimuth[index] + high[index]) / step)) + 2
        if c1 - c0 >= azimuth_steps:
            rects.append((int(index), 0, rings, 0, azimuth_steps))
            continue
        c0, c1 = c0 % azimuth_steps, (c1 - c0) + c0 % azimuth_steps
        if c1 <= azimuth_steps:
            rects.append((int(index), 0, rings, c0, c1))
        else:
            rects.append((int(index), 0, rings, c0, azimuth_steps))
            rects.append((int(index), 0, rings, 0, c1 - azimuth_steps))
    return rects
