"""What a scans folder holds (`superflow-pipeline scans`, or `run` with output.layout=scans), in words.

`describe_output` (inspect.py) hands a folder here when its frames point into `scans/`: the groups are
`superflow.scans` (labelled, camera-free scans for linear probing, fine-tuning and evaluation), so there
are no superpixels, pairs or features to count. The summary reads frames.parquet and the groups' attrs;
the sample block also reads the one sample's labels (a class histogram), never the other scans' points.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from superflow.schemas import SCANS, open_group, read_rows, sample_slice
from superflow.schemas.scans import POSES_NONE

TOP_CLASSES = 5
IGNORE_NAME = "ignore"


def scans_summary(out: Path, ok_rows: Sequence[dict[str, Any]]) -> tuple[list[str], dict[str, Any]]:
    """The scans-specific summary lines, and the opened groups by relative path."""
    groups = {rel: open_group(out / rel, SCANS) for rel in sorted({r["shard"] for r in ok_rows})}
    datasets = sorted({str(g.attrs["dataset"]) for g in groups.values()})
    poses = sorted({str(g.attrs["poses"]) for g in groups.values()})
    class_lists = {tuple(g.attrs["class_names"]) for g in groups.values()}
    lines = [
        "layout: scans (labelled, camera-free scans for linear-probe, finetune, evaluate and predict; "
        "superflow-train pretrain needs a shard folder, which superflow-pipeline run writes for a dataset with cameras)",
        f"scans groups: {len(groups)}",
        f"scenes: {len({r['scene_name'] for r in ok_rows})}",
        f"dataset: {', '.join(datasets) or '-'}",
    ]
    for names in sorted(class_lists):
        lines.append(f"classes: {len(names)} ({', '.join(names)}; label 0 = ignore)")
    lines.append(f"poses: {', '.join(poses) or '-'}")
    if POSES_NONE in poses:
        lines.append("  (poses none: the dataset has no usable poses, so evaluate scores without temporal voting)")
    if ok_rows:
        lines.append(f"per scan (mean): points {float(np.mean([r['num_points'] for r in ok_rows])):.1f}")
    return lines, groups


def scan_details(row: dict[str, Any], group: Any) -> list[str]:
    """One ok scan: where it is stored, its neighbours, and its labels' histogram."""
    i = int(row["index_in_shard"])
    where = str(getattr(group.store, "root", group.store))
    points = sample_slice(read_rows(group["points/offsets"], "points/offsets", SCANS, where), i)
    labels = np.asarray(read_rows(group["points/label"], "points/label", SCANS, where, points), dtype=np.int64)
    names = (IGNORE_NAME, *group.attrs["class_names"])
    counts = np.bincount(labels, minlength=len(names))
    labelled = int(counts[1:].sum())
    order = [c for c in np.argsort(-counts[1:], kind="stable") + 1 if counts[c] > 0][:TOP_CLASSES]
    time = datetime.fromtimestamp(row["timestamp_us"] / 1e6, tz=timezone.utc).isoformat(timespec="milliseconds")
    return [
        f"sample: {row['sample_token']} ({row['shard']} index {i})",
        f"  scene: {row['scene_name']} ({row['scene_token']})",
        f"  time: {row['timestamp_us']} us ({time})",
        f"  neighbours: prev {row['prev_sample_token'] or '-'}, next {row['next_sample_token'] or '-'}",
        f"  points {row['num_points']}, labelled {labelled} ({100.0 * labelled / max(len(labels), 1):.1f}%)",
        "  most frequent classes: " + (", ".join(f"{names[c]} {int(counts[c])}" for c in order) or "-"),
    ]
