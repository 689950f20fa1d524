"""``<run>/model.pt``: the trained segmentation network, as one plain dict.

Readable with ``torch.load(path, weights_only=True)``:

================  ===============================================================================
key               value
================  ===============================================================================
format            ``"superflow.segmentation"``
format_version    1
mode              ``"linear_probe"`` or ``"finetune"``
backbone          backbone name; ``architecture`` ``{"block", "layers", "planes", "init_dim"}``
in_channels       input columns (2: scaled intensity, time lag); ``input_features`` as in backbone.pt
voxel             ``{"kind", "size"}``
class_names       names of label ids 1..C; the head's column j is class j + 1
head_norm         whether the head starts with an affine-free BatchNorm
state_dict        ``{"backbone": ..., "head": ...}``
config            the resolved `DownstreamConfig` as a plain dict
init              ``{"kind": "random" | "pretrained", "path", "backbone", "teacher",
                  "superpixel_backend", "pretrain_steps"}``
data              ``{"root", "dataset", "val_scenes", "fraction", "portion", "portion_rule",
                  "split_file", "num_train_scans", "num_val_scans"}`` (portion, portion_rule since
                  the stride portions; older files lack them)
steps, losses     optimizer steps done; the last logged window's mean losses
================  ===============================================================================
"""

from __future__ import annotations

import dataclasses
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from superflow.trainer.atomic import atomic_torch_save
from superflow.trainer.data.arrays import NUM_POINT_FEATURES
from superflow.trainer.downstream.model import InitRecord, SegmentationModel
from superflow.trainer.errors import CheckpointError
from superflow.trainer.models.minkunet import MinkUNet, MinkUNetConfig
from superflow.trainer.pretrain.checkpoint import load_failure
from superflow.trainer.pretrain.export import INPUT_COLUMNS
from superflow.trainer.sparse.voxelize import VoxelSpec

logger = logging.getLogger(__name__)

SEGMENTATION_FORMAT = "superflow.segmentation"
SEGMENTATION_VERSION = 1
MODEL_FILE = "model.pt"


@dataclass(frozen=True)
class SegmentationInfo:
    """Everything of ``model.pt`` besides the weights (see the module docstring)."""

    mode: str
    backbone: str
    class_names: tuple[str, ...]
    init: InitRecord
    config: dict[str, Any]
    data: dict[str, Any]
    steps: int
    losses: dict[str, float]


def segmentation_record(
    model: SegmentationModel,
    *,
    mode: str,
    init: InitRecord,
    class_names: tuple[str, ...],
    config: dict[str, Any],
    data: dict[str, Any],
    steps: int,
    losses: dict[str, float],
) -> dict[str, Any]:
    """The ``model.pt`` dict of a trained model."""
    arch = model.backbone.config
    return {
        "format": SEGMENTATION_FORMAT,
        "format_version": SEGMENTATION_VERSION,
        "mode": mode,
        "backbone": init.backbone,
        "architecture": {"block": arch.block, "layers": list(arch.layers), "planes": list(arch.planes), "init_dim": arch.init_dim},
        "in_channels": NUM_POINT_FEATURES,
        "input_features": {"columns": list(INPUT_COLUMNS), "intensity_scale": model.intensity_scale},
        "voxel": {"kind": model.voxel.kind, "size": list(model.voxel.size)},
        "class_names": list(class_names),
        "head_norm": model.head_norm,
        "state_dict": {"backbone": model.backbone.state_dict(), "head": model.head.state_dict()},
        "config": config,
        "init": dataclasses.asdict(init),
        "data": data,
        "steps": steps,
        "losses": dict(losses),
    }


def save_segmentation(record: dict[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write a ``model.pt`` dict atomically (temporary file, then rename)."""
    final = atomic_torch_save(record, path)
    logger.info("saved %s model %s (%d steps)", record["mode"], final, record["steps"])
    return final


def load_segmentation(path: str | os.PathLike[str], *, map_location: str | torch.device = "cpu") -> tuple[SegmentationModel, SegmentationInfo]:
    """The trained model (eval mode, on ``map_location``) and its `SegmentationInfo`; a run folder works too."""
    final = Path(path)
    if final.is_dir():
        final = final / MODEL_FILE
    try:
        record = torch.load(final, map_location=map_location, weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(f"{final}: no trained model; run `superflow-train linear-probe` or `finetune` first") from None
    except Exception as exc:
        raise CheckpointError(f"{final}: not a readable model file ({load_failure(exc)})") from None
    found = record.get("format") if isinstance(record, dict) else type(record).__name__
    if found != SEGMENTATION_FORMAT:
        hint = " (a pretrained backbone: pass it as --init to linear-probe or finetune)" if found == "superflow.backbone" else ""
        raise CheckpointError(f"{final}: format {found!r} is not {SEGMENTATION_FORMAT!r}{hint}")
    if record.get("format_version") != SEGMENTATION_VERSION:
        raise CheckpointError(f"{final}: model format version {record.get('format_version')}, this code reads {SEGMENTATION_VERSION}")
    arch = record["architecture"]
    backbone = MinkUNet(MinkUNetConfig(arch["block"], tuple(arch["layers"]), tuple(arch["planes"]), int(arch["init_dim"])),
                        int(record["in_channels"]))
    voxel = VoxelSpec(record["voxel"]["kind"], tuple(float(v) for v in record["voxel"]["size"]))
    model = SegmentationModel(backbone, len(record["class_names"]), voxel=voxel,
                              intensity_scale=float(record["input_features"]["intensity_scale"]),
                              frozen=record["mode"] == "linear_probe", head_norm=bool(record["head_norm"]))
    try:
        model.backbone.load_state_dict(record["state_dict"]["backbone"])
        model.head.load_state_dict(record["state_dict"]["head"])
    except RuntimeError as exc:
        raise CheckpointError(f"{final}: the weights do not fit the recorded architecture: {exc}") from exc
    info = SegmentationInfo(
        mode=str(record["mode"]), backbone=str(record["backbone"]), class_names=tuple(record["class_names"]),
        init=InitRecord(**record["init"]), config=record["config"], data=record["data"],
        steps=int(record["steps"]), losses={k: float(v) for k, v in record["losses"].items()},
    )
    return model.to(map_location).eval(), info
