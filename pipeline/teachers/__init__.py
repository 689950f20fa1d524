"""Frozen 2D teachers (DINOv2 ViT-S/B/L-14 and ResNet-50 from official `.pth` files or Hugging Face
folders, ONNX, a labelled random-init demo) and the superpixel pooling of their feature maps. The maths
is written up in docs/FEATURES.md.

The package imports nothing until a name is asked for (`TeacherConfig` loads only `settings.py`), so
the config layer and worker start-up do not pay for torch.
"""

from __future__ import annotations

from superflow.pipeline.lazy import lazy_exports

# name -> the module of this package that defines it
_EXPORTS = {
    "IMAGENET_MEAN": "base",
    "IMAGENET_STD": "base",
    "Teacher": "base",
    "TorchTeacher": "base",
    "imagenet_preprocess": "base",
    "TEACHERS": "catalog",
    "TeacherConfig": "settings",
    "build_teacher": "catalog",
    "load_teacher_weights": "checkpoints",
    "read_checkpoint": "checkpoints",
    "DEMO_TEACHER_NAME": "demo",
    "DemoCNN": "demo",
    "build_hf_teacher": "hf_teacher",
    "dinov2_state_from_vit": "hf_convert",
    "resnet_state_from_hf": "hf_convert",
    "vit_state_from_dinov2": "hf_convert",
    "resolve_hf_folder": "hf_source",
    "check_teacher_inputs": "inputs",
    "teacher_files": "inputs",
    "OnnxTeacher": "onnx_teacher",
    "export_onnx": "onnx_teacher",
    "PooledFeatures": "pooling",
    "bilinear_axis_weights": "pooling",
    "pooled_features": "pooling",
    "pooled_features_views": "pooling",
    "superpixel_weights": "pooling",
    "ResNet": "resnet",
    "ResNetConfig": "resnet",
    "VIT_CONFIGS": "vit",
    "DinoVisionTransformer": "vit",
    "VitConfig": "vit",
}


__getattr__ = lazy_exports(__name__, _EXPORTS)


__all__ = sorted(_EXPORTS)
