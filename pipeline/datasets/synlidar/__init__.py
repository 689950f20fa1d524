"""The SynLiDAR adapter (`NN/velodyne/*.bin`, `NN/labels/*.label`), camera-free.

`adapter.py` is the adapter; `synlidar-19.yaml` (the authors' 19-class map, the default),
`synlidar-cosmix.yaml` and `synlidar-7.yaml` are its learning maps (docs/datasets/synlidar.md).
"""
