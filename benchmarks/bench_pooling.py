"""Benchmark: pooling the teacher's maps per unified superpixel, before and after issue 22's pooling
from pieces, side by side in one run, one thread.

"before" is main's `features` stage as it stood (frozen below): it scattered the four bilinear weights
of every pixel of the unified id maps into the (M, h*w) weight table, 4 x H x W index_add_ updates per
image, then one dense (M, h*w) x (h*w, E) float64 product per view. "after" is the pooling as it runs
now, in two halves: the superpixels stage sums the maps over each camera's raw superpixels
(`segment_feature_sums`, which calls `superflow.pipeline.teachers.pooling`: the table is built from
pieces, runs of one id along a row inside one column box, 50-75k per 1600 x 900 SLIC image instead of
1.44M pixels, and multiplied as a sparse matrix, docs/FEATURES.md section 5), and the `features` stage
adds the sums into the unified ids (`pool_features`). Both are timed from the maps to the float16 rows.

The sample: six 1600 x 900 photographs (`photo_world.PHOTOS`, the benchmarks' photograph world), segmented
by the pipeline's default `slic_fast` (per-camera ids, M ~ 900 a sample) and, as the semantic case, one
of 17 classes per superpixel (ids shared by the cameras, as the demo's `synthetic_gt` has). Teachers:
the demo teacher's real maps (E = 64 on a 28 x 56 grid at 224 x 448) and random maps of ViT-B/14's shape
(E = 768 on 16 x 32). Times are medians of `--repeats` runs, CPU and wall; the machine may be shared, so
compare the ratios of one run. The last columns say how far the outputs are apart: the float32 pooled
vectors (max |before - after|) and the stored float16 arrays (values that differ).

Usage:
    .venv/bin/python benchmarks/bench_pooling.py [--repeats 5] [--width 1600 --height 900]
"""

from __future__ import annotations

import os

# One thread everywhere, set before numpy / torch load their thread pools.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))  # photo_world.py sits beside this script
from photo_world import PHOTOS, photograph  # noqa: E402

from superflow.pipeline.base.records import CameraImages  # noqa: E402
from superflow.pipeline.stages.features import SampleFeatures, pool_features  # noqa: E402
from superflow.pipeline.stages.superpixels import (SampleSuperpixels, SuperpixelSettings, segment_feature_sums,  # noqa: E402
                                                   segment_sample, teacher_maps)
from superflow.pipeline.stages.unify import Superpoints, image_id_map, segment_superpixels, superpixel_table  # noqa: E402
from superflow.pipeline.superpixels.backends import make_segmenter  # noqa: E402
from superflow.pipeline.superpixels.result import SuperpixelResult  # noqa: E402
from superflow.pipeline.superpixels.settings import SuperpixelConfig  # noqa: E402
from superflow.pipeline.teachers.catalog import build_teacher  # noqa: E402
from superflow.pipeline.teachers.pooling import bilinear_axis_weights, pooled_features_views  # noqa: E402
from superflow.pipeline.teachers.settings import TeacherConfig  # noqa: E402

SEMANTIC_CLASSES = 17
VIT_B = (768, (16, 32))


@dataclass(frozen=True)
class TeacherMaps:
    """A sample's (V, E, h, w) float32 teacher maps, and the teacher's name."""

    maps: np.ndarray
    teacher: str

    @property
    def feature_dim(self) -> int:
        return int(self.maps.shape[1])


@dataclass(frozen=True)
class FeatureSettings:
    """align_corners: the 2D head's upsampling convention."""

    align_corners: bool


def before_weights(segments: np.ndarray, grid: tuple[int, int], num_segments: int,
                   align_corners: bool, chunk_rows: int = 128) -> tuple[torch.Tensor, torch.Tensor]:
    """main's `superpixel_weights` before issue 22 (frozen): four index_add_ updates per pixel."""
    seg = torch.as_tensor(segments).long()
    height, width = seg.shape
    rows_in, cols_in = grid
    cells = rows_in * cols_in
    y_lo, y_hi, wy_lo, wy_hi = bilinear_axis_weights(height, rows_in, align_corners=align_corners)
    x_lo, x_hi, wx_lo, wx_hi = bilinear_axis_weights(width, cols_in, align_corners=align_corners)
    table = torch.zeros(num_segments * cells, dtype=torch.float64)
    counts = torch.zeros(num_segments, dtype=torch.int64)
    for start in range(0, height, chunk_rows):
        chunk = seg[start : start + chunk_rows]
        ys, xs = (chunk >= 0).nonzero(as_tuple=True)
        ids = chunk[ys, xs]
        ys = ys + start
        counts += torch.bincount(ids, minlength=num_segments)
        base = ids * cells
        for y_idx, y_w in ((y_lo[ys], wy_lo[ys]), (y_hi[ys], wy_hi[ys])):
            row_base = base + y_idx * cols_in
            for x_idx, x_w in ((x_lo[xs], wx_lo[xs]), (x_hi[xs], wx_hi[xs])):
                table.index_add_(0, row_base + x_idx, y_w * x_w)
    return table.view(num_segments, cells), counts


def before_pooled(superpixels: SampleSuperpixels, superpoints: Superpoints, teacher_maps: TeacherMaps,
                  settings: FeatureSettings) -> np.ndarray:
    """The (M, E) float32 pooled vectors of main's features stage core before issue 22 (frozen)."""
    id_maps = [image_id_map(result, ids) for result, ids in zip(superpixels.results, superpoints.segment_superpixel)]
    num_segments, dim = len(superpoints.table), teacher_maps.maps.shape[1]
    sums = torch.zeros(num_segments, dim, dtype=torch.float64)
    counts = torch.zeros(num_segments, dtype=torch.int64)
    for feature_map, id_map in zip(torch.from_numpy(teacher_maps.maps), id_maps):
        weights, view_counts = before_weights(id_map, tuple(feature_map.shape[1:]), num_segments,
                                              settings.align_corners)
        sums += weights @ feature_map.reshape(dim, -1).double().T
        counts += view_counts
    return (sums / counts.clamp(min=1).unsqueeze(1).double()).float().numpy()


def before_pool_features(superpixels: SampleSuperpixels, superpoints: Superpoints, teacher_maps: TeacherMaps,
                         settings: FeatureSettings) -> SampleFeatures:
    """main's features stage before issue 22: the same steps as `pool_features`, the frozen pooling."""
    pooled = before_pooled(superpixels, superpoints, teacher_maps, settings)
    return SampleFeatures(pooled=pooled.astype(np.float16), teacher=teacher_maps.teacher)


def after_pooled(superpixels: SampleSuperpixels, superpoints: Superpoints, teacher_maps: TeacherMaps,
                 settings: FeatureSettings) -> np.ndarray:
    """The (M, E) float32 pooled vectors of the pooling from pieces over the unified id maps."""
    id_maps = [image_id_map(result, ids) for result, ids in zip(superpixels.results, superpoints.segment_superpixel)]
    views = list(zip(torch.from_numpy(teacher_maps.maps), id_maps))
    pooled = pooled_features_views(views, len(superpoints.table), align_corners=settings.align_corners)
    return pooled.features.numpy()


def after_pool_features(superpixels: SampleSuperpixels, superpoints: Superpoints, teacher_maps: TeacherMaps,
                        settings: FeatureSettings) -> SampleFeatures:
    """The pooling as the pipeline runs it now: sums over the raw superpixels (the superpixels stage's
    share), then the features stage."""
    sums = segment_feature_sums(teacher_maps.maps, superpixels.results, teacher_maps.teacher,
                                align_corners=settings.align_corners)
    return pool_features(superpoints, sums)


def semantic_version(superpixels: SampleSuperpixels) -> SampleSuperpixels:
    """The same partitions with one of 17 classes per superpixel: ids shared by all cameras."""
    results = []
    for c, result in enumerate(superpixels.results):
        segment_class = ((np.arange(len(result.instance_area)) * 7 + c) % SEMANTIC_CLASSES).astype(np.int16)
        results.append(SuperpixelResult.trusted(result.segments, result.instance_area,
                                                class_map=segment_class[result.segments], segment_class=segment_class))
    return SampleSuperpixels(tuple(results), True, SEMANTIC_CLASSES)


def superpoints_of(superpixels: SampleSuperpixels) -> Superpoints:
    table = superpixel_table(list(superpixels.results), semantic=superpixels.semantic,
                             num_classes=superpixels.num_classes)
    return Superpoints(table, np.zeros(0, np.int32), np.zeros(len(table), np.int32),
                       segment_superpixels(list(superpixels.results), table))


def timed(fn: Callable[[], SampleFeatures], repeats: int) -> tuple[float, float, SampleFeatures]:
    """(median CPU s, median wall s, the output) of `repeats` calls after one warm-up call."""
    out = fn()
    cpu, wall = [], []
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        out = fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return statistics.median(cpu), statistics.median(wall), out


def sample_inputs(width: int, height: int) -> tuple[SampleSuperpixels, TeacherMaps]:
    images = CameraImages(rgb=tuple(photograph(name, width, height) for name in PHOTOS))
    teacher = build_teacher(TeacherConfig(name="demo", input_size=(224, 448)))
    settings = SuperpixelSettings(cameras=None, superpixels=None, teacher=None, align_corners=False)
    superpixels, _ = segment_sample(images, make_segmenter(SuperpixelConfig(backend="slic_fast")), teacher, settings)
    return superpixels, TeacherMaps(teacher_maps(images, teacher), teacher.name)


def rows(superpixels: SampleSuperpixels,
         demo_maps: TeacherMaps) -> Sequence[tuple[str, SampleSuperpixels, TeacherMaps]]:
    generator = torch.Generator().manual_seed(0)
    dim, grid = VIT_B
    vit = TeacherMaps(torch.randn(len(PHOTOS), dim, *grid, generator=generator).numpy(), "random ViT-B/14 shape")
    semantic = semantic_version(superpixels)
    return [("slic_fast", superpixels, demo_maps), ("slic_fast", superpixels, vit),
            ("semantic", semantic, demo_maps), ("semantic", semantic, vit)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--width", type=int, default=1600)
    parser.add_argument("--height", type=int, default=900)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    superpixels, demo_maps = sample_inputs(args.width, args.height)
    print(f"features stage, one sample: {len(PHOTOS)} photographs of {args.width} x {args.height}, one thread, "
          f"medians of {args.repeats} (CPU s; wall s in brackets); load average {_load()} on {os.cpu_count()} cores")
    print(f"{'superpixels':<11} {'M':>4} {'E':>4} {'grid':>6} {'align':>6} | {'before':>15} | {'after':>15} | "
          f"{'ratio':>6} | {'max |d| f32':>11} {'f16 differ':>10}")
    for name, sample, maps in rows(superpixels, demo_maps):
        superpoints = superpoints_of(sample)
        grid = "x".join(str(n) for n in maps.maps.shape[2:])
        for align_corners in (False, True):
            settings = FeatureSettings(align_corners=align_corners)
            before = timed(lambda: before_pool_features(sample, superpoints, maps, settings), args.repeats)
            after = timed(lambda: after_pool_features(sample, superpoints, maps, settings), args.repeats)
            (cpu_b, wall_b, out_b), (cpu_a, wall_a, out_a) = before, after
            exact_b = before_pooled(sample, superpoints, maps, settings)
            exact_a = after_pooled(sample, superpoints, maps, settings)
            print(f"{name:<11} {len(superpoints.table):>4} {maps.feature_dim:>4} {grid:>6} {str(align_corners):>6} | "
                  f"{cpu_b:6.3f} ({wall_b:6.3f}) | {cpu_a:6.3f} ({wall_a:6.3f}) | {cpu_b / cpu_a:5.1f}x | "
                  f"{float(np.abs(exact_b - exact_a).max()):11.2e} {int((out_b.pooled != out_a.pooled).sum()):>10}")
    print(f"load average at the end: {_load()}")
    return 0


def _load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


if __name__ == "__main__":
    raise SystemExit(main())
