"""Helpers of the teacher tests (a module of its own: a bare `conftest` import could hit another folder's)."""

from __future__ import annotations

import torch
from torch import nn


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
