"""SegFormer (transformers' `SegformerForSemanticSegmentation`) as image -> Cityscapes-19 logits.

Output: ``logits`` (B, 19, H/4, W/4), the decode head's class scores before any upsampling.
Random init builds the Cityscapes-19 head on SegFormer-B0's sizes (`SegformerConfig()` defaults), or
with `tiny` on hidden sizes of 16-32 for the tests.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import torch
from transformers import SegformerConfig, SegformerForSemanticSegmentation

from superflow.pipeline.vfm.labels import CITYSCAPES_CLASSES, cityscapes_classes
from superflow.pipeline.vfm.weights import WeightSource, load_pretrained

logger = logging.getLogger(__name__)

MODEL_TYPE = "segformer"
DEFAULT_INPUT_SIZE = (448, 800)  # (H, W): nuScenes' 16:9, both sides multiples of 32
# ImageNet, as SegformerImageProcessor; a folder's preprocessor_config.json wins.
MEAN = (0.485, 0.456, 0.406)
STD = (0.229, 0.224, 0.225)


@dataclass
class BuiltModel:
    """A model ready to export.

    Attributes:
        module: image -> logits, what is exported.
        vocabulary, classes: one name per output channel and its nuScenes-16 class (or "ignore").
        model_id: the folder, hub id, or a random-init configuration name.
        provenance: extra sidecar ``source`` entries (CLIPSeg: which tokenizer).
        library: the transformers model `module` wraps (for checks against its own forward).
    """

    module: torch.nn.Module
    vocabulary: tuple[str, ...]
    classes: tuple[str, ...]
    model_id: str
    provenance: dict[str, str]
    library: torch.nn.Module


class SegformerLogits(torch.nn.Module):
    """image (B, 3, H, W) normalised RGB -> logits (B, K, H/4, W/4)."""

    def __init__(self, model: SegformerForSemanticSegmentation) -> None:
        super().__init__()
        self.model = model

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.model(pixel_values=image).logits


def random_config(*, tiny: bool) -> SegformerConfig:
    """Cityscapes-19 labels on B0 sizes, or on a tiny encoder (hidden 16-32, one block per stage)."""
    labels = {i: name for i, name in enumerate(CITYSCAPES_CLASSES)}
    sizes = dict(hidden_sizes=[16, 16, 32, 32], depths=[1, 1, 1, 1], num_attention_heads=[1, 1, 2, 2],
                 decoder_hidden_size=32) if tiny else {}
    return SegformerConfig(num_labels=len(labels), id2label=labels, label2id={v: k for k, v in labels.items()},
                           **sizes)


def build_segformer(source: WeightSource, *, tiny: bool) -> BuiltModel:
    """The wrapped model with its vocabulary (from `config.id2label`) mapped to nuScenes-16.

    Raises:
        ExportError: weights missing or of another architecture, or labels that are not Cityscapes-19.
    """
    if source.kind == "random-init":
        torch.manual_seed(int(source.seed or 0))
        model = SegformerForSemanticSegmentation(random_config(tiny=tiny)).eval()
        model_id = f"segformer-{'tiny' if tiny else 'b0'}-cityscapes19"
    else:
        model = load_pretrained(SegformerForSemanticSegmentation, source, MODEL_TYPE)
        model_id = source.location
    id2label = model.config.id2label
    vocabulary = tuple(str(id2label[i]) for i in range(len(id2label)))
    classes = cityscapes_classes(vocabulary, source.location or model_id)
    return BuiltModel(SegformerLogits(model).eval(), vocabulary, classes, model_id, {}, model)
