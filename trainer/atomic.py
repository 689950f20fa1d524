"""Atomic writes of the trainer's outputs: a reader never sees a partial checkpoint, model, exported
backbone or JSON document (evaluations, robustness scores, label splits).

Both writers publish through `superflow.schemas.atomic.atomic_path` (a hidden temporary sibling, then a
rename), the one atomic writer of the project; they only add how their format is written.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch

from superflow.schemas.atomic import atomic_path


def atomic_torch_save(obj: Any, path: str | os.PathLike[str]) -> Path:
    """Write `obj` with `torch.save` to a temporary sibling, fsync it, then rename it into place.

    Returns:
        The final path. On any error the temporary file is removed and the old file (if any) stays.
    """
    final = Path(path)
    with atomic_path(final) as tmp:
        with tmp.open("wb") as handle:
            torch.save(obj, handle)
            handle.flush()
            # A checkpoint is hours of compute: its bytes reach the disk before its name is published.
            os.fsync(handle.fileno())
    return final


def atomic_write_json(document: Any, path: str | os.PathLike[str]) -> Path:
    """Write `document` as indented JSON (one trailing newline) through a temporary sibling and a rename."""
    final = Path(path)
    with atomic_path(final) as tmp:
        tmp.write_text(json.dumps(document, indent=1) + "\n", encoding="utf-8")
    return final
