"""Benchmark: what the per-chunk CRC-32C (shard schema v2) costs when writing and reading a shard.

Writes one random shard of the declared layout twice, with the v2 codecs (zstd + crc32c, empty chunks
stored) and with the v1 ones (zstd only), then times a full read of every array (what `validate`
does) and of random one-sample slices (what the trainer does). Prints median seconds over --repeats.

Usage:
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_chunk_checksum.py [--samples 40] [--points 30000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from unittest import mock

import numpy as np
import zarr.codecs

from superflow.schemas import CAMERA_CHANNELS, CLASS_NAMES, SHARD, groups, open_group, read_rows, write_group
from superflow.synth.random_shards import random_group_data


def _v1_write_array(group, arr, data):  # type: ignore[no-untyped-def]
    chunks, shards = groups.chunk_layout(data.shape, data.itemsize)
    target = group.create_array(arr.name, shape=data.shape, dtype=data.dtype, chunks=chunks, shards=shards,
                                compressors=zarr.codecs.ZstdCodec(level=groups.ZSTD_LEVEL))
    if data.size:
        target[...] = data


def _median(fn, repeats: int) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=40)
    parser.add_argument("--points", type=int, default=30000, help="at most this many rows per sample and sub-group")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    arrays, attrs = random_group_data(
        SHARD, rng, samples=args.samples, fixed_dims={"E": 384},
        attrs={"camera_channels": list(CAMERA_CHANNELS), "class_names": list(CLASS_NAMES)},
        max_rows=args.points,
    )
    nbytes = sum(a.nbytes for a in arrays.values())
    root = Path(tempfile.mkdtemp())
    print(f"shard: {args.samples} samples, {nbytes / 2**20:.0f} MiB uncompressed")
    for name in ("v2 zstd+crc32c", "v1 zstd"):
        path = root / f"{name.split()[0]}.zarr"
        if name.startswith("v1"):
            with mock.patch.object(groups, "_write_array", _v1_write_array):
                write = _median(lambda: write_group(path, SHARD, arrays, attrs), args.repeats)
            group = zarr.open_group(path, mode="r")
        else:
            write = _median(lambda: write_group(path, SHARD, arrays, attrs), args.repeats)
            group = open_group(path, SHARD)
        keys = [k for k, _ in SHARD.arrays()]
        full = _median(lambda: [read_rows(group[k], k, SHARD, str(path)) for k in keys], args.repeats)
        offsets = group["points/offsets"][...]
        picks = rng.integers(0, args.samples, size=20)
        one = _median(lambda: [group["points/xyz"][int(offsets[i]):int(offsets[i + 1])] for i in picks], args.repeats)
        print(f"{name:16s} write {write:6.3f} s   full read {full:6.3f} s   20 one-sample points/xyz reads {one:6.3f} s")


if __name__ == "__main__":
    main()
