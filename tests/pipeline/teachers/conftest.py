"""Shared fixtures of the teacher tests: one torch thread (the machine is shared) and seeded weights."""

from __future__ import annotations

import pytest
import torch
from torch import nn


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)


def randomise(module: nn.Module, seed: int) -> nn.Module:
    """Fill every parameter and BatchNorm buffer with seeded random values, so no weight is a default."""
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, tensor in module.state_dict().items():
            if name.endswith("num_batches_tracked"):
                continue
            values = torch.randn(tensor.shape, generator=generator) * 0.1
            if name.endswith("running_var"):
                values = values.abs() + 0.5
            tensor.copy_(values)
    return module.eval()
