"""The Synth4D adapter (CARLA towns of `.npy` scans and labels, GIPSO's split pickles), camera-free.

`adapter.py` is the adapter; `splits.py` reads the split pickles without running code from them;
`synth4d.yaml` is the learning map, CARLA tags onto 7 classes (docs/datasets/synth4d.md).
"""
