"""Benchmark: what view consistency alignment (docs/VIEW_CONSISTENCY.md) rewrites on a synthetic world.

Generates (or reuses) the world, runs the pipeline up to `unify` (it stores the superpixels and the
point-to-pixel pairs under WORKDIR/out-BACKEND/work), then applies the alignment rule to every
keyframe, once per rule compared, and prints per rule, summed over the keyframes:

- disagreeing points: points seen by two or more cameras whose instances there carry different
  classes, after the rewrite (and once, before it);
- instances rewritten and their pixels, and the keyframe points whose superpoint class changes;
- the labelled pixels of the rewritten instances whose class is right against the world's truth,
  before and after the rewrite. A superpixel class is "right" on a pixel when it is the true class
  there (`synthetic_gt`, whose classes are the truth) or the majority true class of that cluster over
  the whole world (`feature_clusters`). True class 0 (sky, ignored classes) is not counted;
- the rewritten instances by how many of their points another camera sees in the new class, as a
  count and as a share of the instance's points.

Rules compared: "any outvoting" (min_votes=1, min_share=0: the rule before issue 16, the paper's
largest-area rule with no support test) and this checkout's default, plus any --rule VOTES,SHARE.
The default world and superpixels are the demo's (`make demo`: 2 scenes of 40 keyframes,
--azimuth-steps 576, 640x360, synthetic_gt).

Usage:
    .venv/bin/python benchmarks/view_consistency_stats.py [--workdir /tmp/superflow_view_consistency]
        [--superpixels synthetic_gt|feature_clusters] [--scenes 2] [--keyframes 40] [--azimuth-steps 576]
        [--rule 3,0.5 ...] [--workers 1]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from superflow.pipeline.dag import RunOptions  # noqa: E402
from superflow.pipeline.dag.store import ArtifactStore  # noqa: E402
from superflow.pipeline.base.projection import PixelPairs, pixel_of  # noqa: E402
from superflow.pipeline.datasets.catalog import open_adapter  # noqa: E402
from superflow.pipeline.run.graph import STORED_TYPES  # noqa: E402
from superflow.pipeline.run.preprocess import run_preprocess  # noqa: E402
from superflow.pipeline.run.settings import PipelineConfig  # noqa: E402
from superflow.pipeline.superpixels.view_consistency import (  # noqa: E402
    MIN_SHARE,
    MIN_VOTES,
    dominant_instance_classes,
    with_instance_classes,
)
from superflow.pipeline.superpixels.result import SuperpixelResult  # noqa: E402
from superflow.schemas.config import resolve_config  # noqa: E402
from superflow.synth.config import SynthConfig  # noqa: E402
from superflow.synth.datasets import ALL_ADAPTERS, SYNTHETIC  # noqa: E402
from superflow.synth.generate import generate_world  # noqa: E402

TRUE_CLASSES = 17  # the world's learning classes, 0 = sky and ignored
VOTE_BINS = ((1, 1), (2, 2), (3, 5), (6, 10), (11, 1 << 30))
SHARE_BINS = ((0.0, 0.1, "<10%"), (0.1, 0.25, "10-25%"), (0.25, 0.5, "25-50%"), (0.5, 1.0, "50-<100%"),
              (1.0, 2.0, "100%"))


@dataclass
class RuleTotals:
    """One rule's figures summed over keyframes; `evidence` holds (votes for the new class, points) per
    rewritten instance, the histograms (superpixel class, true class) pixel counts of rewritten pixels."""

    disagree_after: int = 0
    instances_rewritten: int = 0
    pixels_rewritten: int = 0
    points_relabelled: int = 0
    evidence: list[tuple[int, int]] = field(default_factory=list)
    rewritten_before: np.ndarray | None = None
    rewritten_after: np.ndarray | None = None


@dataclass
class Totals:
    """The figures of every rule, and what they share (`confusion`: all pixels before any rewrite)."""

    rules: dict[tuple[int, float], RuleTotals]
    keyframes: int = 0
    shared_points: int = 0
    disagree_before: int = 0
    instances: int = 0
    pixels: int = 0
    confusion: np.ndarray | None = None


def _hist(hist: np.ndarray | None, pred: np.ndarray, truth: np.ndarray, classes: int) -> np.ndarray:
    """`hist` (classes x TRUE_CLASSES, created when None) plus the (pred, truth) pixel pairs."""
    out = np.zeros((classes, TRUE_CLASSES), np.int64) if hist is None else hist
    np.add.at(out, (pred.ravel().astype(np.int64), truth.ravel().astype(np.int64)), 1)
    return out


def _pair_classes(results: Sequence[SuperpixelResult], pairs: PixelPairs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(class, instance area, instance id within its camera) of every pair's pixel."""
    rows, cols = pixel_of(pairs.uv)
    cls, area, seg = (np.empty(len(pairs), np.int64) for _ in range(3))
    for c, r in enumerate(results):
        sel = np.flatnonzero(pairs.camera == c)
        seg[sel] = np.asarray(r.segments)[rows[sel], cols[sel]]
        cls[sel] = np.asarray(r.segment_class)[seg[sel]]
        area[sel] = np.asarray(r.instance_area)[seg[sel]]
    return cls, area, seg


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


def _evidence(pairs: PixelPairs, before: np.ndarray, seg: np.ndarray, c: int, s: int, new: int) -> tuple[int, int]:
    """(points of instance (c, s) that another camera sees in an instance of class `new`, its points)."""
    points = pairs.point_index.astype(np.int64)
    mine = points[(pairs.camera == c) & (seg == s)]
    other = points[(pairs.camera != c) & (before == new)]
    return int(np.intersect1d(mine, other).shape[0]), int(mine.shape[0])


def _add_rule(out: RuleTotals, rule: tuple[int, float], num_points: int, pairs: PixelPairs,
              results: Sequence[SuperpixelResult], truths: Sequence[np.ndarray], classes: int) -> None:
    new_classes = dominant_instance_classes(num_points, pairs, results, min_votes=rule[0], min_share=rule[1])
    aligned = with_instance_classes(results, new_classes)
    points = pairs.point_index.astype(np.int64)
    before, area, seg = _pair_classes(results, pairs)
    after, _, _ = _pair_classes(aligned, pairs)
    out.disagree_after += _disagreeing(num_points, points, after)
    was = _superpoint_class(num_points, points, before, area)
    out.points_relabelled += int(np.count_nonzero(was != _superpoint_class(num_points, points, after, area)))
    for c, (result, new) in enumerate(zip(results, new_classes)):
        rewritten = np.flatnonzero(np.asarray(new) != np.asarray(result.segment_class))
        changed = np.isin(np.asarray(result.segments), rewritten)
        truth = truths[c][changed]
        out.rewritten_before = _hist(out.rewritten_before, np.asarray(result.class_map)[changed], truth, classes)
        out.rewritten_after = _hist(out.rewritten_after, np.asarray(aligned[c].class_map)[changed], truth, classes)
        out.instances_rewritten += rewritten.shape[0]
        out.pixels_rewritten += int(np.asarray(result.instance_area)[rewritten].sum())
        out.evidence.extend(_evidence(pairs, before, seg, c, int(s), int(new[s])) for s in rewritten)


def add_sample(totals: Totals, num_points: int, pairs: PixelPairs, results: Sequence[SuperpixelResult],
               truths: Sequence[np.ndarray], classes: int) -> None:
    """Add one keyframe's figures to `totals` (`truths`: each camera's true class map)."""
    points = pairs.point_index.astype(np.int64)
    totals.keyframes += 1
    totals.shared_points += int(np.count_nonzero(np.bincount(points, minlength=num_points) > 1))
    totals.disagree_before += _disagreeing(num_points, points, _pair_classes(results, pairs)[0])
    for c, result in enumerate(results):
        totals.instances += result.n_segments
        totals.pixels += int(np.asarray(result.segments).size)
        totals.confusion = _hist(totals.confusion, np.asarray(result.class_map), truths[c], classes)
    for rule, out in totals.rules.items():
        _add_rule(out, rule, num_points, pairs, results, truths, classes)


def _right(hist: np.ndarray | None, label: np.ndarray) -> tuple[int, int]:
    """(pixels whose superpixel class's label is their true class, pixels of a true class >= 1)."""
    if hist is None:
        return 0, 0
    labelled = hist[:, 1:]
    return int(labelled[np.arange(hist.shape[0]), label - 1].sum()), int(labelled.sum())


def _bins(evidence: list[tuple[int, int]]) -> tuple[str, str]:
    votes = ", ".join(f"{lo if lo == hi else (f'{lo}-{hi}' if hi < 1 << 30 else f'{lo}+')}: "
                      f"{sum(lo <= v <= hi for v, _ in evidence)}" for lo, hi in VOTE_BINS)
    shares = ", ".join(f"{name}: {sum(lo <= v / max(1, n) < hi for v, n in evidence)}" for lo, hi, name in SHARE_BINS)
    return votes, shares


def report(totals: Totals) -> None:
    """Print the figures of every rule."""
    t = totals
    # Each superpixel class's label: its majority true class (>= 1) over the world, before any rewrite.
    label = np.argmax(t.confusion[:, 1:], axis=1) + 1 if t.confusion is not None else np.zeros(0, np.int64)
    print(f"{t.keyframes} keyframes, {t.instances} instances, {t.pixels} pixels, "
          f"{t.shared_points} points seen by 2+ cameras")
    print(f"disagreeing points before alignment: {t.disagree_before}")
    for (votes, share), r in t.rules.items():
        name = "any outvoting" if (votes, share) == (1, 0.0) else f"min_votes={votes}, min_share={share:g}"
        right_before, labelled = _right(r.rewritten_before, label)
        right_after, _ = _right(r.rewritten_after, label)
        by_votes, by_share = _bins(r.evidence)
        print(f"rule {name}:")
        print(f"  disagreeing points after: {r.disagree_after}")
        print(f"  instances rewritten: {r.instances_rewritten}; pixels rewritten: {r.pixels_rewritten} "
              f"({100.0 * r.pixels_rewritten / max(1, t.pixels):.3f}%); "
              f"keyframe points relabelled: {r.points_relabelled}")
        print(f"  labelled rewritten pixels right against the truth: {right_before} before, {right_after} after "
              f"(of {labelled})")
        print(f"  rewritten instances by their points seen in the new class: {by_votes}")
        print(f"    as a share of the instance's points: {by_share}")


def _prepare(args: argparse.Namespace) -> tuple[ArtifactStore, Path, str]:
    world = args.workdir / "world"
    synth = SynthConfig(out=world, scenes=args.scenes, keyframes=args.keyframes,
                        azimuth_steps=args.azimuth_steps, skip_existing=True)
    generate_world(synth)
    out = args.workdir / f"out-{args.superpixels}"
    config = resolve_config(PipelineConfig, None, (f"dataset.name={SYNTHETIC.name}", f"dataset.dataroot={world}",
                                                   f"dataset.version={synth.version}",
                                                   f"superpixels.backend={args.superpixels}"))
    result = run_preprocess(config, out, RunOptions(workers=args.workers, to_stage="unify", progress=False,
                                                     keep_intermediates=True),
                            adapters=ALL_ADAPTERS)
    if not result.summary.ok:
        raise SystemExit(f"the pipeline run under {out} failed: see {out}/manifest.parquet")
    return ArtifactStore(out / "work", types=STORED_TYPES), world, synth.version


def _rule(text: str) -> tuple[int, float]:
    votes, share = text.split(",")
    return int(votes), float(share)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/superflow_view_consistency"))
    parser.add_argument("--superpixels", default="synthetic_gt", choices=("synthetic_gt", "feature_clusters"))
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--keyframes", type=int, default=40)
    parser.add_argument("--azimuth-steps", type=int, default=576)
    parser.add_argument("--rule", type=_rule, action="append", default=[], help="VOTES,SHARE: another rule to compare")
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()
    store, world, version = _prepare(args)
    adapter = open_adapter(SYNTHETIC, str(world), version)  # its camera_truth: the world's own class maps
    rules = dict.fromkeys([(1, 0.0), (MIN_VOTES, MIN_SHARE), *args.rule])
    totals = Totals(rules={rule: RuleTotals() for rule in rules})
    for unit in sorted(p.stem for p in store.stage_dir("project").glob("*.json")):
        superpixels = store.read_outputs("superpixels", unit, ["superpixels"])["superpixels"]
        project = store.read_outputs("project", unit)
        for token, pairs in project["pairs"].items():
            sample = superpixels[token]
            truths = [adapter.camera_truth(cam).class_map for cam in adapter.record(token).cameras]
            add_sample(totals, pairs.num_points, pairs, list(sample.results), truths, sample.num_classes)
    print(f"world {world} ({args.scenes} scenes x {args.keyframes} keyframes, azimuth steps "
          f"{args.azimuth_steps}), superpixels {args.superpixels}")
    report(totals)


if __name__ == "__main__":
    main()
