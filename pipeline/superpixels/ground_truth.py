"""The `synthetic_gt` superpixel backend: semantic superpixels from a dataset's per-camera ground truth.

A stand-in for a vision foundation model where a dataset ships annotation maps (the synthetic world
does; no VFM weights can be had here): each camera's class map (learning classes, 0 = sky and ignored
classes) is the class map; objects (things) are split by their object id, stuff by 8-connected
components per class. The maps come from the dataset's adapter (`DatasetAdapter.camera_truth`), like
the images of the other backends. Outputs that depend on it say so: `frames.superpixel_backend` is
"synthetic_gt". It is an oracle, so never use it to report superpixel quality.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from superflow.pipeline.base.records import CameraTruth
from superflow.pipeline.superpixels.result import SuperpixelResult, result_from_labels
from superflow.pipeline.superpixels.semantic import components_per_class

BACKEND_NAME = "synthetic_gt"
NUM_CLASSES = 17  # the 16 nuScenes lidarseg classes + 0 (ignore, sky)


def ground_truth_superpixels(truths: Sequence[CameraTruth]) -> list[SuperpixelResult]:
    """Semantic superpixels of a sample's cameras from their annotation maps, in camera order."""
    results = []
    for truth in truths:
        class_map = truth.class_map.astype(np.int16)
        stuff = components_per_class(class_map).astype(np.int64)
        # Things get ids above every stuff component, one per (object id, class) pair.
        things = truth.instance.astype(np.int64) * NUM_CLASSES + class_map + int(stuff.max(initial=0)) + 1
        segments = np.where(truth.instance > 0, things, stuff)
        results.append(result_from_labels(segments, class_map))
    return results
