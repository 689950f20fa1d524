"""Deterministic nuScenes-style tokens (32 hex characters) and atomic file writes."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any


def make_token(seed: int, *parts: object) -> str:
    """A 32-hex-digit token that depends only on the seed and the parts naming the record."""
    return hashlib.md5("/".join([f"superflow-synth-{seed}", *map(str, parts)]).encode()).hexdigest()


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write `data` to `path` through a temporary name, so readers never see a partial file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def write_json_atomic(path: Path, payload: Any) -> None:
    """Pretty-printed JSON (stable key order as given) written atomically."""
    write_bytes_atomic(path, (json.dumps(payload, indent=1) + "\n").encode())
