"""The sample index: which ok samples exist, in which shard and at which position, with their neighbours.

Built from `frames.parquet` alone (no shard is opened here; workers open them lazily), so the main
process knows the epoch size before any data is read.
"""

from __future__ import annotations

import logging
import os
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa

from superflow.schemas import FRAMES, STATUS_OK, ArtifactNotFoundError, read_table
from superflow.trainer.errors import TrainerError

logger = logging.getLogger(__name__)

RUN_HINT = "build it with `superflow-pipeline run --dataroot <dataset root> --out {root}`"
WRITE_HINT = "re-run `superflow-pipeline run --dataroot <dataset root> --out {root} --stage write --force`"
_COLUMNS = (
    "sample_token", "shard", "index_in_shard", "prev_sample_token", "next_sample_token",
    "superpixel_backend", "teacher", "status", "num_superpixels",
)


@dataclass(frozen=True)
class SampleRef:
    """Where one ok sample lives.

    Attributes:
        token: sample token.
        global_index: row of the sample among all ok samples (shard path, then index_in_shard order);
            seeds its augmentation, so augmentations do not depend on how samples are split.
        index_in_shard: position in the shard.
        prev_index / next_index: index_in_shard of the t - dt / t + dt neighbour in the same shard, or
            -1 when there is none (scene end): the sample then stands in for it.
    """

    token: str
    global_index: int
    index_in_shard: int
    prev_index: int
    next_index: int


@dataclass(frozen=True)
class DataIndex:
    """All ok samples of an output folder, grouped by shard.

    Attributes:
        root: the pipeline's output folder.
        shards: shard paths relative to `root`, sorted.
        samples: per shard (same order as `shards`), its ok samples in index_in_shard order.
        superpixel_backend / teacher: shared by every sample.
        num_quarantined: frames left out of the shards by the pipeline.
        superpixels_per_sample: M when every ok sample has the same number of superpixels, else None.
    """

    root: Path
    shards: tuple[str, ...]
    samples: tuple[tuple[SampleRef, ...], ...]
    superpixel_backend: str
    teacher: str
    num_quarantined: int
    superpixels_per_sample: int | None

    @property
    def num_samples(self) -> int:
        return sum(len(s) for s in self.samples)

    @property
    def shard_sizes(self) -> tuple[int, ...]:
        return tuple(len(s) for s in self.samples)

    def shard_path(self, shard: int) -> Path:
        return self.root / self.shards[shard]


def load_index(data_dir: str | os.PathLike[str]) -> DataIndex:
    """Read `frames.parquet` of `data_dir` and index its ok samples.

    Raises ArtifactNotFoundError (no frames.parquet, or a shard it names is missing), SchemaVersionError
    (frames written by another schema version; passed through, it names the stage to re-run) and
    TrainerError (no ok sample, inconsistent rows, mixed teachers or superpixel backends).
    """
    root = Path(data_dir)
    path = root / FRAMES.path
    if not path.is_file():
        raise ArtifactNotFoundError(
            f"{path}: no frame index, so {root} holds no SuperFlow shards; " + RUN_HINT.format(root=root)
        )
    table = read_table(path, FRAMES, columns=_COLUMNS)
    rows = _ok_rows(table, path, root)
    backend = _single(rows, "superpixel_backend", path, root)
    teacher = _single(rows, "teacher", path, root)
    by_shard = _group_by_shard(rows, path, root)
    shards = tuple(sorted(by_shard))
    for rel in shards:
        if not (root / rel).is_dir():
            raise ArtifactNotFoundError(
                f"{root / rel}: shard listed in {path} is missing (interrupted or deleted write); "
                + WRITE_HINT.format(root=root)
            )
    samples = _resolve_neighbours(shards, by_shard, rows)
    counts = {int(r["num_superpixels"]) for r in rows}
    index = DataIndex(
        root=root,
        shards=shards,
        samples=samples,
        superpixel_backend=backend,
        teacher=teacher,
        num_quarantined=table.num_rows - len(rows),
        superpixels_per_sample=counts.pop() if len(counts) == 1 else None,
    )
    logger.info(
        "indexed %s: %d ok samples in %d shards (%d quarantined)",
        root, index.num_samples, len(shards), index.num_quarantined,
    )
    return index


def _ok_rows(table: pa.Table, path: Path, root: Path) -> list[dict[str, Any]]:
    rows = [r for r in table.to_pylist() if r["status"] == STATUS_OK]
    if not rows:
        reasons = sorted({r["status"] for r in table.to_pylist()})[:3]
        detail = f"all {table.num_rows} frames are quarantined ({', '.join(reasons)})" if table.num_rows \
            else "it holds no frame"
        raise TrainerError(
            f"{path}: no usable sample to train on: {detail}; fix the cause (see manifest.parquet) and "
            + RUN_HINT.format(root=root).replace("build it with", "re-run")
        )
    return rows


def _single(rows: list[dict[str, Any]], column: str, path: Path, root: Path) -> str:
    values = sorted({str(r[column]) for r in rows})
    if len(values) != 1:
        raise TrainerError(
            f"{path}: ok samples mix several values of {column} ({values}); a run trains on one; "
            f"rebuild the output folder with one setting ({WRITE_HINT.format(root=root)})"
        )
    return values[0]


def _group_by_shard(
    rows: list[dict[str, Any]], path: Path, root: Path
) -> dict[str, list[dict[str, Any]]]:
    by_shard: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        if not row["shard"] or row["index_in_shard"] < 0:
            raise TrainerError(
                f"{path}: ok sample {row['sample_token']} has no shard position "
                f"(shard={row['shard']!r}, index_in_shard={row['index_in_shard']}); "
                + WRITE_HINT.format(root=root)
            )
        by_shard[row["shard"]].append(row)
    for rel, members in by_shard.items():
        members.sort(key=lambda r: r["index_in_shard"])
        positions = [r["index_in_shard"] for r in members]
        if len(set(positions)) != len(positions):
            raise TrainerError(
                f"{path}: several ok samples claim the same index_in_shard in {rel}; "
                + WRITE_HINT.format(root=root)
            )
    return by_shard


def _resolve_neighbours(
    shards: tuple[str, ...], by_shard: dict[str, list[dict[str, Any]]], rows: list[dict[str, Any]]
) -> tuple[tuple[SampleRef, ...], ...]:
    where = {r["sample_token"]: (r["shard"], int(r["index_in_shard"])) for r in rows}
    unresolved = 0

    def neighbour(token: str | None, shard: str) -> int:
        nonlocal unresolved
        if token is None:
            return -1
        found = where.get(token)
        if found is None or found[0] != shard:
            unresolved += 1  # quarantined or in another shard: the sample stands in, as at a scene end
            return -1
        return found[1]

    out: list[tuple[SampleRef, ...]] = []
    global_index = 0
    for rel in shards:
        refs = []
        for row in by_shard[rel]:
            refs.append(SampleRef(
                token=row["sample_token"],
                global_index=global_index,
                index_in_shard=int(row["index_in_shard"]),
                prev_index=neighbour(row["prev_sample_token"], rel),
                next_index=neighbour(row["next_sample_token"], rel),
            ))
            global_index += 1
        out.append(tuple(refs))
    if unresolved:
        logger.warning(
            "%d temporal neighbour(s) are not ok samples of the same shard; those samples stand in for them",
            unresolved,
        )
    return tuple(out)
