"""Superpixel backends (image -> `SuperpixelResult`), their quality measures, and the view-consistency rule.

Backends, chosen by name in `SuperpixelConfig.backend` (`settings.py`; built by `backends.make_segmenter`):
    "slic": scikit-image SLIC on the full image with SLidR's parameters (the reference, `slic.py`);
    "slic_fast": coarse-to-fine SLIC, same parameters, ~50x faster on one core at higher boundary
        recall, ASA and explained variation (`slic.py`, `slic_refine.py`, `slic_connect.py`;
        benchmarks/bench_superpixels.py);
    "onnx": a segmentation model exported to ONNX (semantic superpixels; contract in `onnx_backend.py`);
    "feature_clusters": label-free semantic superpixels, the clusters of the teacher's patch features
        (k-means fitted once per dataset by the run's `clusters` step; `clusters.py`, `kmeans.py`);
    "synthetic_gt": a dataset's own per-camera annotation maps (the synthetic world's), an oracle
        (`ground_truth.py`).

The superpixels stage sees every backend as a `Segmenter`: a sample's camera images in, one result per
camera out. `view_consistency.py` is the rule the unify stage applies to semantic results of
overlapping cameras. Import each name from the module that defines it; this package imports nothing,
so the config layer (`settings.py`) loads without scikit-image, onnxruntime or torch.
"""
