"""The SemanticSTF adapter: split folders of 5-float scans and whole-value labels, no poses.

`adapter.py` is the adapter (it shares the KITTI layout's `.label` reader, nothing of its sequences);
`semanticstf.yaml` is its learning map (a label config).
"""
