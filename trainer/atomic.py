"""Atomic writes of the trainer's outputs: a reader never sees a partial checkpoint, model, exported
backbone or JSON document (evaluations, robustness scores, label splits)."""

from __future__ import annotations

import json
import os
import tempfile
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
    final.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            torch.save(obj, handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; outputs are shared like any other file
        os.replace(tmp, final)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return final


def atomic_write_json(document: Any, path: str | os.PathLike[str]) -> Path:
    """Write `document` as indented JSON (one trailing newline) through a temporary sibling and a rename."""
    final = Path(path)
    with atomic_path(final) as tmp:
        tmp.write_text(json.dumps(document, indent=1) + "\n", encoding="utf-8")
    return final
