"""Superpixel backends (image -> `SuperpixelResult`) and their quality measures.

Backends, chosen by name in `SuperpixelConfig.backend`:
    "slic": scikit-image SLIC on the full image with SLidR's parameters (the reference);
    "slic_fast": coarse-to-fine SLIC, same parameters, ~25x faster on one core at higher boundary
        recall and ASA (benchmarks/bench_superpixels.py);
    "onnx": a segmentation model exported to ONNX (semantic superpixels; contract in onnx_backend);
    "feature_clusters": label-free semantic superpixels, the clusters of the teacher's patch features
        (k-means fitted once per dataset by the pipeline's `clusters` step; see clusters.py);
    "synthetic_gt": a dataset's own per-camera annotation maps (the synthetic world's), an oracle.

The superpixels stage sees every backend as a `Segmenter` (`make_segmenter`): a sample's camera
images in, one result per camera out.

The package imports nothing until a name is asked for (`from superflow.pipeline.superpixels import
SuperpixelConfig` loads only `settings.py`): the config layer and worker start-up do not pay for
scikit-image, onnxruntime or torch.
"""

from __future__ import annotations

from superflow.pipeline.lazy import lazy_exports

# name -> the module of this package that defines it
_EXPORTS = {
    "BACKENDS": "backends",
    "ImageSegmenter": "backends",
    "TruthSegmenter": "backends",
    "make_backend": "backends",
    "make_segmenter": "backends",
    "BACKEND_NAMES": "settings",
    "FastSlicConfig": "settings",
    "FeatureClustersConfig": "settings",
    "OnnxConfig": "settings",
    "SlicConfig": "settings",
    "SuperpixelConfig": "settings",
    "reads_truth": "settings",
    "FeatureClustersBackend": "clusters",
    "OnnxBackend": "onnx_backend",
    "SuperpixelBackend": "result",
    "SuperpixelResult": "result",
    "result_from_labels": "result",
    "FastSlicBackend": "slic",
    "SlicBackend": "slic",
    "slic_fast": "slic",
    "slic_reference": "slic",
}


__getattr__ = lazy_exports(__name__, _EXPORTS)


__all__ = sorted(_EXPORTS)
