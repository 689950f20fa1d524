"""The SemanticPOSS adapter: KITTI-layout sequences 00-05 with a `.tag` range-image mask per scan.

`adapter.py` is the adapter (the KITTI layout's, `superflow.pipeline.datasets.kitti_layout`, plus the
tag file); `semanticposs.yaml` is its learning map (a label config).
"""
