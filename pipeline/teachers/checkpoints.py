"""Loading released teacher checkpoints into our own module definitions, with strict key matching.

Released files come in a few wrappers: a bare state dict (DINOv2 `dinov2_vits14_pretrain.pth`,
torchvision `resnet50-*.pth`), a dict holding it under `state_dict` / `model` / `teacher` (MoCo, DINO and
DINOv2 training checkpoints), and keys carrying the prefix of the network they were trained inside
(`module.encoder_q.` for MoCo v1/v2, `backbone.` for DINOv2 training checkpoints, `module.` for any
DataParallel model). We unwrap, select the backbone's keys by the first known prefix they carry, drop the
heads the architecture declares unused (ResNet's `fc.`), and then demand that the keys and shapes match
the definition exactly: a near-miss checkpoint silently half-loaded would give plausible-looking garbage
features, which nothing downstream could detect.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Mapping
from pathlib import Path

import torch
from torch import nn

from superflow.pipeline.base.errors import CheckpointError

logger = logging.getLogger(__name__)

# Checked in this order; "teacher" first so a DINO-style {student, teacher} file yields the EMA teacher.
WRAPPER_KEYS: tuple[str, ...] = ("teacher", "model", "state_dict", "module")
# The backbone's keys inside a bigger training state; the most specific prefixes come first.
BACKBONE_PREFIXES: tuple[str, ...] = (
    "module.encoder_q.",
    "encoder_q.",
    "module.teacher.backbone.",
    "teacher.backbone.",
    "module.backbone.",
    "backbone.",
    "module.",
)
# Buffers torch fills in itself and inference never reads: files from before torch 0.4.1 (the original
# torchvision ResNet-50 weights) have no `num_batches_tracked`.
OPTIONAL_SUFFIXES: tuple[str, ...] = ("num_batches_tracked",)
_SHOWN = 5


def read_checkpoint(path: str | Path) -> dict[str, torch.Tensor]:
    """Read a checkpoint file and unwrap it down to a flat {key: tensor} dict (prefixes untouched)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"teacher checkpoint {path} does not exist; pass the path of the released weights")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many types for corrupt or pickled-object files
        raise CheckpointError(f"cannot read teacher checkpoint {path}: {load_failure(error)}; pass the "
                              "released weights file (a state dict)") from None
    return unwrap_state_dict(obj, source=str(path))


def unwrap_state_dict(obj: object, *, source: str) -> dict[str, torch.Tensor]:
    """Descend through the wrapper dicts in WRAPPER_KEYS until a dict of tensors remains."""
    while isinstance(obj, Mapping):
        inner = next((obj[key] for key in WRAPPER_KEYS if isinstance(obj.get(key), Mapping)), None)
        if inner is None:
            break
        obj = inner
    if not isinstance(obj, Mapping) or not obj:
        raise CheckpointError(f"{source}: no state dict found (top level is {type(obj).__name__})")
    non_tensors = [key for key, value in obj.items() if not isinstance(value, torch.Tensor)]
    if non_tensors:
        raise CheckpointError(
            f"{source}: the state dict holds non-tensor entries {non_tensors[:_SHOWN]}; "
            f"expected a state dict, optionally wrapped in one of {list(WRAPPER_KEYS)}"
        )
    return {str(key): value for key, value in obj.items()}


def select_backbone(
    state: Mapping[str, torch.Tensor],
    model_keys: set[str],
    *,
    drop_prefixes: tuple[str, ...] = (),
    source: str,
) -> dict[str, torch.Tensor]:
    """Keep the backbone's keys: strip the first BACKBONE_PREFIXES entry they carry, drop `drop_prefixes`.

    A prefix is only taken when the definition's own keys do not start with it, so a module whose
    parameters really are called `backbone.*` is left alone.
    """
    selected = dict(state)
    for prefix in BACKBONE_PREFIXES:
        if any(key.startswith(prefix) for key in selected) and not any(k.startswith(prefix) for k in model_keys):
            selected = {key[len(prefix) :]: value for key, value in selected.items() if key.startswith(prefix)}
            logger.info("%s: using the keys under prefix %r", source, prefix)
            break
    return {key: value for key, value in selected.items() if not key.startswith(drop_prefixes)}


def check_state_dict(state: Mapping[str, torch.Tensor], module: nn.Module, *, source: str) -> None:
    """Raise CheckpointError unless `state` has exactly the module's keys (up to OPTIONAL_SUFFIXES) and shapes."""
    expected = module.state_dict()
    missing = [key for key in expected if key not in state and not key.endswith(OPTIONAL_SUFFIXES)]
    unexpected = [key for key in state if key not in expected]
    mismatched = [
        f"{key}: file {tuple(state[key].shape)} vs model {tuple(expected[key].shape)}"
        for key in state
        if key in expected and tuple(state[key].shape) != tuple(expected[key].shape)
    ]
    if not (missing or unexpected or mismatched):
        check_finite(state, source=source)
        return
    parts = []
    if missing:
        parts.append(f"{len(missing)} missing keys (first: {missing[:_SHOWN]})")
    if unexpected:
        parts.append(f"{len(unexpected)} unexpected keys (first: {unexpected[:_SHOWN]})")
    if mismatched:
        parts.append(f"{len(mismatched)} shape mismatches (first: {mismatched[:_SHOWN]})")
    raise CheckpointError(
        f"{source} does not match the {type(module).__name__} definition: {'; '.join(parts)}. "
        "Check that the file is the released checkpoint of the architecture you asked for."
    )


def check_finite(state: Mapping[str, torch.Tensor], *, source: str) -> None:
    """CheckpointError naming the first tensor of `state` that holds NaN or infinite values."""
    for key, tensor in state.items():
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            bad = int((~torch.isfinite(tensor)).sum())
            raise CheckpointError(
                f"{source}: tensor {key!r} holds {bad} NaN or infinite values (of {tensor.numel()}): the file is "
                "damaged; copy the released checkpoint again (or convert it again)")


def load_failure(error: BaseException) -> str:
    """Why `torch.load(..., weights_only=True)` failed, in one line and without torch's advice to retry
    with weights_only=False (which would run code from the file): a released checkpoint never needs it."""
    text = str(error)
    if "Weights only load failed" in text:
        match = re.search(r"Unsupported global: GLOBAL (\S+)", text)
        found = f"a {match.group(1)} object" if match else "objects other than tensors and plain containers"
        return (f"it holds {found}, which a released checkpoint of weights does not; refused without running it "
                "(read with weights_only=True only)")
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return f"{type(error).__name__}: {lines[0] if lines else 'no message'}"


def load_teacher_weights(module: nn.Module, path: str | Path, *, drop_prefixes: tuple[str, ...] = ()) -> None:
    """Load a released checkpoint into `module` in place, strictly (see the module docstring).

    Args:
        module: the definition (its state-dict keys are the official layout).
        path: the checkpoint file.
        drop_prefixes: keys of heads the teacher does not use (after prefix stripping), e.g. ("fc.",).
    """
    source = str(path)
    raw = read_checkpoint(path)
    model_keys = set(module.state_dict())
    state = select_backbone(raw, model_keys, drop_prefixes=drop_prefixes, source=source)
    check_state_dict(state, module, source=source)
    floats = {k: v.float() if v.is_floating_point() else v for k, v in state.items()}
    module.load_state_dict(floats, strict=False)
    logger.info("loaded %d tensors from %s into %s", len(floats), source, type(module).__name__)
