"""The 2D layout of one synthetic scene: a curving road, lane-following motion and the ground-class raster.

Coordinates: global x, y in metres, z up, ground plane z = 0. A road position is (s, lateral): arc length
along the centreline and signed offset to its left. Traffic drives on the right: the ego lane is at
lateral -1.85 m, the oncoming lane at +1.85 m, parking lanes at +-5.5 m.

The ground raster follows the nuScenes `MapMask` convention (0.1 m cells, origin at the bottom-left
corner of the image, row 0 at the largest y), so its driveable-surface mask is written directly as the
map PNG, and every global x, y inside the world is positive.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from superflow.synth.categories import RAW_INDEX

ROAD_HALF_WIDTH_M = 7.0
SIDEWALK_OUTER_M = 10.0
LANE_OFFSETS_M = {"ego": -1.85, "oncoming": 1.85, "park_right": -5.5, "park_left": 5.5}
RASTER_RESOLUTION_M = 0.1
_CURVE_STEP_M = 0.25


@dataclass(frozen=True)
class RoadCurve:
    """Centreline sampled every `step` metres of arc length from `s_min`: positions (M, 2) float64
    (global) and headings (M,) float64 (rad, unwrapped)."""

    s_min: float
    step: float
    xy: np.ndarray
    heading: np.ndarray

    @property
    def s_max(self) -> float:
        """Arc length of the last sample."""
        return self.s_min + self.step * (len(self.heading) - 1)

    def pose(self, s: np.ndarray, lateral: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Position (N, 2) and heading (N,) at arc lengths `s` (N,) and lateral offsets (left positive)."""
        s = np.atleast_1d(np.asarray(s, dtype=np.float64))
        f = np.clip((s - self.s_min) / self.step, 0.0, len(self.heading) - 1.000001)
        i = np.floor(f).astype(np.int64)
        w = f - i
        xy = self.xy[i] * (1.0 - w)[:, None] + self.xy[i + 1] * w[:, None]
        heading = self.heading[i] * (1.0 - w) + self.heading[i + 1] * w
        normal = np.stack([-np.sin(heading), np.cos(heading)], axis=-1)
        return xy + normal * np.broadcast_to(np.asarray(lateral, dtype=np.float64), s.shape)[:, None], heading


@dataclass(frozen=True)
class LaneMotion:
    """Lane-following motion: s(t) = s0 + speed*t + amplitude*(sin(omega*t + phase) - sin(phase)),
    `direction` +1 drives towards increasing s, -1 against it. `t` is seconds since the scene start."""

    s0: float
    speed: float
    lateral: float
    direction: int = 1
    amplitude: float = 0.0
    omega: float = 0.0
    phase: float = 0.0

    def arc_length(self, t: np.ndarray | float) -> np.ndarray:
        """Arc length (N,) float64 at times `t` (N,) seconds."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        wobble = self.amplitude * (np.sin(self.omega * t + self.phase) - np.sin(self.phase))
        return self.s0 + self.direction * (self.speed * t + wobble)

    def global_from_object(self, curve: RoadCurve, t: float, z: float = 0.0) -> np.ndarray:
        """(4, 4) float64 pose at time `t`: x along the direction of travel, z up, origin at height `z`."""
        xy, heading = curve.pose(self.arc_length(t), self.lateral)
        yaw = heading[0] + (0.0 if self.direction > 0 else np.pi)
        c, s = np.cos(yaw), np.sin(yaw)
        return np.array([[c, -s, 0.0, xy[0, 0]], [s, c, 0.0, xy[0, 1]], [0.0, 0.0, 1.0, z], [0.0, 0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class GroundLayout:
    """Raw nuScenes class of the ground per 0.1 m cell, (H, W) uint8, plus a paint mask (H, W) bool for
    lane markings. Cell (row, col) covers x in [col, col+1)*res, y in [H-row-1, H-row)*res."""

    classes: np.ndarray
    paint: np.ndarray
    resolution: float

    def lookup(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(raw class (N,) uint8, paint (N,) bool) at global x, y (N,); outside the raster is terrain."""
        height, width = self.classes.shape
        col = np.floor(x / self.resolution).astype(np.int64)
        row = height - 1 - np.floor(y / self.resolution).astype(np.int64)
        inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
        col, row = np.where(inside, col, 0), np.where(inside, row, 0)
        classes = np.where(inside, self.classes[row, col], RAW_INDEX["flat.terrain"]).astype(np.uint8)
        return classes, inside & self.paint[row, col]


def build_curve(rng: np.random.Generator, *, s_min: float, s_max: float, margin_m: float) -> RoadCurve:
    """A gently curving centreline (radius >~ 90 m) over [s_min, s_max], shifted so that the world's
    bounding box plus `margin_m` starts at the global origin."""
    s = np.arange(s_min, s_max + _CURVE_STEP_M, _CURVE_STEP_M)
    heading = np.full_like(s, rng.uniform(-np.pi, np.pi))
    for wavelength, amplitude in ((rng.uniform(180.0, 260.0), rng.uniform(0.15, 0.35)),
                                  (rng.uniform(90.0, 130.0), rng.uniform(0.04, 0.1))):
        heading += amplitude * np.sin(2.0 * np.pi * s / wavelength + rng.uniform(0.0, 2.0 * np.pi))
    steps = np.stack([np.cos(heading[:-1]), np.sin(heading[:-1])], axis=-1) * _CURVE_STEP_M
    xy = np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    xy = xy - xy.min(axis=0) + margin_m
    return RoadCurve(s_min=float(s_min), step=_CURVE_STEP_M, xy=xy, heading=heading)


def _to_pixels(xy: np.ndarray, height: int) -> np.ndarray:
    """Global (N, 2) metres -> int32 raster (col, row) for cv2 drawing, with 4 fractional bits."""
    cols = xy[:, 0] / RASTER_RESOLUTION_M
    rows = height - xy[:, 1] / RASTER_RESOLUTION_M
    return np.round(np.stack([cols, rows], axis=-1) * 16.0).astype(np.int32)


def band_polygon(curve: RoadCurve, s0: float, s1: float, lat0: float, lat1: float) -> np.ndarray:
    """Global (N, 2) outline of the road-aligned band [s0, s1] x [lat0, lat1]."""
    s = np.linspace(s0, s1, max(2, int(np.ceil((s1 - s0) / 2.0)) + 1))
    inner, _ = curve.pose(s, lat0)
    outer, _ = curve.pose(s, lat1)
    return np.concatenate([inner, outer[::-1]])


def rasterise_layout(curve: RoadCurve, lots: list[tuple[np.ndarray, int]], islands: list[tuple[np.ndarray, int]],
                     extent_m: tuple[float, float]) -> GroundLayout:
    """Paint the ground: terrain everywhere, then lot polygons (global (N, 2), raw class), the sidewalk
    and road bands, island polygons drawn over the road, and dashed lane markings."""
    width = int(np.ceil(extent_m[0] / RASTER_RESOLUTION_M))
    height = int(np.ceil(extent_m[1] / RASTER_RESOLUTION_M))
    classes = np.full((height, width), RAW_INDEX["flat.terrain"], dtype=np.uint8)
    for polygon, raw_class in lots:
        cv2.fillPoly(classes, [_to_pixels(polygon, height)], int(raw_class), lineType=cv2.LINE_8, shift=4)
    centre = _to_pixels(curve.xy, height)
    for half_width, raw_class in ((SIDEWALK_OUTER_M, "flat.sidewalk"), (ROAD_HALF_WIDTH_M, "flat.driveable_surface")):
        thickness = int(round(2.0 * half_width / RASTER_RESOLUTION_M))
        cv2.polylines(classes, [centre], False, RAW_INDEX[raw_class], thickness=thickness, lineType=cv2.LINE_8, shift=4)
    for polygon, raw_class in islands:
        cv2.fillPoly(classes, [_to_pixels(polygon, height)], int(raw_class), lineType=cv2.LINE_8, shift=4)
    paint = np.zeros((height, width), dtype=np.uint8)
    dash = int(round(3.0 / curve.step))
    for start in range(0, len(curve.xy) - dash, 3 * dash):
        cv2.polylines(paint, [centre[start:start + dash]], False, 1, thickness=2, lineType=cv2.LINE_8, shift=4)
    for lateral in (-ROAD_HALF_WIDTH_M + 0.3, ROAD_HALF_WIDTH_M - 0.3):
        s = curve.s_min + curve.step * np.arange(len(curve.xy))
        edge, _ = curve.pose(s, lateral)
        cv2.polylines(paint, [_to_pixels(edge, height)], False, 1, thickness=2, lineType=cv2.LINE_8, shift=4)
    return GroundLayout(classes=classes, paint=paint.astype(bool), resolution=RASTER_RESOLUTION_M)
