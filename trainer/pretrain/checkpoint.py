"""Pretraining checkpoints: plain dicts written atomically, the last K kept.

Layout: ``<run>/checkpoints/step-000001000.pt``. Each file is one `torch.save`d dict that loads with
``torch.load(path, weights_only=True)`` (tensors, numbers, strings, lists and dicts only):

=================  =============================================================================
key                value
=================  =============================================================================
format             ``"superflow.pretrain_checkpoint"``
format_version     1
step               optimizer steps done
epoch              epoch to continue in
step_in_epoch      batches of that epoch already consumed (0 at an epoch start)
model              backbone ``state_dict``
heads              ``{"point": state_dict, "image": state_dict}``
optimizer          AdamW ``state_dict``
scheduler          OneCycleLR ``state_dict``
scaler             GradScaler ``state_dict`` (fp16 AMP) or None
rng                one entry per rank: ``{"torch", "numpy", "python", "cuda"}`` states
window             one entry per rank: the open metrics window ``{"sums": {term: float}, "steps"}``
                   (`metrics_log.WindowMeter`; absent in older checkpoints: an empty window)
config             the resolved `PretrainConfig` as a plain dict
schema_version     version of the shards trained on (``superflow.shard``)
backbone           backbone name, e.g. ``"minkunet34"``
architecture       ``{"block", "layers", "planes", "init_dim"}`` of the MinkUNet
in_channels        per-point input features
out_channels       backbone output width
voxel              ``{"kind", "size"}``
data               ``{"teacher", "superpixel_backend", "feature_dim", "num_samples"}``
=================  =============================================================================

A checkpoint is never written with non-finite weights (`save_checkpoint` checks).
"""

from __future__ import annotations

import logging
import random
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from superflow.trainer.atomic import atomic_torch_save
from superflow.trainer.errors import CheckpointError, NonFiniteLossError

logger = logging.getLogger(__name__)

CHECKPOINT_FORMAT = "superflow.pretrain_checkpoint"
CHECKPOINT_VERSION = 1
CHECKPOINT_DIR = "checkpoints"
_NAME = re.compile(r"^step-(\d{9})\.pt$")


def checkpoint_path(run_dir: Path, step: int) -> Path:
    """Where the checkpoint of ``step`` lives."""
    return run_dir / CHECKPOINT_DIR / f"step-{step:09d}.pt"


def list_checkpoints(run_dir: Path) -> list[Path]:
    """The run's checkpoints, oldest first (temporary files of an interrupted write are ignored)."""
    folder = run_dir / CHECKPOINT_DIR
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if _NAME.match(p.name))


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The newest checkpoint of the run, or None."""
    found = list_checkpoints(run_dir)
    return found[-1] if found else None


def save_checkpoint(state: dict[str, Any], run_dir: Path, *, keep_last: int, modules: list[nn.Module]) -> Path:
    """Write ``state`` as ``step-<step>.pt`` atomically and delete all but the newest ``keep_last``.

    Args:
        state: the checkpoint dict (see the module docstring); ``state["step"]`` names the file.
        run_dir: the run folder.
        keep_last: checkpoints to keep.
        modules: modules whose parameters must be finite (checked first, so a NaN never reaches disk).
    Returns:
        The written path.
    """
    check_finite_parameters(modules, int(state["step"]))
    path = atomic_torch_save(state, checkpoint_path(run_dir, int(state["step"])))
    for old in list_checkpoints(run_dir)[:-keep_last]:
        old.unlink(missing_ok=True)
    logger.info("checkpoint %s", path)
    return path


def check_finite_parameters(modules: list[nn.Module], step: int) -> None:
    """Raise NonFiniteLossError naming the first NaN/inf parameter (nothing is written then)."""
    for module in modules:
        for name, param in module.named_parameters():
            if not bool(torch.isfinite(param).all()):
                raise NonFiniteLossError(
                    f"parameter {name} is not finite at step {step}; no checkpoint written. "
                    "Resume from the last good checkpoint with a lower optim.lr or optim.grad_clip_norm."
                )


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Read and check a checkpoint written by `save_checkpoint`."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no such checkpoint; list the run's checkpoints/ folder") from None
    except Exception as exc:  # torch raises many types for a truncated or foreign file
        raise CheckpointError(
            f"{path}: not a readable checkpoint ({load_failure(exc)}); delete it and resume from an older one"
        ) from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a SuperFlow pretraining checkpoint (format {_format_of(state)!r})")
    if state.get("format_version") != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint format version {state.get('format_version')} but this code reads "
            f"{CHECKPOINT_VERSION}; resume it with the SuperFlow version that wrote it, or start a new run"
        )
    return state


def load_failure(exc: BaseException) -> str:
    """Why `torch.load(..., weights_only=True)` failed, in one line, without torch's advice.

    torch suggests retrying with ``weights_only=False`` or allow-listing the class; either would run
    code from the file. SuperFlow writes only plain containers, so a file holding anything else is
    refused and the advice is not passed on.
    """
    text = str(exc)
    if "Weights only load failed" in text:
        match = re.search(r"Unsupported global: GLOBAL (\S+)", text)
        found = f"a {match.group(1)} object" if match else "objects other than tensors and plain containers"
        return (f"it holds {found}, which a SuperFlow file never does; refused without running it (loaded with "
                "weights_only=True only): a file from elsewhere or a damaged one")
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return f"{type(exc).__name__}: {lines[0] if lines else 'no message'}"


def _format_of(state: Any) -> Any:
    return state.get("format") if isinstance(state, dict) else type(state).__name__


def capture_rng() -> dict[str, Any]:
    """This process's RNG states (torch, numpy, python, CUDA) as weights_only-loadable values."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    version, python_state, gauss = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {"kind": kind, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "cached_gaussian": float(cached)},
        "python": {"version": version, "state": list(python_state), "gauss": gauss},
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
    }


def restore_rng(state: dict[str, Any]) -> None:
    """Put back what `capture_rng` returned."""
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    keys = n["keys"].numpy().astype(np.uint32)
    np.random.set_state((n["kind"], keys, n["pos"], n["has_gauss"], n["cached_gaussian"]))
    p = state["python"]
    random.setstate((p["version"], tuple(p["state"]), p["gauss"]))
    if state["cuda"] and torch.cuda.is_available():
        if len(state["cuda"]) != torch.cuda.device_count():
            logger.warning("checkpoint has CUDA RNG states of %d devices, this machine %d; CUDA RNG not restored",
                           len(state["cuda"]), torch.cuda.device_count())
        else:
            torch.cuda.set_rng_state_all(state["cuda"])


def seed_everything(seed: int) -> None:
    """Seed python, numpy and torch (CUDA included)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
