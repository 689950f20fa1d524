"""Copies of the tiny world with one table row or data file broken, for the bad-input tests.

`world_copy` copies the (read-only, session-wide) tiny world; `edit_table` rewrites one table of a copy
through a function of its rows. Tokens are looked up with `keyframe_rows`, which reads the tables
directly (not through our reader), so a test's expectation does not depend on the code it tests.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tests.conftest import TinyWorld

Rows = list[dict[str, Any]]


def world_copy(tiny_world: TinyWorld, dst: Path) -> TinyWorld:
    """A writable copy of `tiny_world` at `dst`."""
    shutil.copytree(tiny_world.dataroot, dst)
    return TinyWorld(dataroot=dst, version=tiny_world.version)


def table(world: TinyWorld, name: str) -> Rows:
    return json.loads((Path(world.dataroot) / world.version / f"{name}.json").read_text())


def edit_table(world: TinyWorld, name: str, edit: Callable[[Rows], Rows | None]) -> None:
    """Rewrite `<version>/<name>.json` with `edit(rows)` (which may also change `rows` in place)."""
    rows = table(world, name)
    result = edit(rows)
    path = Path(world.dataroot) / world.version / f"{name}.json"
    path.write_text(json.dumps(rows if result is None else result))


def row(rows: Rows, token: str) -> dict[str, Any]:
    return next(r for r in rows if r["token"] == token)


def keyframe_rows(world: TinyWorld, sample_token: str) -> dict[str, dict[str, Any]]:
    """The keyframe sample_data rows of a sample, by channel (read from the tables directly)."""
    channel_of_sensor = {r["token"]: r["channel"] for r in table(world, "sensor")}
    channel_of_cs = {r["token"]: channel_of_sensor[r["sensor_token"]] for r in table(world, "calibrated_sensor")}
    return {
        channel_of_cs[r["calibrated_sensor_token"]]: r
        for r in table(world, "sample_data")
        if r["sample_token"] == sample_token and r["is_key_frame"]
    }
