"""The probe image a model is run on once when it is loaded, to refuse damaged weights before any sample.

A model file whose values are NaN, or so large that float32 overflows, loads without complaint and then
turns every image into NaN features, a constant map, or one class: nothing downstream can tell that from
data. One forward pass on a fixed, textured image (smooth colour gradients, a checkerboard and a few
flat patches, so that every layer sees edges, texture and flat regions) shows it at once.
"""

from __future__ import annotations

import numpy as np


def probe_image(height: int, width: int) -> np.ndarray:
    """A deterministic (height, width, 3) uint8 RGB image with gradients, edges and flat regions."""
    if height < 1 or width < 1:
        raise ValueError(f"a probe image needs a positive size, got {height} x {width}")
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    red = 255.0 * x / max(width - 1, 1)
    green = 255.0 * y / max(height - 1, 1)
    checker = ((np.floor(x / 8) + np.floor(y / 8)) % 2) * 160.0 + 40.0
    image = np.stack([red, green, checker], axis=-1)
    image[: height // 4, : width // 4] = (200.0, 30.0, 30.0)  # a flat patch with a sharp border
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)
