"""Resumable checkpoints of a semi-supervised run: plain dicts through the pretraining checkpoint helpers.

``<run>/checkpoints/step-NNNNNNNNN.pt`` (atomic, the last ``semi.keep_last`` kept, never with non-finite
weights: `superflow.trainer.pretrain.checkpoint.save_checkpoint`), loadable with
``torch.load(path, weights_only=True)``:

==============  ==============================================================
key             value
==============  ==============================================================
format          ``"superflow.semi_checkpoint"``; ``format_version`` 1
step            optimizer steps done
student         the student `SegmentationModel` ``state_dict``
teacher         the teacher's (parameters and its own BatchNorm buffers)
optimizer       AdamW ``state_dict``; ``scheduler`` the OneCycleLR's
rng             `capture_rng` (the batches themselves are drawn from (seed, step), see `semi.train`)
config          the resolved `SemiConfig` as a plain dict
==============  ==============================================================
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from superflow.trainer.errors import CheckpointError

SEMI_CHECKPOINT_FORMAT = "superflow.semi_checkpoint"
SEMI_CHECKPOINT_VERSION = 1


def load_semi_checkpoint(path: Path) -> dict[str, Any]:
    """Read and check a semi checkpoint."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a truncated or foreign file
        raise CheckpointError(f"{path}: not a readable checkpoint ({exc}); delete it and resume from an older one") from exc
    found = state.get("format") if isinstance(state, dict) else type(state).__name__
    if found != SEMI_CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: format {found!r} is not {SEMI_CHECKPOINT_FORMAT!r}")
    if state.get("format_version") != SEMI_CHECKPOINT_VERSION:
        raise CheckpointError(f"{path}: semi checkpoint version {state.get('format_version')}, this code reads "
                              f"{SEMI_CHECKPOINT_VERSION}; start a new run")
    return state


def check_resumable(saved: dict[str, Any], current: dict[str, Any], path: Path) -> None:
    """The checkpoint's config must equal the current one except the ``run`` section (device, max_steps, ...)."""
    differing = sorted(k for k in set(saved) | set(current) if k != "run" and saved.get(k) != current.get(k))
    if differing:
        raise CheckpointError(f"{path}: written with other settings in {differing}; resume with the run's own "
                              "config (RUN/config.yaml) or start a new --out")
