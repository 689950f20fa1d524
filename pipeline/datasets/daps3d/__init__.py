"""The DAPS-3D adapter (DAPS-1 or DAPS-2: `data/NN/clouds/`, `data/NN/labels/`), camera-free.

`adapter.py` is the adapter; `daps3d.yaml` its learning map, SemanticKITTI raw ids onto vehicle, human,
surface, obstacle (docs/datasets/daps3d.md).
"""
