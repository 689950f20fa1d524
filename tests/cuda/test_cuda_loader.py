"""The DDP split of the loader, its batches moved to the GPU whole."""

from __future__ import annotations

from pathlib import Path

from superflow.trainer.data.loader import build_loader
from tests.cuda.cuda_helpers import DEVICE, NEEDS_CUDA, tensors_of
from tests.trainer.pretrain.pretrain_helpers import tiny_config

pytestmark = NEEDS_CUDA


def test_two_ranks_split_the_samples_and_every_batch_lands_on_the_device(cuda_semantic_data: Path) -> None:
    config = tiny_config("data.num_workers=1")
    seen: list[set[str]] = []
    lengths = []
    for rank in (0, 1):
        loader = build_loader(cuda_semantic_data, config.data, seed=0, rank=rank, world_size=2)
        tokens: set[str] = set()
        for batch in loader:
            moved = batch.to(DEVICE)
            assert all(t.device.type == DEVICE.type for t in tensors_of(moved))
            assert moved.current.sparse.xyz.shape == batch.current.sparse.xyz.shape
            tokens.update(moved.current.sample_tokens)
        seen.append(tokens)
        lengths.append(len(loader))
    everything = {f"synth-{shard:04d}-{i:03d}" for shard in range(2) for i in range(6)}  # write_semantic_output's
    assert lengths[0] == lengths[1] == 3  # 12 samples, 2 ranks, batch 2
    assert len(seen[0]) == len(seen[1]) == 6 and not seen[0] & seen[1]
    assert seen[0] | seen[1] == everything
