"""The SemanticKITTI adapter (velodyne scans, semantic labels, calib/poses/times), without the devkit.

`adapter.py` is the adapter; `reader.py` indexes the sequences; `io.py` reads the files; `constants.py`
holds the learning map and class names.
"""
