"""What one keyframe's record is made of: the table rows it reads and the data files it names.

This is the input side of a work unit's fingerprint (`superflow.pipeline.run.dataset_inputs`): a repaired table
row or data file changes it, so a plain re-run redoes exactly the units that read it. Unlike the
reader, it never raises for a bad or missing row: it records what is there (a missing row as None),
so the fingerprint of a broken record is defined too, and changes when the record is repaired.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from superflow.pipeline.datasets.files import file_stat
from superflow.pipeline.datasets.nuscenes.io import resolve_in_dataroot
from superflow.pipeline.datasets.nuscenes.tables import NuScenesTables, Record
from superflow.pipeline.base.errors import PathOutsideDatarootError


@dataclass(frozen=True)
class SampleInputs:
    """The rows (as "table/token" -> row, None where missing) and files of one keyframe's record."""

    rows: dict[str, Any]
    files: tuple[Path, ...]

    def stats(self, dataroot: Path) -> list[tuple[str, int | None, int | None]]:
        """(path relative to `dataroot`, size, mtime_ns) of every file; (path, None, None) where absent.

        Relative paths: moving the whole dataroot (mtimes kept) invalidates nothing.
        """
        return [file_stat(path, dataroot) for path in self.files]


def sample_inputs(tables: NuScenesTables, dataroot: Path, sample_token: str, *, n_sweeps: int,
                  lidar_channel: str) -> SampleInputs:
    """Every row and file the reader's `keyframe(sample_token)` reads (and the lidarseg labels it names)."""
    rows: dict[str, Any] = {}
    files: list[Path] = []

    def get(table: str, token: Any) -> Record | None:
        found = getattr(tables, table).get(token) if isinstance(token, str) else None
        rows[f"{table}/{token}"] = found
        return found

    sample = get("sample", sample_token)
    if sample is not None:
        get("scene", sample.get("scene_token"))
        for side in ("prev", "next"):
            if sample.get(side):
                get("sample", sample[side])
    key_data = tables.key_data.get(sample_token, {})
    rows["key_data"] = dict(key_data)
    rows["key_data_errors"] = tables.key_data_errors.get(sample_token)
    for channel, sd_token in sorted(key_data.items()):
        for sd in _sample_data_chain(tables, sd_token, n_sweeps if channel == lidar_channel else 0, get):
            _sensor_rows(tables, sd, get, rows)
            files.extend(_file(dataroot, "sample_data", sd))
        if channel == lidar_channel:
            seg = tables.lidarseg_by_sd.get(sd_token)
            rows[f"lidarseg/{sd_token}"] = seg
            if seg is not None:
                files.extend(_file(dataroot, "lidarseg", seg))
    return SampleInputs(rows=rows, files=tuple(files))


def _sample_data_chain(tables: NuScenesTables, sd_token: str, n_prev: int, get: Any) -> Iterator[Record]:
    """The sample_data row and up to `n_prev` rows before it along `prev` (as the reader's sweeps)."""
    sd = get("sample_data", sd_token)
    taken = 0
    while sd is not None:
        yield sd
        if taken >= n_prev or not sd.get("prev"):
            return
        taken += 1
        sd = get("sample_data", sd["prev"])


def _sensor_rows(tables: NuScenesTables, sd: Record, get: Any, rows: dict[str, Any]) -> None:
    get("ego_pose", sd.get("ego_pose_token"))
    cs_token = sd.get("calibrated_sensor_token")
    get("calibrated_sensor", cs_token)
    rows[f"sensor_of/{cs_token}"] = (tables.channel_of.get(cs_token), tables.modality_of.get(cs_token))


def _file(dataroot: Path, table: str, row: Record) -> list[Path]:
    try:
        return [resolve_in_dataroot(dataroot, row.get("filename"), table=table, token=str(row.get("token")))]
    except PathOutsideDatarootError:
        return []  # the row itself is part of the fingerprint; a path outside the dataroot is never read
