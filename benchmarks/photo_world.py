"""The photograph world of the benchmarks: the synthetic nuScenes world with real photographs as its
camera images, and a ground-truth-free superpixel quality measure for it.

The synthetic world's ray-cast images are smooth; real camera images are not. Here every keyframe
JPEG of a generated world is replaced by one of six photographs that scikit-image ships (no
download), resized to the world's image size: astronaut, coffee, chelsea, rocket (natural photographs),
immunohistochemistry (dense texture) and gravel (a grey texture, the hardest case for SLIC). Sample i,
camera c gets photograph (c + i) mod 6, so every sample holds all six. The LiDAR, poses and tables
stay the synthetic world's, so every stage runs unchanged; the ground-truth maps no longer match the
images, so quality is measured without them:

- segment counts (skimage's SLIC, SLidR's, is the reference range);
- explained variation (Moore et al. 2008): the share of the image's colour variance that the
  per-superpixel mean colours explain, sum_s n_s |mu_s - mu|^2 / sum_p |x_p - mu|^2 (higher is better;
  1 would be one superpixel per pixel).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
from skimage import data

PHOTOS = ("astronaut", "coffee", "chelsea", "rocket", "immunohistochemistry", "gravel")
PHOTO_MARKER = "photo_world.json"


def photograph(name: str, width: int, height: int) -> np.ndarray:
    """(height, width, 3) uint8 RGB: the skimage photograph `name`, grey ones repeated to 3 channels."""
    image = getattr(data, name)()
    if image.ndim == 2:
        image = np.repeat(image[:, :, None], 3, axis=2)
    return cv2.resize(np.ascontiguousarray(image[:, :, :3]), (width, height), interpolation=cv2.INTER_LINEAR)


def ensure_photo_world(path: Path, make_world: Callable[[Path], Path], width: int, height: int) -> Path:
    """A world at `path` made by `make_world` whose keyframe camera JPEGs are photographs.

    `make_world` generates the synthetic world at a path, or reuses the one there; the photographs are
    written over its images once (a marker file records it; a regenerated world has none)."""
    make_world(path)
    marker = path / PHOTO_MARKER
    settings = {"photos": list(PHOTOS), "width": width, "height": height}
    if marker.is_file() and json.loads(marker.read_text()) == settings:
        return path
    photos = [photograph(name, width, height) for name in PHOTOS]
    cameras = sorted(p for p in (path / "samples").iterdir() if p.name.startswith("CAM_"))
    for c, folder in enumerate(cameras):
        for i, jpeg in enumerate(sorted(folder.glob("*.jpg"))):
            bgr = np.ascontiguousarray(photos[(c + i) % len(photos)][:, :, ::-1])
            if not cv2.imwrite(str(jpeg), bgr, [cv2.IMWRITE_JPEG_QUALITY, 90]):
                raise SystemExit(f"could not write {jpeg}")
    marker.write_text(json.dumps(settings))
    return path


def explained_variation(image_rgb: np.ndarray, segments: np.ndarray) -> float:
    """Share of the colour variance explained by the superpixels' mean colours (RGB, 0..1)."""
    pixels = image_rgb.reshape(-1, 3).astype(np.float64)
    ids = np.asarray(segments).ravel().astype(np.int64)
    count = np.bincount(ids).astype(np.float64)
    used = count > 0
    means = np.stack([np.bincount(ids, weights=pixels[:, k])[used] / count[used] for k in range(3)], axis=1)
    centre = pixels.mean(axis=0)
    total = float(((pixels - centre) ** 2).sum())
    between = float((count[used][:, None] * (means - centre) ** 2).sum())
    return between / total if total > 0 else 1.0
