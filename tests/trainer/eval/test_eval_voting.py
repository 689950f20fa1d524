"""Temporal voting (Algorithm 1) against a literal brute-force transcription of the pseudo-code."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import torch

from superflow.schemas.errors import ConfigError
from superflow.trainer.errors import TrainerError
from superflow.trainer.eval.neighbours import nearest_within_radius
from superflow.trainer.eval.voting import temporal_voting, to_global

torch.set_num_threads(1)


def algorithm_1(
    probs_t: np.ndarray,
    xyz_t: np.ndarray,
    probs_prev: np.ndarray | None,
    xyz_prev: np.ndarray | None,
    probs_next: np.ndarray | None,
    xyz_next: np.ndarray | None,
    sigma: float,
) -> np.ndarray:
    """Lines 5-16 of Algorithm 1, loop by loop (missing frames: no neighbour)."""
    out = probs_t.copy()
    for i in range(xyz_t.shape[0]):
        n = 1
        for probs, xyz in ((probs_prev, xyz_prev), (probs_next, xyz_next)):
            if xyz is None or xyz.shape[0] == 0:
                continue
            distances = np.linalg.norm(xyz_t[i] - xyz, axis=1)
            j = int(np.argmin(distances))
            if distances[j] < sigma:
                out[i] = out[i] + probs[j]
                n += 1
        out[i] = out[i] / n
    return out


def random_frame(rng: np.random.Generator, n: int, classes: int, scale: float) -> tuple[np.ndarray, np.ndarray]:
    logits = rng.standard_normal((n, classes))
    probs = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
    return probs, rng.uniform(-scale, scale, (n, 3)) + 1000.0  # global coordinates far from 0


@pytest.mark.parametrize("sigma", [0.0, 0.05, 0.3, 1.0, 3.0, 1e6, math.inf])
def test_matches_algorithm_1(sigma: float) -> None:
    rng = np.random.default_rng(int(sigma * 10) % 97 if math.isfinite(sigma) else 5)
    probs_t, xyz_t = random_frame(rng, 300, 5, 4.0)
    probs_p, xyz_p = random_frame(rng, 250, 5, 4.0)
    probs_n, xyz_n = random_frame(rng, 280, 5, 4.0)
    # Clustered points too, so that some cells hold many candidates (the finer-grid path).
    xyz_p[:100] = xyz_t[:100] + rng.normal(0, 0.02, (100, 3))
    expected = algorithm_1(probs_t, xyz_t, probs_p, xyz_p, probs_n, xyz_n, sigma)
    result = temporal_voting(
        probs_t=probs_t, xyz_t=xyz_t, probs_prev=probs_p, xyz_prev=xyz_p, probs_next=probs_n, xyz_next=xyz_n, sigma=sigma
    )
    assert np.allclose(result.probs, expected, atol=1e-12)
    assert np.array_equal(result.labels, expected.argmax(axis=1))
    assert np.allclose(result.probs.sum(axis=1), 1.0)
    if sigma == 0.0:
        assert (result.votes == 1).all()
    if sigma >= 1e6:
        assert (result.votes == 3).all()


def test_nearest_matches_brute_force_on_dense_clusters() -> None:
    rng = np.random.default_rng(3)
    # Dense blobs (many points per cell) plus sparse outliers: the multi-level path and its fallback.
    centres = rng.uniform(-20, 20, (5, 3))
    ref = np.concatenate([c + rng.normal(0, 0.05, (300, 3)) for c in centres] + [rng.uniform(-20, 20, (200, 3))])
    query = np.concatenate([c + rng.normal(0, 0.3, (100, 3)) for c in centres] + [rng.uniform(-20, 20, (100, 3))])
    distances = np.linalg.norm(query[:, None, :] - ref[None, :, :], axis=2)
    for radius in (0.01, 0.2, 1.5, 10.0, math.inf):
        index, dist = nearest_within_radius(query, ref, radius)
        best = distances.min(axis=1)
        hit = best < radius
        assert np.array_equal(index >= 0, hit)
        assert np.allclose(dist[hit], best[hit])
        assert np.array_equal(index[hit], distances.argmin(axis=1)[hit])
        assert np.isinf(dist[~hit]).all()


def test_nearest_with_duplicate_points() -> None:
    rng = np.random.default_rng(6)
    same = np.zeros((400, 3))
    index, dist = nearest_within_radius(same[:50], same, 0.1)
    assert (dist == 0).all() and (index >= 0).all()
    # A clump of identical points inside a spread cloud: the finer grids cannot split it, and stop.
    ref = np.concatenate([np.full((500, 3), 2.0), rng.uniform(-10, 10, (300, 3))])
    query = np.concatenate([np.full((20, 3), 2.0) + 1e-4, rng.uniform(-10, 10, (50, 3))])
    index, dist = nearest_within_radius(query, ref, 1.0)
    best = np.linalg.norm(query[:, None] - ref[None], axis=2).min(axis=1)
    assert np.array_equal(index >= 0, best < 1.0)
    assert np.allclose(dist[best < 1.0], best[best < 1.0])


def test_missing_and_empty_neighbour_frames() -> None:
    rng = np.random.default_rng(1)
    probs_t, xyz_t = random_frame(rng, 50, 4, 2.0)
    probs_n, xyz_n = random_frame(rng, 60, 4, 2.0)
    only_next = temporal_voting(probs_t=probs_t, xyz_t=xyz_t, probs_next=probs_n, xyz_next=xyz_n, sigma=0.5)
    assert np.allclose(only_next.probs, algorithm_1(probs_t, xyz_t, None, None, probs_n, xyz_n, 0.5))
    alone = temporal_voting(probs_t=probs_t, xyz_t=xyz_t, sigma=0.5)
    assert np.array_equal(alone.probs, probs_t) and (alone.votes == 1).all()
    empty = temporal_voting(
        probs_t=probs_t, xyz_t=xyz_t, probs_prev=np.zeros((0, 4)), xyz_prev=np.zeros((0, 3)), sigma=10.0
    )
    assert np.array_equal(empty.probs, probs_t)
    no_points = temporal_voting(
        probs_t=np.zeros((0, 4)), xyz_t=np.zeros((0, 3)), probs_prev=probs_n, xyz_prev=xyz_n, sigma=1.0
    )
    assert no_points.probs.shape == (0, 4) and no_points.labels.shape == (0,)


def test_torch_probabilities_keep_type_and_dtype() -> None:
    rng = np.random.default_rng(2)
    probs_t, xyz_t = random_frame(rng, 80, 3, 1.0)
    probs_p, xyz_p = random_frame(rng, 90, 3, 1.0)
    result = temporal_voting(
        probs_t=torch.from_numpy(probs_t).float(), xyz_t=xyz_t,
        probs_prev=torch.from_numpy(probs_p).float(), xyz_prev=xyz_p, sigma=0.3,
    )
    assert isinstance(result.probs, torch.Tensor) and result.probs.dtype == torch.float32
    expected = algorithm_1(probs_t, xyz_t, probs_p, xyz_p, None, None, 0.3)
    assert np.allclose(result.probs.numpy(), expected, atol=1e-6)
    assert torch.equal(result.labels, result.probs.argmax(dim=1))


def test_to_global_applies_the_rigid_transform() -> None:
    angle = 0.3
    global_from_lidar = np.eye(4)
    global_from_lidar[:2, :2] = [[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]]
    global_from_lidar[:3, 3] = [400.0, 1200.0, 1.8]
    points = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, -1.0]], dtype=np.float32)
    moved = to_global(points, global_from_lidar)
    assert moved.dtype == np.float64
    assert np.allclose(moved[0], [400.0 + math.cos(angle), 1200.0 + math.sin(angle), 1.8])
    back = np.linalg.inv(global_from_lidar)
    assert np.allclose(to_global(moved, back), points)
    with pytest.raises(TrainerError):
        to_global(points, np.ones((4, 4)))


def test_same_scene_in_two_frames_votes_through_the_global_frame() -> None:
    # One static scene seen from two poses: in the global frame every point finds its twin.
    rng = np.random.default_rng(4)
    scene = rng.uniform(-30, 30, (500, 3))
    pose_t, pose_p = np.eye(4), np.eye(4)
    pose_t[:3, 3] = [100.0, 50.0, 0.0]
    pose_p[:3, 3] = [98.0, 50.5, 0.0]
    lidar_t = to_global(scene, np.linalg.inv(pose_t))
    lidar_p = to_global(scene, np.linalg.inv(pose_p))
    probs_t = np.tile([0.6, 0.4], (500, 1))
    probs_p = np.tile([0.0, 1.0], (500, 1))
    result = temporal_voting(
        probs_t=probs_t, xyz_t=to_global(lidar_t, pose_t), probs_prev=probs_p, xyz_prev=to_global(lidar_p, pose_p),
        sigma=0.01,
    )
    assert (result.votes == 2).all() and (result.labels == 1).all()


def test_bad_arguments_raise() -> None:
    probs, xyz = np.ones((3, 2)) / 2, np.zeros((3, 3))
    with pytest.raises(TrainerError, match="both"):
        temporal_voting(probs_t=probs, xyz_t=xyz, probs_prev=probs, sigma=1.0)
    with pytest.raises(TrainerError):
        temporal_voting(probs_t=probs, xyz_t=np.zeros((4, 3)), sigma=1.0)
    with pytest.raises(TrainerError):
        temporal_voting(probs_t=probs, xyz_t=xyz, probs_prev=np.ones((3, 5)), xyz_prev=xyz, sigma=1.0)
    with pytest.raises(ConfigError):
        temporal_voting(probs_t=probs, xyz_t=xyz, sigma=-1.0)
    with pytest.raises(TrainerError, match="float probabilities"):
        temporal_voting(probs_t=np.ones((3, 2), dtype=np.int64), xyz_t=xyz, sigma=1.0)
    with pytest.raises(TrainerError, match="NaN"):
        nearest_within_radius(np.full((2, 3), np.nan), xyz, 1.0)


def lidar_like_scan(rng: np.random.Generator, shift: tuple[float, float, float]) -> np.ndarray:
    """~35k points of a 32-beam spinning LiDAR: dense ground rings near the car, sparse far away."""
    elevation = np.deg2rad(np.linspace(-30.0, 10.0, 32))[:, None]
    azimuth = np.linspace(-np.pi, np.pi, 1085, endpoint=False)[None, :]
    ground = np.minimum(1.8 / np.tan(np.maximum(-elevation, 1e-3)), 80.0)
    radius = np.where(elevation < 0, ground, 20.0 + 30.0 * rng.random((32, 1085))) * (1 + 0.01 * rng.standard_normal((32, 1085)))
    xyz = np.stack(np.broadcast_arrays(radius * np.cos(elevation) * np.cos(azimuth),
                                       radius * np.cos(elevation) * np.sin(azimuth),
                                       radius * np.sin(elevation)), axis=-1).reshape(-1, 3)
    return xyz + np.asarray(shift) + 0.02 * rng.standard_normal(xyz.shape)


def test_35k_by_35k_runs_well_under_a_second() -> None:
    rng = np.random.default_rng(0)
    xyz_t = lidar_like_scan(rng, (0.0, 0.0, 0.0)) + 1500.0
    xyz_p = lidar_like_scan(rng, (0.4, 0.1, 0.0)) + 1500.0
    probs = np.full((xyz_t.shape[0], 17), 1 / 17, dtype=np.float32)
    nearest_within_radius(xyz_t[:100], xyz_p[:100], 0.5)  # warm caches
    for sigma in (0.2, 1.0):
        # CPU time of this process, not wall time: the shared cores are often busy with other jobs.
        start = time.process_time()
        temporal_voting(probs_t=probs, xyz_t=xyz_t, probs_prev=probs[: xyz_p.shape[0]], xyz_prev=xyz_p, sigma=sigma)
        elapsed = time.process_time() - start
        # Measured 0.06 s (sigma 0.2) and 0.14 s (sigma 1.0) of CPU time on one core.
        assert elapsed < 1.0, f"{xyz_t.shape[0]} x {xyz_p.shape[0]} voting took {elapsed:.2f} s at sigma {sigma}"
