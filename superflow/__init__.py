"""SuperFlow: image-to-LiDAR pretraining. The code lives in `schemas/`, `pipeline/` and `trainer/`."""

__version__ = "0.1.0"
