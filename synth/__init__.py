"""The synthetic world: a driving world written in the real nuScenes v1.0 format, with extra ground
truth, and a SemanticKITTI-format counterpart; a dataset writer outside the pipeline's production path.

`generate.generate_world(config.SynthConfig(out=...))` writes tables, LiDAR sweeps (32 beams, 20 Hz),
six camera images per keyframe, lidarseg labels and a map; `ground_truth.py` documents and loads the
per-pixel class/instance/depth maps and object tracks stored in `superflow_gt/` beside the dataset;
`kitti.py` writes the SemanticKITTI counterpart, and `scribblekitti.py`, `semanticposs.py` and
`semanticstf.py` those datasets' formats (their scans cast by `scan_world.py`), and `rellis3d.py`,
`synlidar.py`, `daps3d.py` and `synth4d.py` theirs (a static roadside world scanned by an organised
LiDAR, `grid_world.py`). For the pipeline,
`adapter.py` reads the world with its annotation maps (catalog entry: `datasets.SYNTHETIC`); `demo.py`
is the pipeline half of `make demo` and `cli.py` the commands that drive the world. Import each name
from the module that defines it.
"""
