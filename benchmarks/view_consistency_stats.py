"""Benchmark: what view consistency alignment (docs/VIEW_CONSISTENCY.md) rewrites on a synthetic world.

Generates (or reuses) the world, runs the pipeline up to `project` (superpixels and point-to-pixel
pairs, stored under WORKDIR/out-BACKEND/work), then applies the alignment rule of this checkout to
every keyframe and prints, summed over the keyframes:

- disagreeing points: points seen by two or more cameras whose instances there carry different
  classes, before and after the rewrite;
- instances rewritten and their pixels (with `synthetic_gt` the classes are the world's truth, so
  every rewritten pixel is a wrong one; with `feature_clusters` they are the demo teacher's clusters);
- relabelled points: keyframe points whose superpoint class the rewrite changes;
- the rewritten instances by the number of shared points that voted against them.

The defaults are the demo's world (`make demo`: 2 scenes of 40 keyframes, --azimuth-steps 576, 640x360)
and its superpixels (synthetic_gt).

Usage:
    .venv/bin/python benchmarks/view_consistency_stats.py [--workdir /tmp/superflow_view_consistency]
        [--superpixels synthetic_gt|feature_clusters] [--scenes 2] [--keyframes 40] [--azimuth-steps 576]
        [--workers 1]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
from collections import Counter  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from superflow.pipeline.dag import RunOptions  # noqa: E402
from superflow.pipeline.dag.store import ArtifactStore  # noqa: E402
from superflow.pipeline.run import run_preprocess  # noqa: E402
from superflow.pipeline.settings import PipelineConfig  # noqa: E402
from superflow.pipeline.stages.project import PixelPairs, pixel_of  # noqa: E402
from superflow.pipeline.stages.view_consistency import dominant_instance_classes, with_instance_classes  # noqa: E402
from superflow.pipeline.superpixels.result import SuperpixelResult  # noqa: E402
from superflow.schemas.config import resolve_config  # noqa: E402
from superflow.synth import SynthConfig, generate_world  # noqa: E402

VOTE_BINS = ((1, 1), (2, 2), (3, 5), (6, 10), (11, 1 << 30))
SHARE_BINS = (0.0, 0.1, 0.25, 0.5, 1.0)  # lower edges; the last bin is exactly 100%


@dataclass
class Totals:
    """Figures summed over keyframes."""

    keyframes: int = 0
    shared_points: int = 0
    disagree_before: int = 0
    disagree_after: int = 0
    instances: int = 0
    instances_rewritten: int = 0
    pixels_rewritten: int = 0
    pixels: int = 0
    points_relabelled: int = 0
    votes_against: Counter[int] = field(default_factory=Counter)
    share_against: Counter[int] = field(default_factory=Counter)  # by SHARE_BINS index


def _pair_classes(results: Sequence[SuperpixelResult], pairs: PixelPairs) -> tuple[np.ndarray, np.ndarray]:
    """(class, instance area) of every pair's pixel."""
    rows, cols = pixel_of(pairs.uv)
    cls = np.empty(len(pairs), np.int64)
    area = np.empty(len(pairs), np.int64)
    for c, r in enumerate(results):
        sel = np.flatnonzero(pairs.camera == c)
        seg = np.asarray(r.segments)[rows[sel], cols[sel]].astype(np.int64)
        cls[sel] = np.asarray(r.segment_class)[seg]
        area[sel] = np.asarray(r.instance_area)[seg]
    return cls, area


def _disagreeing(num_points: int, points: np.ndarray, cls: np.ndarray) -> int:
    lo = np.full(num_points, np.iinfo(np.int64).max)
    hi = np.full(num_points, -1)
    np.minimum.at(lo, points, cls)
    np.maximum.at(hi, points, cls)
    return int(np.count_nonzero((hi >= 0) & (lo != hi)))


def _superpoint_class(num_points: int, points: np.ndarray, cls: np.ndarray, area: np.ndarray) -> np.ndarray:
    """The class of each point's largest instance (first pair among equals), -1 where unseen."""
    order = np.lexsort((np.arange(points.shape[0]), -area, points))
    first = np.r_[True, points[order][1:] != points[order][:-1]]
    out = np.full(num_points, -1, np.int64)
    out[points[order][first]] = cls[order][first]
    return out


def _votes_against(results: Sequence[SuperpixelResult], pairs: PixelPairs, c: int, s: int, new: int) -> tuple[int, int]:
    """(points of instance (c, s) that another camera sees in an instance of class `new`, its points)."""
    rows, cols = pixel_of(pairs.uv)
    points = pairs.point_index.astype(np.int64)
    sel = np.flatnonzero(pairs.camera == c)
    mine = points[sel][np.asarray(results[c].segments)[rows[sel], cols[sel]] == s]
    cls, _ = _pair_classes(results, pairs)
    other = (pairs.camera != c) & (cls == new)
    return int(np.intersect1d(mine, points[other]).shape[0]), int(mine.shape[0])


def add_sample(totals: Totals, num_points: int, pairs: PixelPairs, results: Sequence[SuperpixelResult]) -> None:
    """Add one keyframe's figures to `totals`."""
    new_classes = dominant_instance_classes(num_points, pairs, results)
    aligned = with_instance_classes(results, new_classes)
    points = pairs.point_index.astype(np.int64)
    before, area = _pair_classes(results, pairs)
    after, _ = _pair_classes(aligned, pairs)
    totals.keyframes += 1
    totals.shared_points += int(np.count_nonzero(np.bincount(points, minlength=num_points) > 1))
    totals.disagree_before += _disagreeing(num_points, points, before)
    totals.disagree_after += _disagreeing(num_points, points, after)
    relabelled = _superpoint_class(num_points, points, before, area) != _superpoint_class(num_points, points, after, area)
    totals.points_relabelled += int(np.count_nonzero(relabelled))
    for c, (result, new) in enumerate(zip(results, new_classes)):
        totals.instances += result.n_segments
        totals.pixels += int(np.asarray(result.segments).size)
        for s in np.flatnonzero(np.asarray(new) != np.asarray(result.segment_class)):
            totals.instances_rewritten += 1
            totals.pixels_rewritten += int(result.instance_area[s])
            against, n = _votes_against(results, pairs, c, int(s), int(new[s]))
            totals.votes_against[against] += 1
            totals.share_against[int(np.searchsorted(SHARE_BINS, against / max(1, n), side="right")) - 1] += 1


def _prepare(workdir: Path, args: argparse.Namespace) -> ArtifactStore:
    world = workdir / "world"
    synth = SynthConfig(out=world, scenes=args.scenes, keyframes=args.keyframes,
                        azimuth_steps=args.azimuth_steps, skip_existing=True)
    generate_world(synth)
    out = workdir / f"out-{args.superpixels}"
    config = resolve_config(PipelineConfig, None, (f"dataset.dataroot={world}", f"dataset.version={synth.version}",
                                                   f"superpixels.backend={args.superpixels}"))
    result = run_preprocess(config, out, RunOptions(workers=args.workers, to_stage="project", progress=False))
    if not result.summary.ok:
        raise SystemExit(f"the pipeline run under {out} failed: see {out}/manifest.parquet")
    return ArtifactStore(out / "work")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/superflow_view_consistency"))
    parser.add_argument("--superpixels", default="synthetic_gt", choices=("synthetic_gt", "feature_clusters"))
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--keyframes", type=int, default=40)
    parser.add_argument("--azimuth-steps", type=int, default=576)
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()
    store = _prepare(args.workdir, args)
    totals = Totals()
    for unit in sorted(p.stem for p in store.stage_dir("project").glob("*.json")):
        superpixels = store.read_outputs("superpixels", unit, ["superpixels"])["superpixels"]
        project = store.read_outputs("project", unit)
        for token, pairs in project["pairs"].items():
            add_sample(totals, len(project["points"][token]), pairs, list(superpixels[token].results))
    t = totals
    print(f"world {args.workdir / 'world'} ({args.scenes} scenes x {args.keyframes} keyframes, "
          f"azimuth steps {args.azimuth_steps}), superpixels {args.superpixels}: {t.keyframes} keyframes")
    print(f"points seen by 2+ cameras: {t.shared_points}")
    print(f"disagreeing points: {t.disagree_before} before alignment, {t.disagree_after} after")
    print(f"instances rewritten: {t.instances_rewritten} of {t.instances}")
    print(f"pixels rewritten: {t.pixels_rewritten} of {t.pixels} ({100.0 * t.pixels_rewritten / max(1, t.pixels):.3f}%)")
    print(f"keyframe points relabelled: {t.points_relabelled}")
    bins = ", ".join(f"{lo if lo == hi else f'{lo}-{hi}' if hi < 1 << 30 else f'{lo}+'}: "
                     f"{sum(n for v, n in t.votes_against.items() if lo <= v <= hi)}" for lo, hi in VOTE_BINS)
    print(f"rewritten instances by their points that another camera sees in the new class: {bins}")
    names = ("<10%", "10-25%", "25-50%", "50-<100%", "100%")
    print("... as a share of the instance's points: " + ", ".join(f"{n}: {t.share_against[i]}" for i, n in enumerate(names)))


if __name__ == "__main__":
    main()
