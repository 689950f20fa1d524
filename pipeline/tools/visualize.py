"""Pictures of one sample for people: superpixel boundaries over the camera images, projected points
coloured by superpoint id. Pure drawing (numpy in, a BGR image out) plus one `write_png`; the caller
(`superflow.pipeline.tools.inspect`) gathers the images, maps and pairs.

The mosaic puts the six nuScenes cameras where they sit on the car (front row: FRONT_LEFT, FRONT,
FRONT_RIGHT; back row: BACK_LEFT, BACK, BACK_RIGHT), each scaled to `tile_width` so that both the
192x108 test images and the 1600x900 nuScenes ones give a readable picture.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from superflow.pipeline.base.errors import DataFileError
from superflow.schemas.atomic import atomic_write_bytes

logger = logging.getLogger(__name__)

NUSCENES_LAYOUT = (
    ("CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT"),
    ("CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT"),
)
BOUNDARY_BGR = (0, 255, 255)  # yellow: stands out on both sky and road
NO_SUPERPOINT_BGR = (140, 140, 140)
_GOLDEN = 0.6180339887498949  # hue step: neighbouring ids get far-apart colours
_FONT = cv2.FONT_HERSHEY_SIMPLEX


@dataclass(frozen=True)
class CameraView:
    """What is drawn for one camera.

    Attributes:
        channel: the camera channel, e.g. CAM_FRONT.
        image_rgb: (H, W, 3) uint8 RGB image.
        segments: (H, W) integer superpixel map of the image, or None to draw no boundaries.
        uv: (P, 2) float pixel coordinates of the points this camera sees (u = column, v = row).
        superpoint: (P,) int superpoint id of each of those points, -1 where it has none.
    """

    channel: str
    image_rgb: np.ndarray
    segments: np.ndarray | None
    uv: np.ndarray
    superpoint: np.ndarray


def id_colours(ids: np.ndarray) -> np.ndarray:
    """(P, 3) uint8 BGR colour of each id: a golden-ratio walk over hues; grey for -1."""
    ids = np.asarray(ids, dtype=np.int64)
    hue = ((ids * _GOLDEN) % 1.0 * 180).astype(np.uint8)  # OpenCV's 8-bit hue range is 0..179
    hsv = np.stack([hue, np.full_like(hue, 230), np.full_like(hue, 255)], axis=-1).reshape(-1, 1, 3)
    bgr = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR).reshape(-1, 3)
    bgr[ids < 0] = NO_SUPERPOINT_BGR
    return bgr


def boundary_mask(segments: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels whose right or lower neighbour belongs to another superpixel."""
    mask = np.zeros(segments.shape, dtype=bool)
    mask[:, :-1] |= segments[:, :-1] != segments[:, 1:]
    mask[:-1, :] |= segments[:-1, :] != segments[1:, :]
    return mask


def draw_view(view: CameraView, tile_width: int) -> np.ndarray:
    """One camera as a (h, tile_width, 3) uint8 BGR tile: image, boundaries, points, channel name."""
    height, width = view.image_rgb.shape[:2]
    scale = tile_width / width
    size = (tile_width, max(1, round(height * scale)))
    tile = cv2.resize(cv2.cvtColor(view.image_rgb, cv2.COLOR_RGB2BGR), size, interpolation=cv2.INTER_AREA
                      if scale < 1 else cv2.INTER_LINEAR)
    if view.segments is not None:
        # Boundaries at tile resolution, so they stay one pixel wide whatever the scale.
        seg = cv2.resize(view.segments.astype(np.int32), size, interpolation=cv2.INTER_NEAREST)
        tile[boundary_mask(seg)] = BOUNDARY_BGR
    radius = max(1, round(2 * max(1.0, tile_width / 640)))
    colours = id_colours(view.superpoint)
    # Pixel centres sit at integer uv, so the tile position of pixel u is (u + 0.5) * scale - 0.5.
    centres = np.rint((np.asarray(view.uv, dtype=np.float64) + 0.5) * scale - 0.5).astype(np.int64)
    for (x, y), colour in zip(centres, colours):
        cv2.circle(tile, (int(x), int(y)), radius, tuple(int(c) for c in colour), thickness=-1, lineType=cv2.LINE_AA)
    _label(tile, f"{view.channel}  {len(view.uv)} points", (6, 6))
    return tile


def sample_mosaic(views: Sequence[CameraView], *, tile_width: int = 640, title: str = "") -> np.ndarray:
    """All cameras of a sample as one (H, W, 3) uint8 BGR image, with a title bar and a legend.

    The nuScenes layout is used when the channels are the six nuScenes ones; otherwise rows of three
    in the given order.
    """
    if not views:
        raise ValueError("sample_mosaic needs at least one camera view")
    by_channel = {v.channel: v for v in views}
    if set(by_channel) == {c for row in NUSCENES_LAYOUT for c in row}:
        rows = [[by_channel[c] for c in row] for row in NUSCENES_LAYOUT]
    else:
        rows = [list(views[i:i + 3]) for i in range(0, len(views), 3)]
    tiles = [[draw_view(v, tile_width) for v in row] for row in rows]
    tile_h = max(t.shape[0] for row in tiles for t in row)
    canvas_rows = []
    for row in tiles:
        padded = [np.pad(t, ((0, tile_h - t.shape[0]), (0, 0), (0, 0))) for t in row]
        padded += [np.zeros((tile_h, tile_width, 3), np.uint8)] * (3 - len(padded))
        canvas_rows.append(np.concatenate(padded, axis=1))
    body = np.concatenate(canvas_rows, axis=0)
    header = np.full((56, body.shape[1], 3), 32, np.uint8)
    _label(header, title, (8, 6), background=False)
    legend = "yellow lines: superpixel boundaries; dots: projected LiDAR points coloured by superpoint id (grey: none)"
    _label(header, legend, (8, 30), background=False, scale=0.5)
    return np.concatenate([header, body], axis=0)


def write_png(path: str | Path, image_bgr: np.ndarray) -> Path:
    """Write a BGR image as PNG (parent folders created), atomically: encoded in memory, then written
    under a hidden temporary name and renamed, so a kill leaves no half-written PNG. Raises
    DataFileError if cv2 cannot encode it or the folder cannot be written."""
    path = Path(path)
    try:
        ok, encoded = cv2.imencode(".png", image_bgr)
    except cv2.error:  # an empty image or one of a depth PNG cannot hold
        ok = False
    if not ok:
        raise DataFileError(f"cannot encode PNG {path}: a {image_bgr.dtype} image of shape {image_bgr.shape}")
    try:
        atomic_write_bytes(path, encoded.tobytes())
    except OSError as e:
        raise DataFileError(f"cannot write PNG {path} ({e.strerror or e}); check that the folder is writable") from None
    logger.info("wrote %s (%dx%d)", path, image_bgr.shape[1], image_bgr.shape[0])
    return path


def _label(image: np.ndarray, text: str, origin: tuple[int, int], *, background: bool = True,
           scale: float = 0.55) -> None:
    """Draw white text with its top-left corner at `origin`, on a dark box unless `background` is False."""
    (w, h), base = cv2.getTextSize(text, _FONT, scale, 1)
    x, y = origin
    if background:
        cv2.rectangle(image, (x - 3, y - 3), (x + w + 3, y + h + base + 1), (0, 0, 0), thickness=-1)
    cv2.putText(image, text, (x, y + h), _FONT, scale, (255, 255, 255), 1, cv2.LINE_AA)
