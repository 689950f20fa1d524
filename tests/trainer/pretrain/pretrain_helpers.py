"""Helpers of the pretraining tests: tiny configs, state comparison, fake embeddings."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import torch
import torch.nn.functional as F

from superflow.schemas.config import resolve_config
from superflow.trainer.pretrain.model import FrameEmbeddings, StepEmbeddings
from superflow.synth.semantic_shards import write_semantic_output
from superflow.trainer.settings import PretrainConfig

# A 1/8-width MinkUNet-18 on loader batches of 2 in the main process: fast enough for CPU tests.
TINY = (
    "model.backbone=minkunet18",
    "model.width_scale=0.125",
    "model.embed_dim=16",
    "data.batch_size=2",
    "data.num_workers=0",
    "data.shuffle_buffer=4",
    "run.progress=false",
    "run.log_every=1",
)


def tiny_config(*overrides: str) -> PretrainConfig:
    """`PretrainConfig` with `TINY` and then `overrides` applied."""
    return resolve_config(PretrainConfig, None, [*TINY, *overrides])


def write_tiny_semantic(root: Path) -> Path:
    """The `semantic_data` fixture's folder: 2 scenes x 6 keyframes, 120 points each, 2 sweeps, 6 semantic
    classes, E = 16."""
    return write_semantic_output(root, seed=0, shards=2, samples_per_shard=6, points_per_sample=120,
                                 sweeps=2, num_classes=6, feature_dim=16)


def tiny_args(*overrides: str) -> list[str]:
    """`TINY` plus `overrides` as CLI arguments."""
    return [*TINY, *overrides]


def states_close(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor], atol: float = 1e-6) -> list[str]:
    """Names of the entries of two state dicts that differ (empty when all are close)."""
    if a.keys() != b.keys():
        return sorted(set(a) ^ set(b))
    return [k for k in a if not torch.allclose(a[k].double(), b[k].double(), atol=atol, rtol=0)]


def frame(
    q: torch.Tensor,
    k: torch.Tensor,
    point_count: Sequence[int],
    pixel_count: Sequence[int],
    offsets: Sequence[int],
) -> FrameEmbeddings:
    """A `FrameEmbeddings` from explicit rows (normalised here)."""
    off = torch.tensor(offsets)
    sizes = torch.diff(off)
    return FrameEmbeddings(
        q=F.normalize(q, dim=1),
        point_count=torch.tensor(point_count),
        k=F.normalize(k, dim=1),
        pixel_count=torch.tensor(pixel_count),
        sample_index=torch.repeat_interleave(torch.arange(sizes.numel()), sizes),
        superpixel_offsets=off,
    )


def random_step(seed: int, *, samples: int = 2, classes: int = 4, dim: int = 8) -> StepEmbeddings:
    """Random embeddings of a step with three frames sharing one id space, and a dense cloud."""
    gen = torch.Generator().manual_seed(seed)
    m = samples * classes
    offsets = [classes * b for b in range(samples + 1)]

    def one() -> FrameEmbeddings:
        counts = torch.randint(0, 5, (m,), generator=gen).tolist()
        pixels = torch.randint(0, 3, (m,), generator=gen).tolist()
        return frame(torch.randn(m, dim, generator=gen), torch.randn(m, dim, generator=gen), counts, pixels, offsets)

    dense_q = F.normalize(torch.randn(m, dim, generator=gen), dim=1)
    dense_count = torch.randint(0, 5, (m,), generator=gen)
    return StepEmbeddings(one(), one(), one(), dense_q, dense_count)
