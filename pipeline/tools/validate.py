"""`validate_output`: check a whole output folder against its schemas and against itself.

The readers in `superflow.schemas` check each artifact on its own (schema id and version, columns,
dtypes, dims, offsets, attributes). What they cannot see is whether the artifacts agree with each other
and with the rules of `docs/SHARDS.md` that need every value: that a frame row points at the sample it
names, that its counts are the offsets' diffs, that sample-local ids stay inside their sample, that the
dense cloud starts with the keyframe cloud, and so on. This module checks those, reads every array of
every shard (one shard in memory at a time), and reports every problem it finds instead of stopping
at the first, so one run of `superflow-pipeline validate OUT` lists all that is wrong.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from superflow.schemas import (
    FRAMES,
    MANIFEST,
    QUARANTINED_PREFIX,
    SHARD,
    SCANS,
    SCANS_DIR,
    SHARD_DIR,
    STATUS_OK,
    SchemaError,
    CorruptChunkError,
    GroupSpec,
    TableSpec,
    open_group,
    read_table,
    verify_group,
)
from superflow.pipeline.datasets.catalog import ADAPTERS, AdapterEntry
from superflow.pipeline.tools.provenance import config_mismatches
from superflow.schemas.errors import ArtifactNotFoundError
from superflow.schemas.spec import parse_dim
from superflow.schemas.layout import require_output_folder

logger = logging.getLogger(__name__)

MAX_SHOWN = 5  # problems of one kind listed before "... and N more", so a broken shard stays readable
_RERUN_WRITE = "re-run the write stage: superflow-pipeline run ... --stage write --force"


def _rerun_from(stage: str) -> str:
    """The advice for a shard value that `stage` computed: `--stage S --force` would recompute S's
    stored output but leave the shard written from the old one, so the stages after it run too."""
    return f"re-run it and the stages after it: superflow-pipeline run ... --from-stage {stage} --force"


@dataclass(frozen=True)
class ValidationReport:
    """What `validate_output` found. `ok` is True exactly when `problems` is empty.

    Attributes:
        out: the folder that was checked.
        problems: one line per problem (per kind, at most MAX_SHOWN plus a count of the rest).
        notes: harmless findings, e.g. a shard on disk that frames.parquet does not list.
        samples_ok: frame rows with status "ok".
        samples_quarantined: frame rows with a "quarantined:" status.
        shards_checked: shards opened and checked value by value.
    """

    out: Path
    problems: tuple[str, ...]
    notes: tuple[str, ...] = ()
    samples_ok: int = 0
    samples_quarantined: int = 0
    shards_checked: int = 0

    @property
    def ok(self) -> bool:
        return not self.problems

    def format(self) -> str:
        """A plain-text report for the terminal."""
        head = "OK" if self.ok else f"FAILED ({len(self.problems)} problem(s))"
        lines = [
            f"{head}: {self.out}",
            f"  samples ok {self.samples_ok}, quarantined {self.samples_quarantined}; "
            f"shards checked {self.shards_checked}",
        ]
        lines += [f"  problem: {p}" for p in self.problems]
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


class _Problems:
    """Collects problem lines, keeping at most MAX_SHOWN of each kind."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self._counts: dict[str, int] = {}

    def add(self, kind: str, message: str) -> None:
        count = self._counts.get(kind, 0) + 1
        self._counts[kind] = count
        if count <= MAX_SHOWN:
            self.lines.append(message)

    def result(self) -> tuple[str, ...]:
        extra = [f"... and {n - MAX_SHOWN} more problem(s) of kind {k!r}" for k, n in self._counts.items() if n > MAX_SHOWN]
        return tuple(self.lines + extra)


def validate_output(out: str | Path, *, adapters: Sequence[AdapterEntry] = ADAPTERS) -> ValidationReport:
    """Check every artifact under `out` on its own and against the others (see the module docstring).

    Schema problems (a missing file, another schema version, a wrong dtype) are reported with the
    schema layer's message, which names the stage to re-run. `OUT/config.yaml` is checked against the
    fingerprints the shards were made with (`superflow.pipeline.tools.provenance`). Raises only for `out`
    not being an output folder. `adapters`: the datasets config.yaml's `dataset.name` may name.
    """
    out = Path(out)
    require_output_folder(out)
    problems = _Problems()
    notes: list[str] = []
    frames = _open_table(out, FRAMES, problems)
    manifest = _open_table(out, MANIFEST, problems)
    if frames is None:
        return ValidationReport(out=out, problems=problems.result())
    rows = frames.to_pylist()
    _check_frame_rows(rows, problems)
    ok_rows = [r for r in rows if r["status"] == STATUS_OK]
    by_shard: dict[str, list[dict[str, Any]]] = {}
    for row in ok_rows:
        if row["shard"]:
            by_shard.setdefault(row["shard"], []).append(row)
    checked = 0
    for rel in sorted(by_shard):
        if _check_shard(out, rel, by_shard[rel], problems):
            checked += 1
    on_disk = {p.relative_to(out).as_posix() for folder in (SHARD_DIR, SCANS_DIR) for p in (out / folder).glob("*.zarr")
               if not p.name.startswith(".")}
    for rel in sorted(on_disk - set(by_shard)):
        note = f"{out / rel} is not referenced by frames.parquet (left by an earlier, larger run?); readers ignore it"
        try:
            open_group(out / rel, _spec_of(rel))
        except (SchemaError, ArtifactNotFoundError) as err:
            note += f"; it does not open either: {err}"
        notes.append(note)
    if manifest is not None:
        _check_manifest(rows, manifest.to_pylist(), problems)
        provenance = config_mismatches(out, manifest.to_pylist(), adapters)
        for problem in provenance.problems:
            problems.add("config.yaml", problem)
        notes.extend(provenance.notes)
    if rows and not ok_rows:
        notes.append("no sample is ok: every keyframe was quarantined (reasons in frames.parquet and manifest.parquet)")
    quarantined = sum(r["status"].startswith(QUARANTINED_PREFIX) for r in rows)
    report = ValidationReport(out=out, problems=problems.result(), notes=tuple(notes), samples_ok=len(ok_rows),
                              samples_quarantined=quarantined, shards_checked=checked)
    logger.info("validated %s: %d problem(s)", out, len(report.problems))
    return report


def _open_table(out: Path, spec: TableSpec, problems: _Problems) -> pa.Table | None:
    try:
        return read_table(out / spec.path, spec)
    except SchemaError as err:  # SchemaVersionError included: its message names the stage to re-run
        problems.add(f"open {spec.path}", str(err))
    except ArtifactNotFoundError as err:
        problems.add(f"open {spec.path}", str(err))
    return None


def _check_frame_rows(rows: Sequence[dict[str, Any]], problems: _Problems) -> None:
    """Unique tokens; ok rows point somewhere, quarantined rows nowhere; neighbours are ok frames of
    the same shard."""
    seen: set[str] = set()
    shard_of = {r["sample_token"]: r["shard"] for r in rows if r["status"] == STATUS_OK}
    for row in rows:
        token = row["sample_token"]
        if token in seen:
            problems.add("duplicate token", f"frames.parquet: sample {token} has more than one row; {_RERUN_WRITE}")
        seen.add(token)
        if row["status"] == STATUS_OK:
            if not row["shard"] or row["index_in_shard"] < 0:
                problems.add("ok row without shard", f"frames.parquet: ok sample {token} has shard "
                             f"{row['shard']!r} and index_in_shard {row['index_in_shard']}; {_RERUN_WRITE}")
        elif row["shard"] != "" or row["index_in_shard"] != -1:
            problems.add("quarantined row with shard", f"frames.parquet: quarantined sample {token} has shard "
                         f"{row['shard']!r} and index_in_shard {row['index_in_shard']}, expected '' and -1")
        for side in ("prev_sample_token", "next_sample_token"):
            other = row[side]
            if other is not None and shard_of.get(other) != row["shard"]:
                where = "is not an ok frame" if other not in shard_of else f"is in {shard_of[other]}"
                problems.add(f"{side} elsewhere", f"frames.parquet: sample {token}'s {side} {other} {where}, "
                             f"not in its own shard {row['shard']!r}; {_RERUN_WRITE}")


def _spec_of(rel: str) -> GroupSpec:
    """The schema of a group by its folder: a training shard, or a scans group (the scans layout)."""
    return SCANS if rel.startswith(f"{SCANS_DIR}/") else SHARD


def _check_shard(out: Path, rel: str, rows: Sequence[dict[str, Any]], problems: _Problems) -> bool:
    """Open one group with its schema, read every array, check it against its frame rows."""
    path = out / rel
    spec = _spec_of(rel)
    try:
        group = open_group(path, spec)
    except (SchemaError, ArtifactNotFoundError) as err:
        problems.add(f"open shard {rel}", str(err))
        return False
    try:
        arrays = verify_group(group, spec, str(path))  # every chunk read, so every checksum checked
    except CorruptChunkError as err:
        problems.add(f"corrupt shard {rel}", str(err))
        return False
    attrs = group.attrs.asdict()
    tokens = list(attrs["sample_tokens"])
    listed = {r["sample_token"] for r in rows}
    for token in tokens:
        if token not in listed:
            problems.add("shard sample not in frames", f"{path}: sample {token} is stored but has no ok row in frames.parquet")
    good: list[tuple[int, dict[str, Any]]] = []
    for row in rows:
        i = row["index_in_shard"]
        if not 0 <= i < len(tokens) or tokens[i] != row["sample_token"]:
            found = tokens[i] if 0 <= i < len(tokens) else f"nothing (the shard holds {len(tokens)} samples)"
            problems.add("index_in_shard", f"frames.parquet: sample {row['sample_token']} has index_in_shard {i} in "
                         f"{rel}, whose sample_tokens attr has {found} there; {_RERUN_WRITE}")
            continue
        good.append((i, row))
    _check_row_fields(path, arrays, attrs, good, problems)
    _check_ranges(path, arrays, tokens, problems, spec, attrs)
    if spec is SHARD:
        _check_sample_local(path, arrays, tokens, problems)
        _check_dense_prefix(path, arrays, tokens, problems)
    return True


def _check_row_fields(path: Path, arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any],
                      good: Iterable[tuple[int, dict[str, Any]]], problems: _Problems) -> None:
    """frames' counts, time, pose, teacher and backend equal what the shard holds."""
    none = np.zeros(len(arrays["points/offsets"]) - 1, dtype=np.int64)  # a scans group has neither
    diffs = {
        "num_points": np.diff(arrays["points/offsets"]),
        "num_dense_points": np.diff(arrays["dense/offsets"]) if "dense/offsets" in arrays else none,
        "num_superpixels": np.diff(arrays["superpixels/offsets"]) if "superpixels/offsets" in arrays else none,
    }
    for i, row in good:
        token = row["sample_token"]
        for column, diff in diffs.items():
            if row[column] != int(diff[i]):
                problems.add(column, f"frames.parquet: sample {token} has {column} {row[column]}, but {path} "
                             f"stores {int(diff[i])} rows for it; {_RERUN_WRITE}")
        if row["timestamp_us"] != int(arrays["calib/timestamp_us"][i]):
            problems.add("timestamp_us", f"frames.parquet: sample {token} timestamp_us {row['timestamp_us']} != "
                         f"{path} calib/timestamp_us {int(arrays['calib/timestamp_us'][i])}")
        if not np.array_equal(np.asarray(row["global_from_lidar"]).reshape(4, 4), arrays["calib/global_from_lidar"][i]):
            problems.add("global_from_lidar", f"frames.parquet: sample {token} global_from_lidar differs from {path} calib")
        for column in ("teacher", "superpixel_backend", "dataset"):
            if column in attrs and row[column] != attrs[column]:
                problems.add(column, f"frames.parquet: sample {token} has {column} {row[column]!r}, "
                             f"{path} attr says {attrs[column]!r}")


def _sample_of_rows(offsets: np.ndarray) -> np.ndarray:
    """(R,) the sample that owns each row of an offsets-indexed array."""
    return np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))


def _report_samples(kind: str, bad_rows: np.ndarray, owner: np.ndarray, tokens: Sequence[str], text: str,
                    problems: _Problems) -> None:
    """One problem per sample owning any row in `bad_rows` (a boolean mask)."""
    for s in np.unique(owner[bad_rows]):
        problems.add(kind, f"{text} (sample {tokens[int(s)]}, {int(np.count_nonzero(bad_rows & (owner == s)))} row(s))")


def _check_ranges(path: Path, arrays: Mapping[str, np.ndarray], tokens: Sequence[str], problems: _Problems,
                  group_spec: GroupSpec = SHARD, attrs: Mapping[str, Any] | None = None) -> None:
    """The declared value ranges and bounds by a dim (a camera index below C = len(camera_channels), a
    label at most K = len(class_names)); for a shard also features finite, features/offsets ==
    superpixels/offsets."""
    for key, spec in group_spec.arrays():
        values = arrays[key]
        if spec.value_range is None or values.size == 0:
            continue
        low, high = spec.value_range
        bound = _attr_bound(spec.below, group_spec, attrs or {})
        if bound is not None and bound - 1 < high:
            high = bound - 1
        if values.min() < low or values.max() > high:
            problems.add(f"range {key}", f"{path}: {key} holds values in [{values.min()}, {values.max()}], "
                         f"declared [{low}, {high}]; {group_spec.rerun_hint()}")
    if group_spec is not SHARD:
        return
    pooled = arrays["features/pooled"]
    if pooled.size and not np.all(np.isfinite(pooled)):
        owner = _sample_of_rows(arrays["features/offsets"])
        _report_samples("features finite", ~np.isfinite(pooled).all(axis=1), owner, tokens,
                        f"{path}: features/pooled has non-finite values (from damaged teacher weights, which a run "
                        f"refuses naming the file; the teacher runs in the superpixels stage); "
                        f"{_rerun_from('superpixels')}", problems)
    if not np.array_equal(arrays["features/offsets"], arrays["superpixels/offsets"]):
        problems.add("features offsets", f"{path}: features/offsets differ from superpixels/offsets; {_RERUN_WRITE}")


def _attr_bound(below: str, group_spec: GroupSpec, attrs: Mapping[str, Any]) -> int | None:
    """The exclusive upper bound `below` names ("C", "K+1") from the attribute list that gives its dim."""
    if not below:
        return None
    name, plus = parse_dim(below)
    for attr in group_spec.attrs:
        if attr.dim == name and attr.kind == "str_list" and attr.name in attrs:
            return len(attrs[attr.name]) + plus
    return None


def _check_sample_local(path: Path, arrays: Mapping[str, np.ndarray], tokens: Sequence[str],
                        problems: _Problems) -> None:
    """Superpoints in [-1, M_i), pairs inside their sample and image, point_count == bincount."""
    m_off, p_off = arrays["superpixels/offsets"], arrays["points/offsets"]
    m_per = np.diff(m_off)
    for group in ("points", "dense"):
        owner = _sample_of_rows(arrays[f"{group}/offsets"])
        sp = arrays[f"{group}/superpoint"].astype(np.int64)
        bad = (sp < -1) | (sp >= m_per[owner])
        _report_samples(f"{group} superpoint", bad, owner, tokens,
                        f"{path}: {group}/superpoint outside [-1, M_i) of its sample; {_rerun_from('unify')}", problems)
    owner = _sample_of_rows(arrays["pairs/offsets"])
    point_index = arrays["pairs/point_index"].astype(np.int64)
    bad = (point_index < 0) | (point_index >= np.diff(p_off)[owner])
    _report_samples("pairs point_index", bad, owner, tokens,
                    f"{path}: pairs/point_index outside [0, n_i) of its sample; {_rerun_from('project')}", problems)
    camera = arrays["pairs/camera"].astype(np.int64)
    sizes = arrays["calib/image_size"]
    in_cam = camera < sizes.shape[1]
    wh = np.zeros((len(camera), 2), dtype=np.float64)
    wh[in_cam] = sizes[owner[in_cam], camera[in_cam]]
    uv = arrays["pairs/uv"].astype(np.float64)
    bad = ~in_cam | (uv[:, 0] < 0) | (uv[:, 1] < 0) | (uv[:, 0] >= wh[:, 0]) | (uv[:, 1] >= wh[:, 1])
    _report_samples("pairs uv", bad, owner, tokens,
                    f"{path}: pairs/uv outside the image size of calib/image_size; {_rerun_from('project')}", problems)
    superpoint = arrays["points/superpoint"].astype(np.int64)
    point_count = arrays["superpixels/point_count"]
    for s, token in enumerate(tokens):
        sp = superpoint[p_off[s]:p_off[s + 1]]
        expected = np.bincount(sp[(sp >= 0) & (sp < m_per[s])], minlength=int(m_per[s]))
        if not np.array_equal(point_count[m_off[s]:m_off[s + 1]], expected):
            problems.add("point_count", f"{path}: superpixels/point_count of sample {token} is not the count of its "
                         f"points per superpoint; {_rerun_from('unify')}")


def _check_dense_prefix(path: Path, arrays: Mapping[str, np.ndarray], tokens: Sequence[str],
                        problems: _Problems) -> None:
    """The dense cloud's first n_i points are the keyframe points, with time lag 0."""
    p_off, d_off = arrays["points/offsets"], arrays["dense/offsets"]
    for s, token in enumerate(tokens):
        p0, n, d0 = int(p_off[s]), int(p_off[s + 1] - p_off[s]), int(d_off[s])
        if d_off[s + 1] - d0 < n:
            problems.add("dense prefix", f"{path}: sample {token} has fewer dense points than keyframe points; "
                         f"{_rerun_from('sweeps')}")
            continue
        same = (np.array_equal(arrays["dense/xyz"][d0:d0 + n], arrays["points/xyz"][p0:p0 + n])
                and np.array_equal(arrays["dense/intensity"][d0:d0 + n], arrays["points/intensity"][p0:p0 + n])
                and not np.any(arrays["dense/time_lag_s"][d0:d0 + n]))
        if not same:
            problems.add("dense prefix", f"{path}: the first {n} dense points of sample {token} are not its keyframe "
                         f"points (xyz, intensity, time lag 0); {_rerun_from('sweeps')}")


def _check_manifest(rows: Sequence[dict[str, Any]], manifest: Sequence[dict[str, Any]], problems: _Problems) -> None:
    """Every frame has manifest records; ok frames were written by `write` into their shard; a
    quarantined frame has a quarantined record with a reason."""
    records: dict[str, list[dict[str, Any]]] = {}
    for record in manifest:
        records.setdefault(record["sample_token"], []).append(record)
        if record["status"] == "quarantined" and not record["reason"]:
            problems.add("manifest reason", f"manifest.parquet: {record['stage']} quarantined {record['sample_token']} without a reason")
        if record["status"] == "quarantined" and record["shard"]:
            problems.add("manifest quarantined shard", f"manifest.parquet: quarantined {record['sample_token']} names "
                         f"shard {record['shard']}, which does not hold it; {_RERUN_WRITE}")
    for row in rows:
        token = row["sample_token"]
        mine = records.get(token, [])
        if not mine:
            problems.add("manifest missing", f"manifest.parquet has no record of sample {token}; {_RERUN_WRITE}")
            continue
        if row["status"] == STATUS_OK:
            write = [m for m in mine if m["stage"] == "write"]
            if not write or write[0]["status"] != STATUS_OK or write[0]["shard"] != row["shard"]:
                problems.add("manifest write", f"manifest.parquet: no ok write record of sample {token} into "
                             f"{row['shard']}; {_RERUN_WRITE}")
        elif not any(m["status"] == "quarantined" for m in mine):
            problems.add("manifest quarantine", f"manifest.parquet: sample {token} is quarantined in frames.parquet "
                         f"but no stage recorded a quarantine for it")
