"""Benchmark: the `feature_clusters` backend, one thread: fit time (the dataset-level k-means step) and
per-image labelling time at nuScenes image size, beside `slic_fast` on the same images.

Teachers: the random-init demo CNN (what the demo and tests use) and, for the cost of a real run, the
DINOv2 ViT-S/14 *architecture with random weights* (no checkpoint can be downloaded here: its clusters
mean nothing, its time is what a checkpoint costs). Cluster purity is the achievable accuracy of the
cluster map against the world's ground-truth classes (every cluster labelled with its majority class),
for the demo teacher only; it is an oracle check, not a quality claim.

Usage:
    .venv/bin/python benchmarks/bench_feature_clusters.py [--keyframes 4] [--image-size 1600x900]
        [--world /tmp/superflow_bench_clusters_world] [--k 16] [--sample-images 24]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from superflow.pipeline.datasets.nuscenes.io import read_image  # noqa: E402
from superflow.pipeline.datasets.nuscenes.reader import NuScenesReader  # noqa: E402
from superflow.pipeline.superpixels.settings import FastSlicConfig, FeatureClustersConfig  # noqa: E402
from superflow.pipeline.superpixels.slic import slic_fast  # noqa: E402
from superflow.pipeline.superpixels.clusters import (  # noqa: E402
    FeatureClustersBackend,
    fit_clusters,
    patch_features,
    sample_images,
)
from superflow.pipeline.superpixels.quality import achievable_segmentation_accuracy  # noqa: E402
from superflow.synth.config import SynthConfig, parse_image_size  # noqa: E402
from superflow.synth.generate import generate_world  # noqa: E402
from superflow.synth.ground_truth import load_camera_gt  # noqa: E402
from superflow.pipeline.teachers.base import TorchTeacher  # noqa: E402
from superflow.pipeline.teachers.catalog import TeacherConfig, build_teacher  # noqa: E402
from superflow.pipeline.teachers.vit import VIT_CONFIGS, DinoVisionTransformer  # noqa: E402

VERSION = "v1.0-trainval"


def _images(world: Path, keyframes: int) -> tuple[list[np.ndarray], list[np.ndarray], list[str]]:
    """Every camera image of the first `keyframes` keyframes, their ground-truth 16-class maps, and ids."""
    reader = NuScenesReader(world, VERSION, n_sweeps=0)
    images, truth, names = [], [], []
    for i, record in enumerate(reader.keyframes()):
        if i >= keyframes:
            break
        for cam in record.cameras:
            images.append(read_image(cam.image_path, width=cam.width, height=cam.height))
            gt = load_camera_gt(world, VERSION, cam.sample_data_token)
            truth.append(reader.labels16(gt.raw_class.ravel()).reshape(gt.raw_class.shape))
            names.append(f"{record.sample_token}/{cam.channel}")
    return images, truth, names


def _vits_random() -> TorchTeacher:
    vit = VIT_CONFIGS["dinov2_vits14"]
    torch.manual_seed(0)
    return TorchTeacher(name="dinov2_vits14-random-weights", module=DinoVisionTransformer(vit),
                        feature_dim=vit.embed_dim, stride=vit.patch_size, input_size=(224, 448))


def _clock() -> tuple[float, float]:
    return time.process_time(), time.perf_counter()


def _since(start: tuple[float, float]) -> tuple[float, float]:
    """(CPU s, wall s) since `start`: CPU time is the headline, the machine is shared."""
    cpu, wall = _clock()
    return cpu - start[0], wall - start[1]


def _per_image(fn, images: list[np.ndarray], batch: int) -> tuple[float, float]:
    """Median (CPU, wall) seconds per image over batches of `batch` images (a sample's cameras in one call)."""
    cpu, wall = [], []
    for start in range(0, len(images), batch):
        chunk = images[start:start + batch]
        began = _clock()
        fn(chunk)
        c, w = _since(began)
        cpu.append(c / len(chunk))
        wall.append(w / len(chunk))
    return statistics.median(cpu), statistics.median(wall)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keyframes", type=int, default=4)
    parser.add_argument("--image-size", default="1600x900")
    parser.add_argument("--world", type=Path, default=Path("/tmp/superflow_bench_clusters_world"))
    parser.add_argument("--k", type=int, default=16)
    parser.add_argument("--sample-images", type=int, default=24)
    args = parser.parse_args()
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    width, height = parse_image_size(args.image_size)
    generate_world(SynthConfig(out=args.world, scenes=1, keyframes=args.keyframes, image_width=width,
                               image_height=height, skip_existing=True, version=VERSION))
    images, truth, names = _images(args.world, args.keyframes)
    chosen = {n for n, _ in sample_images([(n, "") for n in names], args.sample_images, seed=0)}
    fit_images = [im for im, n in zip(images, names) if n in chosen]
    settings = FeatureClustersConfig(k=args.k, sample_images=args.sample_images)
    print(f"{len(images)} images of {width}x{height}; fit on {len(fit_images)}, k={args.k}, "
          f"{settings.patches_per_image} patches per image; one thread")
    teachers = [("demo (random-init CNN, 224x448)", build_teacher(TeacherConfig(name="demo", input_size=(224, 448)))),
                ("DINOv2 ViT-S/14 architecture, random weights, 224x448", _vits_random())]
    for label, teacher in teachers:
        began = _clock()
        centroids, meta = fit_clusters(teacher, fit_images, settings)
        fit_cpu, fit_wall = _since(began)
        backend = FeatureClustersBackend(teacher, centroids)
        cpu, wall = _per_image(backend.batch, images, 6)
        teacher_cpu, _ = _per_image(lambda chunk: patch_features(teacher, chunk), images, 6)
        print(f"{label}:\n  fit {fit_cpu:.2f} s CPU ({fit_wall:.2f} s wall; {meta['patches']} patches, "
              f"{meta['iterations']} Lloyd iterations)"
              f"\n  per image {cpu * 1e3:.0f} ms CPU ({wall * 1e3:.0f} ms wall), of which the teacher {teacher_cpu * 1e3:.0f} ms")
        if teacher.name == "demo-random-init":
            results = backend.batch(images)
            purity = statistics.mean(achievable_segmentation_accuracy(r.class_map.astype(np.int32), t.astype(np.int32))
                                     for r, t in zip(results, truth))
            segments = statistics.mean(r.n_segments for r in results)
            print(f"  cluster purity vs ground-truth classes {purity:.3f}; {segments:.0f} instances per image")
    cpu, wall = _per_image(lambda chunk: [slic_fast(im, FastSlicConfig()) for im in chunk], images, 6)
    print(f"slic_fast on the same images: per image {cpu * 1e3:.0f} ms CPU ({wall * 1e3:.0f} ms wall)")


if __name__ == "__main__":
    main()
