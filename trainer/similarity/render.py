"""Draw `SimilarityMaps` as one PNG: the 3D backbone panel beside the 2D teacher panel (OpenCV + numpy).

A header names the sample, the camera (channel and index) and the query point. Each panel is the
query camera's image (``--image FILE``, when the user supplies the camera's picture:
the shards do not store images or their paths) or a black canvas of the image's size, with every
projected point drawn as a small disc coloured by its similarity and the query point marked by a white
cross. Colours are OpenCV's JET map stretched over each panel's own [min, max] (blue = least, red = most
similar, as in the paper's heat maps; both ends are printed in the title): cosines of untrained or
demo features often all lie near 1, where a fixed [-1, 1] scale would paint everything red. As `trainer.eval.report.plot_bev`, it
rasterises with numpy + OpenCV (a runtime dependency; matplotlib is a test-only one).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from superflow.schemas.atomic import atomic_write_bytes
from superflow.trainer.errors import TrainerError
from superflow.trainer.similarity.maps import SimilarityMaps

logger = logging.getLogger(__name__)

POINT_RADIUS_PX = 2
TITLE_BAND_PX = 36


def similarity_range(similarity: NDArray[np.floating]) -> tuple[float, float]:
    """(min, max) of the finite similarities ((0, 1) when there is none)."""
    finite = np.asarray(similarity, dtype=np.float64)
    finite = finite[np.isfinite(finite)]
    return (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)


def similarity_colors(similarity: NDArray[np.floating]) -> NDArray[np.uint8]:
    """(K, 3) RGB colours through OpenCV's JET map over [min, max] of ``similarity`` (NaN -> grey)."""
    import cv2

    sim = np.asarray(similarity, dtype=np.float64)
    low, high = similarity_range(sim)
    unit = (np.nan_to_num(sim, nan=low) - low) / max(high - low, 1e-12)
    level = np.round(np.clip(unit, 0.0, 1.0) * 255.0).astype(np.uint8)
    bgr = cv2.applyColorMap(level.reshape(-1, 1), cv2.COLORMAP_JET).reshape(-1, 3)
    rgb = bgr[:, ::-1].copy()
    rgb[np.isnan(sim)] = 128
    return rgb


def _panel(maps: SimilarityMaps, similarity: NDArray[np.float64], background: NDArray[np.uint8] | None,
           title: str) -> NDArray[np.uint8]:
    import cv2

    width, height = maps.image_size
    canvas = np.zeros((height, width, 3), np.uint8) if background is None else background.copy()
    drawn = ~np.isnan(similarity)
    colors = similarity_colors(similarity)
    order = np.flatnonzero(drawn)[np.argsort(similarity[drawn], kind="stable")]  # most similar on top
    for k in order:
        u, v = (int(round(float(c))) for c in maps.uv[k])
        cv2.circle(canvas, (u, v), POINT_RADIUS_PX, tuple(int(c) for c in colors[k]), -1, cv2.LINE_AA)
    qu, qv = (int(round(float(c))) for c in maps.query_uv)
    cv2.drawMarker(canvas, (qu, qv), (255, 255, 255), cv2.MARKER_CROSS, 14, 2)
    band = np.full((TITLE_BAND_PX, width, 3), 255, np.uint8)
    low, high = similarity_range(similarity)
    cv2.putText(band, title, (6, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(band, f"cos {low:.3f} (blue) .. {high:.3f} (red)", (6, 31), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                (0, 0, 0), 1, cv2.LINE_AA)
    panel = np.concatenate([band, canvas], axis=0)
    panel[:, -1] = 255
    return panel


def load_camera_image(path: str | os.PathLike[str], image_size: tuple[int, int]) -> NDArray[np.uint8]:
    """An RGB camera image of exactly ``image_size`` (width, height): the pairs' pixels refer to it."""
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise TrainerError(f"--image {path}: not a readable image file")
    if (image.shape[1], image.shape[0]) != tuple(image_size):
        raise TrainerError(f"--image {path} is {image.shape[1]}x{image.shape[0]}, the camera's image is "
                           f"{image_size[0]}x{image_size[1]}: pass that camera's full-resolution image of this sample")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def draw_similarity(maps: SimilarityMaps, path: str | os.PathLike[str], *, teacher: str,
                    image: NDArray[np.uint8] | None = None, camera: str = "", token: str = "") -> Path:
    """Write the two-panel PNG (3D backbone | 2D teacher per superpixel) under a header naming the
    sample, the camera (its channel, e.g. CAM_FRONT, and index) and the query point; returns its path."""
    import cv2

    left = _panel(maps, maps.sim3d, image, f"3D backbone, point {maps.query}")
    right = _panel(maps, maps.sim2d, image, f"2D teacher {teacher} (superpixels)")
    panels = np.concatenate([left, right], axis=1)
    header = np.full((TITLE_BAND_PX, panels.shape[1], 3), 255, np.uint8)
    name = f"{camera} (camera {maps.camera})" if camera else f"camera {maps.camera}"
    cv2.putText(header, f"{name}, {'sample ' + token + ', ' if token else ''}query point {maps.query} (white cross)",
                (6, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    final = Path(path)
    # Encoded in memory in the format its name asks for, then written under a hidden temporary name and
    # renamed: a kill leaves no half-written image.
    try:
        ok, encoded = cv2.imencode(final.suffix or ".png", cv2.cvtColor(np.concatenate([header, panels], axis=0),
                                                                      cv2.COLOR_RGB2BGR))
    except cv2.error:
        ok = False
    if not ok:
        raise TrainerError(f"could not encode {final}: name it with an image extension OpenCV writes (.png)")
    try:
        atomic_write_bytes(final, encoded.tobytes())
    except OSError as e:
        raise TrainerError(f"could not write {final} ({e.strerror or e}); check the folder is writable") from None
    logger.info("wrote similarity map %s (%s, %d points)", final, name, len(maps.point_index))
    return final
