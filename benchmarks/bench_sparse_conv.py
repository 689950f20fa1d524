"""Pure-torch submanifold sparse conv vs spconv's SubMConv3d and dense conv3d on a synthetic LiDAR-like
voxel set.

Usage::

    .venv/bin/python benchmarks/bench_sparse_conv.py [--voxels 30000] [--channels 32] [--repeats 5] [--threads 1]

The scene is a spinning-LiDAR shell (beams hitting a ground plane and a wavy wall around the sensor),
voxelised at 0.1 m and cropped to about ``--voxels`` active voxels. On those voxels it times, forward
only, with the same features and weights:

* ours: `submanifold_conv3d` (3x3x3) with a cached kernel map, and the map's build;
* spconv (optional, only if the ``spconv`` 2.x package imports; it is no dependency of the project:
  ``.venv/bin/pip install spconv==2.3.8 torch==<the pinned torch>``): ``SubMConv3d`` with its indice
  pairs cached under an ``indice_key``, and with the pairs built inside the call. Always one thread
  (its CPU build gives wrong results with more); forward only, since its backward needs CUDA. Our
  weight is copied into its ``(C_out, k, k, k, C_in)`` layout and the outputs are compared at the
  active sites (parity check);
* dense: ``conv3d`` (3x3x3, padding 1) on the bounding grid of the voxels.

Single thread unless ``--threads`` says otherwise (for ours and dense; spconv stays at one). Prints
median wall (and, for ours and spconv, timed in turn, CPU) times, ratios ours / spconv and dense / ours,
and the parity errors.

``--device cuda`` runs ours (map build included) and the dense ``conv3d`` (cuDNN) on the GPU, each call
followed by ``torch.cuda.synchronize``; spconv is then not run (its layout check is CPU-only here).
``--json FILE`` also writes the figures to FILE (benchmarks/device_check.sh collects them).
"""

from __future__ import annotations

import os

# One thread for OpenMP before torch / spconv create their pools: spconv 2.3.8's CPU kernels give
# wrong results with more than one. `--threads` still sets torch's own count for ours and dense.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

from superflow.trainer.sparse.functional import submanifold_conv3d  # noqa: E402
from superflow.trainer.sparse.kernel_map import submanifold_map  # noqa: E402
from superflow.trainer.sparse.tensor import KernelMapCache, SparseTensor  # noqa: E402
from superflow.trainer.sparse.voxelize import VoxelSpec, voxelize  # noqa: E402

logger = logging.getLogger("bench_sparse_conv")


def import_spconv() -> tuple[Any, str]:
    """``(spconv.pytorch module, version)`` or ``(None, reason)``; spconv is strictly optional."""
    try:
        import spconv
        import spconv.pytorch as spconv_torch
    except Exception as exc:  # ImportError, or a broken native library (OSError, RuntimeError)
        return None, f"{type(exc).__name__}: {exc}"
    return spconv_torch, str(getattr(spconv, "__version__", "?"))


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


def interleaved_medians(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, tuple[float, float]]:
    """``{name: (median wall s, median CPU s)}``, the functions called in turn within each repeat.

    Alternating the contenders spreads the shared machine's slow spells over all of them instead of
    penalising whichever block ran during one; CPU time (the process's, one thread) is also reported
    as it is less stretched by other jobs than the wall clock.
    """
    for fn in fns.values():
        fn()  # warm-up
    wall: dict[str, list[float]] = {name: [] for name in fns}
    cpu: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            start_cpu, start = time.process_time(), time.perf_counter()
            fn()
            wall[name].append(time.perf_counter() - start)
            cpu[name].append(time.process_time() - start_cpu)
    return {name: (statistics.median(wall[name]), statistics.median(cpu[name])) for name in fns}


def to_spconv_weight(weight: torch.Tensor, kernel_size: int) -> torch.Tensor:
    """Our ``(k**3, C_in, C_out)`` weight in spconv 2.x's ``(C_out, k, k, k, C_in)`` layout.

    Both are cross-correlations over the same flattening: output site ``c`` reads input ``c + d`` with
    ``d = (i, j, l) - k // 2``, our index ``(i * k + j) * k + l`` being spconv's ``[:, i, j, l, :]``
    when the spatial axes are passed in the same order (no flip). `spconv_layout_check` verifies this
    on the installed version with single active voxels and one-hot weights.
    """
    k = kernel_size
    c_in, c_out = weight.shape[1], weight.shape[2]
    return weight.reshape(k, k, k, c_in, c_out).permute(4, 0, 1, 2, 3).contiguous()


def spconv_layout_check(spconv_torch: Any) -> str | None:
    """Probe the installed spconv's weight layout and offset convention; ``None`` if they match ours.

    One input voxel carries features ``(1, 10)`` at the centre of a 3x3x3 block of active sites; a
    one-hot spconv weight then lights exactly one (site, output channel), which tells the kernel
    offset, the output channel and (by the value) the input channel of that weight entry.
    """
    c_in, c_out, k = 2, 3, 3
    conv = spconv_torch.SubMConv3d(c_in, c_out, k, bias=False)
    if tuple(conv.weight.shape) != (c_out, k, k, k, c_in):
        return f"weight shape {tuple(conv.weight.shape)}, expected (C_out, k, k, k, C_in) = {(c_out, k, k, k, c_in)}"
    centre = torch.tensor([5, 6, 7])
    grid = torch.tensor([[i, j, l] for i in range(k) for j in range(k) for l in range(k)]) - k // 2
    coords = torch.cat([torch.zeros(k**3, 1, dtype=torch.int64), centre + grid], dim=1).int()
    feats = torch.zeros(k**3, c_in)
    feats[k**3 // 2] = torch.tensor([1.0, 10.0])
    x = spconv_torch.SparseConvTensor(feats, coords, [16, 16, 16], 1)
    with torch.no_grad():
        for co in range(c_out):
            for flat in range(k**3):
                i, j, l = flat // (k * k), (flat // k) % k, flat % k
                for ci in range(c_in):
                    conv.weight.zero_()
                    conv.weight[co, i, j, l, ci] = 1.0
                    out = conv(x)
                    lit = (out.features != 0).nonzero()
                    if lit.shape[0] != 1:
                        return f"one-hot entry {(co, i, j, l, ci)} lit {lit.shape[0]} outputs"
                    row, got_co = lit[0].tolist()
                    site = out.indices[row, 1:].long() - centre
                    # Ours: the output at site reads the centre input at site + d, i.e. site = -d.
                    want_site = -grid[flat]
                    got_ci = 0 if out.features[row, got_co].item() == 1.0 else 1
                    if got_co != co or got_ci != ci or not torch.equal(site, want_site):
                        return (
                            f"entry {(co, i, j, l, ci)} -> site {site.tolist()} co {got_co} ci {got_ci}; "
                            f"ours would give site {want_site.tolist()} co {co} ci {ci}"
                        )
    return None


def sort_by_site(coords: torch.Tensor) -> torch.Tensor:
    """Row order sorting ``(M, 4)`` non-negative int coordinates by (batch, x, y, z)."""
    c = coords.long()
    span = c.amax(dim=0) + 1
    key = ((c[:, 0] * span[1] + c[:, 1]) * span[2] + c[:, 2]) * span[3] + c[:, 3]
    return torch.argsort(key)


def prepare_spconv(
    spconv_torch: Any, coords: torch.Tensor, feats: torch.Tensor, weight: torch.Tensor, grid: list[int],
    ours: torch.Tensor,
) -> tuple[dict[str, Callable[[], object]], dict[str, float]]:
    """spconv's SubMConv3d on our data and weight: ``(callables to time, parity figures)``.

    The callables run forward under ``no_grad`` (its CPU backward needs CUDA): ``spconv`` with the
    indice pairs cached under an ``indice_key`` (as ours with its cached kernel map), and
    ``spconv+build`` on a fresh tensor, which builds the pairs inside the call. Run them with torch at
    one thread.
    """
    c_in, c_out = weight.shape[1], weight.shape[2]
    conv = spconv_torch.SubMConv3d(c_in, c_out, 3, bias=False, indice_key="bench")
    with torch.no_grad():
        conv.weight.copy_(to_spconv_weight(weight, 3))
    fresh = spconv_torch.SparseConvTensor(feats, coords.int().contiguous(), grid, 1)
    with torch.no_grad():
        first = conv(fresh)  # builds the indice pairs and keeps them in first.indice_dict
        cached = first.replace_feature(feats)  # same sites, pairs found under "bench"
        out = conv(cached)
    # Parity at the active sites, matched by coordinate (not by row order).
    mine = ours[sort_by_site(coords)]
    theirs = out.features[sort_by_site(out.indices)]
    theirs_fresh = first.features[sort_by_site(first.indices)]
    if theirs.shape != mine.shape:
        raise RuntimeError(f"spconv returned {tuple(theirs.shape)} rows, ours {tuple(mine.shape)}")
    parity = {
        "diff": (theirs - mine).abs().max().item(),
        "diff_fresh": (theirs_fresh - mine).abs().max().item(),
        "scale": mine.abs().max().item(),
    }

    def run_cached() -> object:
        with torch.no_grad():
            return conv(cached)

    def run_fresh() -> object:
        with torch.no_grad():
            return conv(fresh)

    return {"spconv": run_cached, "spconv+build": run_fresh}, parity


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--voxels", type=int, default=30_000)
    parser.add_argument("--channels", type=int, default=32)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1, help="torch threads for ours and dense (spconv: 1)")
    parser.add_argument("--dense-max-cells", type=float, default=8e6, help="skip the dense baseline above this")
    parser.add_argument("--no-spconv", action="store_true", help="skip spconv even where it is installed")
    parser.add_argument("--device", default="cpu", help="cpu or cuda (ours and dense; spconv only on cpu)")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures to this JSON file")
    parser.add_argument("--azimuths", type=int, default=4096, help="synthetic scan columns (64 beams)")
    args = parser.parse_args()
    device = torch.device(args.device)
    if device.type == "cuda":
        args.no_spconv = True
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    points = lidar_shell(beams=64, azimuths=args.azimuths)
    vox = voxelize(points, points, torch.tensor([0, points.shape[0]]), VoxelSpec.cubic(0.1))
    coords = crop_to(vox.coords, args.voxels)
    coords[:, 1:] -= coords[:, 1:].min(dim=0).values  # origin of the bounding grid at 0
    grid = (coords[:, 1:].max(dim=0).values + 1).tolist()
    cells = grid[0] * grid[1] * grid[2]
    c = args.channels
    feats = torch.randn((coords.shape[0], c))
    weight = torch.randn((27, c, c)) / math.sqrt(27 * c)
    coords, feats, weight = coords.to(device), feats.to(device), weight.to(device)
    n = coords.shape[0]
    logger.info("points %d -> voxels %d (0.1 m), cropped to %d active voxels", points.shape[0], vox.coords.shape[0], n)
    logger.info("bounding grid %s = %.2f M cells, %.3f%% active", grid, cells / 1e6, 100.0 * n / cells)
    logger.info("threads: ours and dense %d, spconv 1; all timings forward only, no grad; %d repeats", args.threads, args.repeats)

    build = median_seconds(synced(lambda: submanifold_map(coords, 3, KernelMapCache()), device), args.repeats)
    x = SparseTensor(feats, coords)
    kmap = submanifold_map(coords, 3, x.cache)
    pairs = n + sum(int(i.numel()) for _, i, _ in kmap.pairs)
    ours = submanifold_conv3d(x, weight).features
    logger.info("kernel map build (3x3x3): %.1f ms median; %d pairs (%.1f per voxel)", 1e3 * build, pairs, pairs / n)

    contenders: dict[str, Callable[[], object]] = {"ours": synced(lambda: submanifold_conv3d(x, weight), device)}
    parity: dict[str, float] | None = None
    version = ""
    if args.no_spconv:
        logger.info("spconv skipped (--no-spconv)")
    else:
        spconv_torch, version = import_spconv()
        if spconv_torch is None:
            logger.info("spconv not available: %s", version)
        else:
            try:
                torch.set_num_threads(1)
                mismatch = spconv_layout_check(spconv_torch)
                if mismatch is not None:
                    raise RuntimeError(f"weight layout / offset convention differs from ours: {mismatch}")
                spconv_fns, parity = prepare_spconv(spconv_torch, coords, feats, weight, grid, ours)
                contenders.update(spconv_fns)
            except Exception as exc:  # a broken install must not stop the rest of the benchmark
                logger.info("spconv not available: %s %s: %s", version, type(exc).__name__, exc)
            finally:
                torch.set_num_threads(args.threads)
    if args.threads != 1 and len(contenders) > 1:
        # spconv must run at one thread; timing it in turn with ours would need switching per call.
        timed = interleaved_medians({"ours": contenders.pop("ours")}, args.repeats)
        torch.set_num_threads(1)
        timed.update(interleaved_medians(contenders, args.repeats))
        torch.set_num_threads(args.threads)
    else:
        timed = interleaved_medians(contenders, args.repeats)
    sparse, sparse_cpu = timed["ours"]
    gflops = 2 * pairs * c * c / sparse / 1e9
    logger.info(
        "ours: sparse conv %d->%d, cached map: %.1f ms median wall, %.1f ms CPU (%.2f GFLOP/s useful)",
        c, c, 1e3 * sparse, 1e3 * sparse_cpu, gflops,
    )
    if parity is not None:
        (sp_wall, sp_cpu), (spb_wall, spb_cpu) = timed["spconv"], timed["spconv+build"]
        logger.info("spconv %s SubMConv3d (1 thread, forward only: its CPU backward needs CUDA); layout check passed", version)
        logger.info("spconv: cached indice pairs %.1f ms median wall, %.1f ms CPU", 1e3 * sp_wall, 1e3 * sp_cpu)
        logger.info("spconv: pairs built in the call %.1f ms median wall, %.1f ms CPU", 1e3 * spb_wall, 1e3 * spb_cpu)
        logger.info(
            "max |spconv - ours| at the active sites: %.1e (pairs built in the call: %.1e; max |ours| %.2f)",
            parity["diff"], parity["diff_fresh"], parity["scale"],
        )

    dense: float | None = None
    if cells > args.dense_max_cells:
        logger.info("dense baseline skipped: %.1f M cells > --dense-max-cells", cells / 1e6)
    else:
        dense_in = torch.zeros((1, c, *grid), device=device)
        dense_in[0, :, coords[:, 1], coords[:, 2], coords[:, 3]] = feats.T
        dense_w = weight.permute(2, 1, 0).reshape(c, c, 3, 3, 3).contiguous()
        with torch.no_grad():
            check = F.conv3d(dense_in, dense_w, padding=1)[0, :, coords[:, 1], coords[:, 2], coords[:, 3]].T
            error = (check - ours).abs().max().item()
        with torch.no_grad():
            dense = median_seconds(synced(lambda: F.conv3d(dense_in, dense_w, padding=1), device), args.repeats)
        logger.info("dense conv3d on the bounding grid: %.1f ms median", 1e3 * dense)
        logger.info("max |ours - dense| at the active sites: %.1e", error)

    logger.info("--- ratios of medians ---")
    if parity is not None:
        (sp_wall, sp_cpu), (spb_wall, _) = timed["spconv"], timed["spconv+build"]
        logger.info(
            "ours / spconv = %.2f wall, %.2f CPU (cached maps, forward); incl. map build: %.2f wall",
            sparse / sp_wall, sparse_cpu / sp_cpu, (sparse + build) / spb_wall,
        )
    if dense is not None:
        logger.info("dense / ours = %.1fx (ours incl. map build: %.1fx)", dense / sparse, dense / (sparse + build))
    if args.json is not None:
        figures = {
            "device": str(device) if device.type != "cuda" else f"{device} ({torch.cuda.get_device_name(device)})",
            "voxels": n, "channels": c, "grid_cells": cells, "pairs_per_voxel": pairs / n,
            "map_build_ms": 1e3 * build, "sparse_ms": 1e3 * sparse, "dense_ms": None if dense is None else 1e3 * dense,
            "dense_over_sparse": None if dense is None else dense / sparse,
            "dense_over_sparse_with_build": None if dense is None else dense / (sparse + build),
            "max_abs_error_vs_dense": None if dense is None else error,
        }
        args.json.write_text(json.dumps(figures, indent=2) + "\n")


def synced(fn: Callable[[], object], device: torch.device) -> Callable[[], object]:
    """``fn`` followed by a CUDA synchronize on a GPU, so wall times cover the kernels' work."""
    if device.type != "cuda":
        return fn

    def run() -> object:
        out = fn()
        torch.cuda.synchronize(device)
        return out

    return run


if __name__ == "__main__":
    main()
