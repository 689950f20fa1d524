"""Deterministic nuScenes-style tokens (32 hex characters) and atomic JSON writes."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from superflow.schemas.atomic import atomic_write_bytes


def make_token(seed: int, *parts: object) -> str:
    """A 32-hex-digit token that depends only on the seed and the parts naming the record."""
    return hashlib.md5("/".join([f"superflow-synth-{seed}", *map(str, parts)]).encode()).hexdigest()


def write_json_atomic(path: Path, payload: Any) -> None:
    """Pretty-printed JSON (stable key order as given) written atomically."""
    atomic_write_bytes(path, (json.dumps(payload, indent=1) + "\n").encode())
