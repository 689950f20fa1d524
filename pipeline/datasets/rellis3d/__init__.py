"""The RELLIS-3D adapter (Ouster OS1-64 scans and labels, poses, the pt_*.lst splits), camera-free.

`adapter.py` is the adapter; `index.py` reads the split lists and the sequences' poses; `rellis3d.yaml`
is the official LiDAR learning map (docs/datasets/rellis3d.md).
"""
