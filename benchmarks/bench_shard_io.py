"""Benchmark: writing and reading one training shard, zarr's own machinery against `schemas.zarr_files`.

Write: the same arrays and attributes written as a whole group, alternately by zarr (`create_array` and
`array[...] = data` per array with the layout's settings: what `write_group` ran before) and by
`schemas.groups`' writer (the same bytes, `tests/schemas/test_zarr_files.py`). Read: the trainer's
reads, one span of three neighbouring samples of every array it loads, through zarr's arrays and
through `schemas.row_source`. CPU time of this process (zarr's event-loop thread included), medians of
`--repeats` alternating passes, one thread.

The shard: `--shard PATH` (a written shard-NNNNN.zarr, e.g. from `make demo` or bench_pipeline's photo
world), else a random one of `--samples` samples made from the SHARD declaration
(`superflow.synth.random_shards`, `--points` points a sample).

Usage:
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_shard_io.py [--shard data/demo/shards/shards/shard-00000.zarr]
        [--samples 40 --points 30000] [--repeats 7]
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import shutil  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import zarr  # noqa: E402
import zarr.codecs  # noqa: E402

from superflow.schemas import SHARD, open_group, read_rows, row_source, write_group  # noqa: E402
from superflow.schemas.groups import ZSTD_LEVEL, _write_tree, chunk_layout  # noqa: E402
from superflow.synth.random_shards import random_group_data  # noqa: E402

READ_KEYS = ("points/xyz", "points/intensity", "points/superpoint", "points/label", "dense/xyz", "dense/intensity",
             "dense/time_lag_s", "dense/superpoint", "features/pooled", "superpixels/pixel_count",
             "superpixels/point_count", "superpixels/class_id")


def shard_arrays(args: argparse.Namespace, scratch: Path) -> tuple[dict[str, np.ndarray], dict[str, Any], Path]:
    """(arrays, attributes with the schema's own, path of a written copy)."""
    if args.shard is None:
        arrays, attrs = random_group_data(SHARD, np.random.default_rng(0), samples=args.samples,
                                          fixed_dims={"E": 64}, max_rows=args.points)
        path = write_group(scratch / "shard.zarr", SHARD, arrays, attrs)
    else:
        path = args.shard
    group = zarr.open_group(path, mode="r")
    arrays = {k: np.asarray(v[...]) for k, v in group.members(max_depth=None) if isinstance(v, zarr.Array)}
    return arrays, group.attrs.asdict(), Path(path)


def zarr_write(root: Path, arrays: dict[str, np.ndarray], attrs: dict[str, Any]) -> None:
    """The group as zarr writes it with the layout's settings (what write_group did before)."""
    top = zarr.open_group(root, mode="w", zarr_format=3, attributes=attrs)
    for sub in SHARD.subgroups:
        group = top.create_group(sub.name, attributes={"description": sub.description})
        for arr in sub.arrays:
            data = arrays[f"{sub.name}/{arr.name}"]
            chunks, shards = chunk_layout(data.shape, data.itemsize)
            target = group.create_array(
                arr.name, shape=data.shape, dtype=data.dtype, chunks=chunks, shards=shards,
                compressors=(zarr.codecs.ZstdCodec(level=ZSTD_LEVEL), zarr.codecs.Crc32cCodec()),
                config={"write_empty_chunks": True},
                dimension_names=tuple(d if isinstance(d, str) else None for d in arr.shape),
                attributes={"description": arr.description, "unit": arr.unit, "frame": arr.frame, "offsets": arr.offsets},
            )
            if data.size:
                target[...] = data


def spans(path: Path, samples: int) -> list[tuple[str, slice]]:
    """The rows of every read key for the triplets (i - 1, i, i + 1) of every sample with both neighbours."""
    group = open_group(path, SHARD)
    split_by = {key: arr.offsets for key, arr in SHARD.arrays()}
    offsets = {name: np.asarray(group[name][...]) for name in {split_by[k] for k in READ_KEYS}}
    return [(key, slice(int(offsets[split_by[key]][i - 1]), int(offsets[split_by[key]][i + 2])))
            for i in range(1, samples - 1) for key in READ_KEYS]


def time_cpu(passes: dict[str, list[float]], name: str, run: Callable[[], None]) -> None:
    start = time.process_time()
    run()
    passes[name].append(time.process_time() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--shard", type=Path, default=None, help="a written shard (default: a random one)")
    parser.add_argument("--samples", type=int, default=40, help="samples of the random shard")
    parser.add_argument("--points", type=int, default=30000, help="rows a sample of the random shard")
    parser.add_argument("--repeats", type=int, default=7, help="alternating passes (medians)")
    args = parser.parse_args()
    scratch = Path(tempfile.mkdtemp(prefix="bench_shard_io_"))
    try:
        arrays, attrs, path = shard_arrays(args, scratch)
        samples = len(attrs["sample_tokens"])
        reads = spans(path, samples)
        group = open_group(path, SHARD)
        theirs = {key: group[key] for key in READ_KEYS}
        ours = {key: row_source(group, path, key) for key in READ_KEYS}
        passes: dict[str, list[float]] = {"zarr write": [], "ours write": [], "zarr read": [], "ours read": []}
        for i in range(args.repeats):
            time_cpu(passes, "zarr write", lambda: zarr_write(scratch / f"z{i}", arrays, attrs))
            time_cpu(passes, "ours write", lambda: _write_tree(scratch / f"o{i}", SHARD, arrays, attrs))
            time_cpu(passes, "zarr read", lambda: [read_rows(theirs[k], k, SHARD, str(path), r) for k, r in reads])
            time_cpu(passes, "ours read", lambda: [read_rows(ours[k], k, SHARD, str(path), r) for k, r in reads])
            shutil.rmtree(scratch / f"z{i}")
            shutil.rmtree(scratch / f"o{i}")
        raw = sum(a.nbytes for a in arrays.values()) / 2**20
        print(f"shard {path}: {samples} samples, {len(arrays)} arrays, {raw:.1f} MiB raw; "
              f"{args.repeats} alternating passes, CPU time, one thread")
        for kind, per in (("write", samples), ("read", max(1, samples - 2))):
            a, b = statistics.median(passes[f"zarr {kind}"]), statistics.median(passes[f"ours {kind}"])
            unit = "a sample" if kind == "write" else "a triplet"
            print(f"  {kind:5s} zarr {1000 * a:8.1f} ms ({1000 * a / per:6.2f} ms {unit})   "
                  f"zarr_files {1000 * b:8.1f} ms ({1000 * b / per:6.2f} ms {unit})   {a / b:5.2f}x")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
