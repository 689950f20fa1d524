"""Frozen 2D teachers (DINOv2 ViT-S/B/L-14, ResNet-50, ONNX, a labelled random-init demo) and the
superpixel pooling of their feature maps. The maths is written up in docs/FEATURES.md."""

from superflow.pipeline.teachers.base import IMAGENET_MEAN, IMAGENET_STD, Teacher, TorchTeacher, imagenet_preprocess
from superflow.pipeline.teachers.catalog import TEACHERS, TeacherConfig, build_teacher
from superflow.pipeline.teachers.checkpoints import load_teacher_weights, read_checkpoint
from superflow.pipeline.teachers.demo import DEMO_TEACHER_NAME, DemoCNN
from superflow.pipeline.teachers.extract import sample_pooled_features
from superflow.pipeline.teachers.onnx_teacher import OnnxTeacher, export_onnx
from superflow.pipeline.teachers.pooling import (
    PooledFeatures,
    bilinear_axis_weights,
    pooled_features,
    pooled_features_views,
    superpixel_weights,
)
from superflow.pipeline.teachers.resnet import ResNet, ResNetConfig
from superflow.pipeline.teachers.vit import VIT_CONFIGS, DinoVisionTransformer, VitConfig

__all__ = [
    "DEMO_TEACHER_NAME",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "TEACHERS",
    "VIT_CONFIGS",
    "DemoCNN",
    "DinoVisionTransformer",
    "OnnxTeacher",
    "PooledFeatures",
    "ResNet",
    "ResNetConfig",
    "Teacher",
    "TeacherConfig",
    "TorchTeacher",
    "VitConfig",
    "bilinear_axis_weights",
    "build_teacher",
    "export_onnx",
    "imagenet_preprocess",
    "load_teacher_weights",
    "pooled_features",
    "pooled_features_views",
    "read_checkpoint",
    "sample_pooled_features",
    "superpixel_weights",
]
