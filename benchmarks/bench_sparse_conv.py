"""Pure-torch submanifold sparse conv vs dense conv3d on a synthetic LiDAR-like voxel set.

Usage::

    .venv/bin/python benchmarks/bench_sparse_conv.py [--voxels 30000] [--channels 32] [--repeats 5]

The scene is a spinning-LiDAR shell (beams hitting a ground plane and a wavy wall around the sensor),
voxelised at 0.1 m and cropped to about ``--voxels`` active voxels. The dense baseline runs
``conv3d`` (3x3x3, padding 1) on the bounding grid of those voxels. Single thread unless
``--threads`` says otherwise. Prints median wall times and their ratio.
"""

from __future__ import annotations

import argparse
import logging
import math
import statistics
import time
from collections.abc import Callable

import torch
import torch.nn.functional as F

from superflow.trainer.sparse import SparseTensor, VoxelSpec, submanifold_conv3d, voxelize
from superflow.trainer.sparse.kernel_map import submanifold_map
from superflow.trainer.sparse.tensor import KernelMapCache

logger = logging.getLogger("bench_sparse_conv")


def lidar_shell(beams: int = 32, azimuths: int = 2048, seed: int = 0) -> torch.Tensor:
    """(N, 3) float32 points of one synthetic sweep, sensor at 1.8 m above a flat ground."""
    gen = torch.Generator().manual_seed(seed)
    elevation = torch.deg2rad(torch.linspace(-30.0, 10.0, beams)).unsqueeze(1)
    azimuth = torch.linspace(-math.pi, math.pi, azimuths + 1)[:-1].unsqueeze(0)
    wall = 12.0 + 4.0 * torch.sin(3.0 * azimuth) + 2.0 * torch.cos(7.0 * azimuth)  # horizontal range
    ground = torch.where(elevation < 0, 1.8 / torch.tan(-elevation).clamp(min=1e-6), torch.tensor(math.inf))
    horizontal = torch.minimum(ground, wall.expand(beams, -1))
    horizontal = horizontal + 0.02 * torch.randn(horizontal.shape, generator=gen)
    x = horizontal * torch.cos(azimuth)
    y = horizontal * torch.sin(azimuth)
    z = (horizontal * torch.tan(elevation)).clamp(min=-1.8)
    return torch.stack([x, y, z], dim=-1).reshape(-1, 3)


def crop_to(coords: torch.Tensor, target: int) -> torch.Tensor:
    """Keep the voxels of the smallest centred square (in x, y) holding about ``target`` voxels."""
    radius = coords[:, 1:3].abs().amax(dim=1)
    if coords.shape[0] <= target:
        return coords
    limit = torch.kthvalue(radius, target).values
    return coords[radius <= limit]


def median_seconds(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up (allocator, oneDNN primitive selection)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--voxels", type=int, default=30_000)
    parser.add_argument("--channels", type=int, default=32)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--dense-max-cells", type=float, default=8e6, help="skip the dense baseline above this")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    points = lidar_shell(beams=64, azimuths=4096)
    vox = voxelize(points, points, torch.tensor([0, points.shape[0]]), VoxelSpec.cubic(0.1))
    coords = crop_to(vox.coords, args.voxels)
    coords[:, 1:] -= coords[:, 1:].min(dim=0).values  # origin of the bounding grid at 0
    grid = (coords[:, 1:].max(dim=0).values + 1).tolist()
    cells = grid[0] * grid[1] * grid[2]
    c = args.channels
    feats = torch.randn((coords.shape[0], c))
    weight = torch.randn((27, c, c)) / math.sqrt(27 * c)
    n = coords.shape[0]
    logger.info("points %d -> voxels %d (0.1 m), cropped to %d active voxels", points.shape[0], vox.coords.shape[0], n)
    logger.info("bounding grid %s = %.2f M cells, %.3f%% active", grid, cells / 1e6, 100.0 * n / cells)

    build = median_seconds(lambda: submanifold_map(coords, 3, KernelMapCache()), args.repeats)
    x = SparseTensor(feats, coords)
    kmap = submanifold_map(coords, 3, x.cache)
    pairs = n + sum(int(i.numel()) for _, i, _ in kmap.pairs)
    sparse = median_seconds(lambda: submanifold_conv3d(x, weight), args.repeats)
    logger.info("kernel map build (3x3x3): %.1f ms median; %d pairs (%.1f per voxel)", 1e3 * build, pairs, pairs / n)
    gflops = 2 * pairs * c * c / sparse / 1e9
    logger.info("sparse conv %d->%d, cached map: %.1f ms median (%.2f GFLOP/s useful)", c, c, 1e3 * sparse, gflops)

    if cells > args.dense_max_cells:
        logger.info("dense baseline skipped: %.1f M cells > --dense-max-cells", cells / 1e6)
        return
    dense_in = torch.zeros((1, c, *grid))
    dense_in[0, :, coords[:, 1], coords[:, 2], coords[:, 3]] = feats.T
    dense_w = weight.permute(2, 1, 0).reshape(c, c, 3, 3, 3).contiguous()
    with torch.no_grad():
        check = F.conv3d(dense_in, dense_w, padding=1)[0, :, coords[:, 1], coords[:, 2], coords[:, 3]].T
        error = (check - submanifold_conv3d(x, weight).features).abs().max().item()
    dense = median_seconds(lambda: F.conv3d(dense_in, dense_w, padding=1), args.repeats)
    logger.info("dense conv3d on the bounding grid: %.1f ms median", 1e3 * dense)
    logger.info("max |sparse - dense| at the active sites: %.1e", error)
    with_build = dense / (sparse + build)
    logger.info("ratio dense / sparse = %.1fx (sparse incl. map build: %.1fx)", dense / sparse, with_build)


if __name__ == "__main__":
    main()
