"""The `synthetic_gt` superpixel source: semantic superpixels read from a synthetic world's ground truth.

A stand-in for a vision foundation model on the synthetic world only (no VFM weights can be had
here): each camera's rendered class map, mapped to the nuScenes 16 classes (0 = sky and ignored
classes), becomes the class map; objects (things) are split by their object id, stuff by 8-connected
components per class. Outputs that depend on it say so: `frames.superpixel_backend` is
"synthetic_gt". It is an oracle, so never use it to report superpixel quality.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from superflow.pipeline.superpixels.result import SuperpixelResult, result_from_labels
from superflow.pipeline.superpixels.semantic import components_per_class
from superflow.pipeline.synth.ground_truth import load_camera_gt

BACKEND_NAME = "synthetic_gt"
NUM_CLASSES = 17  # the 16 nuScenes lidarseg classes + 0 (ignore, sky)


def ground_truth_superpixels(
    dataroot: Path, version: str, camera_tokens: Sequence[str], labels16: Callable[[np.ndarray], np.ndarray]
) -> list[SuperpixelResult]:
    """Semantic superpixels of a sample's cameras from the world's ground truth.

    Args:
        dataroot, version: the synthetic world.
        camera_tokens: the cameras' sample_data tokens, in camera order.
        labels16: raw nuScenes class index -> 16-class label (the dataset adapter's mapping).

    Raises:
        DataFileError: a ground-truth map is missing (the dataroot is not a synthetic world).
    """
    results = []
    for token in camera_tokens:
        gt = load_camera_gt(dataroot, version, token)
        class_map = labels16(gt.raw_class.ravel()).reshape(gt.raw_class.shape).astype(np.int16)
        stuff = components_per_class(class_map).astype(np.int64)
        # Things get ids above every stuff component, one per (object id, class) pair.
        things = gt.instance.astype(np.int64) * NUM_CLASSES + class_map + int(stuff.max(initial=0)) + 1
        segments = np.where(gt.instance > 0, things, stuff)
        results.append(result_from_labels(segments, class_map))
    return results
