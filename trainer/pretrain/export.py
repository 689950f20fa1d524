"""The exported backbone: what downstream commands (linear probing, fine-tuning) load.

File ``<run>/backbone.pt`` (or any path given to `export_backbone`): one `torch.save`d plain dict,
readable with ``torch.load(path, weights_only=True)``:

================  ===============================================================================
key               value
================  ===============================================================================
format            ``"superflow.backbone"``
format_version    1
backbone          name, e.g. ``"minkunet34"`` (a key of `superflow.trainer.models.BACKBONES`)
architecture      ``{"block", "layers", "planes", "init_dim"}``: the exact MinkUNet layout (differs
                  from the named one only when pretrained with ``model.width_scale != 1``)
in_channels       per-point input feature columns (2)
input_features    ``{"columns": ["intensity", "time_lag_s"], "intensity_scale": s}``: column 0 is
                  the stored reflectance times s, column 1 the time lag in seconds (0 for keyframes)
out_channels      backbone output width (96 for MinkUNet-18/34), no projection head
voxel             ``{"kind": "cubic" | "cylindrical", "size": [a, b, c]}`` (`VoxelSpec` fields)
state_dict        backbone weights only (no heads, no optimizer)
pretrain          ``{"config": resolved PretrainConfig dict, "steps": int, "teacher": name,
                  "superpixel_backend": name}``
================  ===============================================================================

A teacher named ``demo-random-init`` means the backbone was pretrained against random features:
a smoke test, not a result. `load_backbone` refuses any other format or version.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from superflow.trainer.atomic import atomic_torch_save
from superflow.trainer.errors import CheckpointError
from superflow.trainer.models.minkunet import MinkUNet, MinkUNetConfig
from superflow.trainer.pretrain.checkpoint import load_checkpoint, load_failure
from superflow.trainer.sparse.voxelize import VoxelSpec

logger = logging.getLogger(__name__)

BACKBONE_FORMAT = "superflow.backbone"
BACKBONE_VERSION = 1
INPUT_COLUMNS = ("intensity", "time_lag_s")


@dataclass(frozen=True)
class BackboneInfo:
    """Everything of an exported backbone besides its weights.

    Attributes:
        backbone: the backbone name.
        architecture: the MinkUNet layout it was built with.
        in_channels, out_channels: input and output widths.
        voxel: the voxel grid the backbone was trained on (use the same downstream).
        input_features: see the module docstring.
        pretrain: the pretraining record (config, steps, teacher, superpixel_backend).
    """

    backbone: str
    architecture: MinkUNetConfig
    in_channels: int
    out_channels: int
    voxel: VoxelSpec
    input_features: dict[str, Any]
    pretrain: dict[str, Any]


def backbone_record(checkpoint: dict[str, Any]) -> dict[str, Any]:
    """The exported-backbone dict built from a pretraining checkpoint dict."""
    config = checkpoint["config"]
    return {
        "format": BACKBONE_FORMAT,
        "format_version": BACKBONE_VERSION,
        "backbone": checkpoint["backbone"],
        "architecture": checkpoint["architecture"],
        "in_channels": checkpoint["in_channels"],
        "input_features": {"columns": list(INPUT_COLUMNS), "intensity_scale": config["data"]["intensity_scale"]},
        "out_channels": checkpoint["out_channels"],
        "voxel": checkpoint["voxel"],
        "state_dict": checkpoint["model"],
        "pretrain": {
            "config": config,
            "steps": checkpoint["step"],
            "teacher": checkpoint["data"]["teacher"],
            "superpixel_backend": checkpoint["data"]["superpixel_backend"],
        },
    }


def save_backbone(record: dict[str, Any], out_path: str | os.PathLike[str]) -> Path:
    """Write an exported-backbone dict atomically (temporary file, then rename)."""
    path = atomic_torch_save(record, out_path)
    logger.info("exported backbone %s (%s, %d steps)", path, record["backbone"], record["pretrain"]["steps"])
    return path


def export_backbone(checkpoint_path: str | os.PathLike[str], out_path: str | os.PathLike[str]) -> Path:
    """Export the backbone of a pretraining checkpoint to ``out_path``; returns the path."""
    return save_backbone(backbone_record(load_checkpoint(Path(checkpoint_path))), out_path)


def load_backbone(
    path: str | os.PathLike[str], *, map_location: str | torch.device = "cpu"
) -> tuple[MinkUNet, BackboneInfo]:
    """The pretrained backbone (weights loaded, train mode) and its `BackboneInfo`."""
    path = Path(path)
    try:
        record = torch.load(path, map_location=map_location, weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(
            f"{path}: no exported backbone; run `superflow-train pretrain` (it writes <run>/backbone.pt)"
        ) from None
    except Exception as exc:
        raise CheckpointError(f"{path}: not a readable backbone file ({load_failure(exc)})") from None
    found = record.get("format") if isinstance(record, dict) else type(record).__name__
    if found != BACKBONE_FORMAT:
        hint = ""
        if found == "superflow.pretrain_checkpoint":
            hint = " (a pretraining checkpoint: export it with export_backbone first)"
        raise CheckpointError(f"{path}: format {found!r} is not {BACKBONE_FORMAT!r}{hint}")
    if record.get("format_version") != BACKBONE_VERSION:
        raise CheckpointError(
            f"{path}: backbone format version {record.get('format_version')} but this code reads {BACKBONE_VERSION}; "
            "re-export it with the SuperFlow version that pretrained it"
        )
    arch = record["architecture"]
    architecture = MinkUNetConfig(arch["block"], tuple(arch["layers"]), tuple(arch["planes"]), int(arch["init_dim"]))
    model = MinkUNet(architecture, int(record["in_channels"]))
    try:
        model.load_state_dict(record["state_dict"])
    except RuntimeError as exc:
        raise CheckpointError(f"{path}: the weights do not fit the recorded architecture: {exc}") from exc
    voxel = VoxelSpec(record["voxel"]["kind"], tuple(float(v) for v in record["voxel"]["size"]))
    info = BackboneInfo(
        backbone=record["backbone"],
        architecture=architecture,
        in_channels=int(record["in_channels"]),
        out_channels=int(record["out_channels"]),
        voxel=voxel,
        input_features=record["input_features"],
        pretrain=record["pretrain"],
    )
    return model.to(map_location), info
