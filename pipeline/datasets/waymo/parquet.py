"""Reading the rows of one frame (or one sensor) out of a Waymo v2 component file, with bounded memory.

A segment's component file holds every frame and sensor of the segment (a `camera_image` file holds all
of its JPEGs, a `lidar` file every range image), in row groups whose rows are not sorted by key (the
files from the bucket are not, waymo-open-dataset issue #841). So a file is read in two passes:

1. its **key index**, once per file and process: the key columns only (a few bytes a row), giving each
   (timestamp, sensor) the row group and row that hold it;
2. **the rows a task needs**: only the columns it asks for, only from the row groups that hold its rows,
   streamed in batches of at most `batch_rows` rows (`ParquetFile.iter_batches` over a buffered stream)
   and stopped as soon as the last wanted row is read. Memory per read is about one batch of the asked
   columns, whatever the size of the row group; the time is that of decoding the row group up to the
   wanted row (a file written sorted, in small row groups, makes that the row itself).

Types are read as the readers need them, whatever the file stores: key columns are cast to int64 (the
repository's own test files store `key.camera_name` as a string such as "FRONT", which is mapped back
to its number), and list columns are flattened to numpy by the caller (a `vehicle_pose` transform
stored as float32, as in the repository's test data, reads as float64 like the declared double).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from superflow.pipeline.base.errors import DataFileError
from superflow.pipeline.datasets.waymo.columns import CAMERA, CAMERA_NAMES, LASER, LASER_NAMES, SEGMENT, Component

logger = logging.getLogger(__name__)

BATCH_BYTES = 64 << 20  # target size of one streamed batch of the asked columns
IO_BUFFER = 1 << 20  # buffered-stream reads: a column chunk is never read whole
_NAMES_TO_IDS = {CAMERA: {v: k for k, v in CAMERA_NAMES.items()}, LASER: {v: k for k, v in LASER_NAMES.items()}}
Key = tuple[int, ...]


@dataclass(frozen=True)
class KeyIndex:
    """Where each key of a file lives: `keys` (R, K) int64 (the component's key columns but the segment,
    in file order), `row_group` (R,) and `row` (R,) the row group and the row within it."""

    names: tuple[str, ...]
    keys: np.ndarray
    row_group: np.ndarray
    row: np.ndarray

    def rows_of(self, key: Mapping[str, int]) -> np.ndarray:
        """Positions (into the file's rows) whose key columns equal `key` (a subset of the key columns)."""
        keep = np.ones(len(self.row), dtype=bool)
        for name, value in key.items():
            keep &= self.keys[:, self.names.index(name)] == int(value)
        return np.flatnonzero(keep)


def _int_keys(column: pa.ChunkedArray, name: str, path: Path) -> np.ndarray:
    """A key column as int64; string sensor names ("FRONT") mapped to their numbers."""
    if pa.types.is_string(column.type) or pa.types.is_large_string(column.type):
        table = _NAMES_TO_IDS.get(name, {})
        values = column.to_pylist()
        unknown = sorted({v for v in values if v not in table})
        if unknown:
            raise DataFileError(f"{path}: {name} holds {unknown[:5]}, which are no sensor names ({sorted(table)})")
        return np.array([table[v] for v in values], dtype=np.int64)
    if not pa.types.is_integer(column.type):
        raise DataFileError(f"{path}: key column {name} is {column.type}, expected an integer")
    return np.asarray(column.to_numpy(zero_copy_only=False), dtype=np.int64)


class ComponentFile:
    """One component file of one segment; the footer and key index are read on first use.

    Raises (from every method): DataFileError naming the component, the segment and the file when the file
    is missing, is not Parquet, or lacks a column.
    """

    def __init__(self, path: Path, component: Component, segment: str) -> None:
        self.path, self.component, self.segment = path, component, segment
        self._file: pq.ParquetFile | None = None
        self._index: KeyIndex | None = None

    def _open(self) -> pq.ParquetFile:
        if self._file is None:
            if not self.path.is_file():
                raise DataFileError(f"segment {self.segment} has no {self.component.tag} component: {self.path} is "
                                    f"missing; download the {self.component.tag} files of this segment")
            try:
                self._file = pq.ParquetFile(self.path, buffer_size=IO_BUFFER)
            except (pa.ArrowException, ValueError) as e:
                raise DataFileError(f"{self.path} ({self.component.tag} of segment {self.segment}) is not a readable "
                                    f"Parquet file ({e}); re-download it") from e
        return self._file

    def check_columns(self, columns: Iterable[str]) -> None:
        """DataFileError naming the first of `columns` the file lacks."""
        names = set(self._open().schema_arrow.names)
        missing = [c for c in columns if c not in names]
        if missing:
            raise DataFileError(f"{self.path} ({self.component.tag} of segment {self.segment}) has no column "
                                f"{missing[0]!r}; it is not a Waymo v2 {self.component.cls} file")

    def index(self) -> KeyIndex:
        """The key index (pass 1 of the module docstring)."""
        if self._index is None:
            names = tuple(k for k in self.component.keys if k != SEGMENT)
            self.check_columns(names)
            parquet = self._open()
            keys, groups, rows = [], [], []
            for group in range(parquet.num_row_groups):
                table = self._read(lambda g=group: parquet.read_row_group(g, columns=list(names)))
                keys.append(np.stack([_int_keys(table.column(n), n, self.path) for n in names], axis=1)
                            if names else np.zeros((table.num_rows, 0), np.int64))
                groups.append(np.full(table.num_rows, group, np.int64))
                rows.append(np.arange(table.num_rows, dtype=np.int64))
            self._index = KeyIndex(names, np.concatenate(keys) if keys else np.zeros((0, len(names)), np.int64),
                                   np.concatenate(groups) if groups else np.zeros(0, np.int64),
                                   np.concatenate(rows) if rows else np.zeros(0, np.int64))
        return self._index

    def read_rows(self, positions: Sequence[int], columns: Sequence[str]) -> pa.Table:
        """The asked columns of the rows at `positions` (file order of the key index), in that order (pass 2)."""
        self.check_columns(columns)
        index = self.index()
        wanted = np.asarray(positions, dtype=np.int64)
        parquet = self._open()
        parts: dict[int, pa.Table] = {}
        for group in np.unique(index.row_group[wanted]).tolist():
            local = index.row[wanted[index.row_group[wanted] == group]]
            parts[group] = self._read(lambda g=group, r=local: self._stream(parquet, g, r, list(columns)))
        pieces = []
        for position in wanted.tolist():
            group, row = int(index.row_group[position]), int(index.row[position])
            table = parts[group]
            pieces.append(table.slice(int(np.flatnonzero(table.column("__row").to_numpy() == row)[0]), 1))
        if not pieces:
            return pa.table({c: pa.array([], type=parquet.schema_arrow.field(c).type) for c in columns})
        return pa.concat_tables(pieces).drop_columns(["__row"])

    def read_all(self, columns: Sequence[str]) -> tuple[pa.Table, dict[str, np.ndarray]]:
        """The asked columns of every row, and the key columns (int64, sensor names mapped) in that order."""
        index = self.index()
        table = self.read_rows(np.arange(len(index.row)), columns)
        return table, {name: index.keys[:, i] for i, name in enumerate(index.names)}

    def read_key(self, key: Mapping[str, int], columns: Sequence[str], *, what: str) -> pa.Table:
        """The rows whose key columns equal `key`; DataFileError naming `what` when there is none."""
        positions = self.index().rows_of(key)
        if positions.size == 0:
            shown = ", ".join(f"{k.removeprefix('key.')}={v}" for k, v in key.items())
            raise DataFileError(f"{self.path} ({self.component.tag} of segment {self.segment}) has no row for "
                                f"{shown}: {what} is missing from the file")
        return self.read_rows(positions, columns)

    def _stream(self, parquet: pq.ParquetFile, group: int, rows: np.ndarray, columns: list[str]) -> pa.Table:
        """Rows `rows` of row group `group`, streamed in bounded batches, stopping after the last one."""
        meta = parquet.metadata.row_group(group)
        wanted_bytes = sum(meta.column(i).total_uncompressed_size for i in range(meta.num_columns)
                           if _leaf_of(meta.column(i).path_in_schema, columns))
        batch_rows = max(1, int(BATCH_BYTES * max(meta.num_rows, 1) // max(wanted_bytes, 1)))
        keep, start, last = set(rows.tolist()), 0, int(rows.max())
        out = []
        for batch in parquet.iter_batches(batch_size=batch_rows, row_groups=[group], columns=columns,
                                          use_threads=False):
            local = np.arange(start, start + batch.num_rows)
            hit = np.flatnonzero(np.isin(local, list(keep)))
            if hit.size:
                taken = pa.Table.from_batches([batch]).take(pa.array(hit))
                out.append(taken.append_column("__row", pa.array(local[hit], type=pa.int64())))
            start += batch.num_rows
            if start > last:
                break
        return pa.concat_tables(out)

    def _read(self, read: object) -> pa.Table:
        try:
            return read()  # type: ignore[operator]
        except (pa.ArrowException, ValueError) as e:
            raise DataFileError(f"{self.path} ({self.component.tag} of segment {self.segment}) cannot be decoded "
                                f"({type(e).__name__}: {e}); it is corrupt, re-download it") from e


def _leaf_of(path: str, columns: Iterable[str]) -> bool:
    """Whether a leaf column path (`name`, or `name.list.element` for a list) belongs to one of `columns`."""
    return any(path == c or path.startswith(c + ".list.") for c in columns)


def flat_values(column: pa.ChunkedArray | pa.Array, dtype: type, *, where: str) -> np.ndarray:
    """A list (or fixed-size list) cell's values as a flat numpy array of `dtype` (one-row columns)."""
    array = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    if not (pa.types.is_list(array.type) or pa.types.is_large_list(array.type)
            or pa.types.is_fixed_size_list(array.type)):
        raise DataFileError(f"{where}: expected a list column, found {array.type}")
    if array.null_count:
        raise DataFileError(f"{where}: the value is null")
    return np.asarray(array.flatten().to_numpy(zero_copy_only=False), dtype=dtype)
