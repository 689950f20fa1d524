"""One row of the frame index (`index_tables.FRAMES`) as a frozen dataclass, and its columns for `write_table`.

Every writer of a frames.parquet (the shard writer, the scans writer, the synthetic writers) builds
`FrameRow`s and hands `frames_columns(rows)` to `write_table(path, FRAMES, ...)`, so a row cannot miss
or misname a column. The fields are FRAMES' columns, in order (a test keeps the two in step).
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from superflow.schemas.errors import SchemaError
from superflow.schemas.index_tables import FRAMES, QUARANTINED_PREFIX, STATUS_OK

_IDENTITY = tuple(float(v) for v in np.eye(4).ravel())
_INT_FIELDS = ("timestamp_us", "index_in_shard", "num_points", "num_dense_points", "num_superpixels")


@dataclass(frozen=True)
class FrameRow:
    """One keyframe of frames.parquet; see `FRAMES` for each column's meaning.

    `global_from_lidar` takes a (4, 4) or (16,) array or sequence (row-major) and is stored as a tuple of
    16 floats, so rows compare and hash by value. Integer fields accept numpy integers (not floats).
    """

    sample_token: str
    scene_token: str
    scene_name: str
    dataset: str
    timestamp_us: int
    shard: str
    index_in_shard: int
    prev_sample_token: str | None
    next_sample_token: str | None
    num_points: int
    num_dense_points: int
    num_superpixels: int
    global_from_lidar: tuple[float, ...] | np.ndarray
    superpixel_backend: str
    teacher: str
    status: str

    def __post_init__(self) -> None:
        pose = np.asarray(self.global_from_lidar, dtype=np.float64)
        if pose.size != 16:
            raise SchemaError(
                f"frame row {self.sample_token!r}: global_from_lidar needs 16 values (a 4x4 transform), "
                f"got shape {pose.shape}"
            )
        object.__setattr__(self, "global_from_lidar", tuple(float(v) for v in pose.ravel()))
        for name in _INT_FIELDS:
            try:
                object.__setattr__(self, name, operator.index(getattr(self, name)))
            except TypeError:
                raise SchemaError(
                    f"frame row {self.sample_token!r}: {name} must be an integer, got {getattr(self, name)!r}"
                ) from None
        if self.status != STATUS_OK and not self.status.startswith(QUARANTINED_PREFIX):
            raise SchemaError(
                f"frame row {self.sample_token!r}: status {self.status!r} is neither {STATUS_OK!r} nor "
                f"{QUARANTINED_PREFIX!r} + reason"
            )

    @classmethod
    def quarantined(
        cls,
        sample_token: str,
        reason: str,
        *,
        dataset: str,
        scene_name: str = "",
        scene_token: str = "",
        timestamp_us: int = 0,
        superpixel_backend: str = "",
        teacher: str = "",
    ) -> FrameRow:
        """The row of a keyframe left out of the shards: shard "", index -1, no counts, identity pose,
        status "quarantined:<reason>" with the reason's line breaks turned into spaces."""
        one_line = reason.replace("\r\n", " ").replace("\r", " ").replace("\n", " ")
        return cls(
            sample_token=sample_token, scene_token=scene_token, scene_name=scene_name, dataset=dataset,
            timestamp_us=timestamp_us, shard="", index_in_shard=-1, prev_sample_token=None,
            next_sample_token=None, num_points=0, num_dense_points=0, num_superpixels=0,
            global_from_lidar=_IDENTITY, superpixel_backend=superpixel_backend, teacher=teacher,
            status=QUARANTINED_PREFIX + one_line,
        )


def frames_columns(rows: Sequence[FrameRow]) -> dict[str, Any]:
    """The FRAMES columns of `rows`, ready for `write_table(path, FRAMES, columns)`.

    Columns are lists in FRAMES order, except global_from_lidar: an (n, 16) float64 array.
    """
    columns: dict[str, Any] = {f.name: [getattr(row, f.name) for row in rows] for f in fields(FrameRow)}
    columns["global_from_lidar"] = np.asarray(columns["global_from_lidar"], dtype=np.float64).reshape(len(rows), 16)
    return {c.name: columns[c.name] for c in FRAMES.columns}
