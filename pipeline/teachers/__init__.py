"""Frozen 2D teachers (DINOv2 ViT-S/B/L-14, ResNet-50, ONNX, a labelled random-init demo) and the
superpixel pooling of their feature maps. The maths is written up in docs/FEATURES.md.

`settings.py` holds `TeacherConfig`, `catalog.py` builds a teacher by name (`build_teacher`), `base.py`
the `Teacher` protocol, `pooling.py` the pooling, `hf_teacher.py` Hugging Face folders; import each name
from the module that defines it.
This package imports nothing, so the config layer and worker start-up do not pay for torch.
"""
