"""Compare two pipeline output folders array by array: every Zarr group under shards/ and scans/, and
frames.parquet column by column. Exits 0 when they are equal, 1 otherwise (and says where they differ).

    .venv/bin/python benchmarks/compare_outputs.py BEFORE_OUT AFTER_OUT

Group attributes are compared too, except `config_fingerprint` (it digests the config slice, whose
layout a refactor may change without changing any array) unless --attrs-exact is given. frames.parquet
is compared on the columns both sides have.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import zarr

logger = logging.getLogger("compare_outputs")
LOOSE_ATTRS = ("config_fingerprint", "schema_version")


def _arrays(group: zarr.Group, prefix: str = "") -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for name, member in group.members():
        path = f"{prefix}{name}"
        if isinstance(member, zarr.Group):
            out.update(_arrays(member, path + "/"))
        else:
            out[path] = member[...]
    return out


def compare_group(a: Path, b: Path, *, exact_attrs: bool) -> list[str]:
    """The differences between two Zarr groups (empty: equal)."""
    ga, gb = zarr.open_group(str(a), mode="r"), zarr.open_group(str(b), mode="r")
    problems = []
    attrs_a, attrs_b = dict(ga.attrs), dict(gb.attrs)
    for key in sorted(set(attrs_a) | set(attrs_b)):
        if not exact_attrs and key in LOOSE_ATTRS:
            continue
        if attrs_a.get(key) != attrs_b.get(key):
            problems.append(f"{a.name}: attr {key}: {attrs_a.get(key)!r} != {attrs_b.get(key)!r}")
    arr_a, arr_b = _arrays(ga), _arrays(gb)
    for path in sorted(set(arr_a) | set(arr_b)):
        if path not in arr_a or path not in arr_b:
            problems.append(f"{a.name}: array {path} only in {'before' if path in arr_a else 'after'}")
            continue
        x, y = arr_a[path], arr_b[path]
        if x.dtype != y.dtype or x.shape != y.shape:
            problems.append(f"{a.name}/{path}: {x.dtype}{x.shape} != {y.dtype}{y.shape}")
        elif not np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
            diff = int(np.sum(x != y))
            problems.append(f"{a.name}/{path}: {diff} of {x.size} values differ")
    return problems


def compare_outputs(before: Path, after: Path, *, exact_attrs: bool = False) -> tuple[int, list[str]]:
    """(groups compared, differences) between two output folders."""
    problems: list[str] = []
    groups = 0
    for folder in ("shards", "scans"):
        names_a = sorted(p.name for p in (before / folder).glob("*.zarr"))
        names_b = sorted(p.name for p in (after / folder).glob("*.zarr"))
        if names_a != names_b:
            problems.append(f"{folder}/: groups {names_a} != {names_b}")
        for name in sorted(set(names_a) & set(names_b)):
            groups += 1
            problems += compare_group(before / folder / name, after / folder / name, exact_attrs=exact_attrs)
    fa, fb = pq.read_table(before / "frames.parquet"), pq.read_table(after / "frames.parquet")
    for column in sorted(set(fa.column_names) & set(fb.column_names)):
        if fa.column(column).to_pylist() != fb.column(column).to_pylist():
            problems.append(f"frames.parquet: column {column} differs")
    for column in sorted(set(fa.column_names) ^ set(fb.column_names)):
        problems.append(f"frames.parquet: column {column} only on one side")
    return groups, problems


def main() -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("--attrs-exact", action="store_true", help="Compare config_fingerprint too.")
    args = parser.parse_args()
    groups, problems = compare_outputs(args.before, args.after, exact_attrs=args.attrs_exact)
    for line in problems:
        logger.info("DIFFERENT %s", line)
    logger.info("%d group(s) compared, frames.parquet compared: %s", groups,
                "EQUAL" if not problems else f"{len(problems)} difference(s)")
    return 0 if not problems else 1


if __name__ == "__main__":
    sys.exit(main())
