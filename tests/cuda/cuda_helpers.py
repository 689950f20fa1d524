"""Shared by the CUDA tests: the skip marks, a recursive tensor walk, a seeded tiny model."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterator
from typing import Any

import pytest
import torch

CUDA = torch.cuda.is_available()
# SUPERFLOW_CUDA_TESTS_ON=cpu runs these tests on the CPU instead (gloo for NCCL, the CPU execution
# provider for CUDA's, CPU autocast): the dry run of benchmarks/device_check.sh uses it so the tests'
# own logic is known to work before a GPU sees them. Without a GPU and without it, they are skipped.
STAND_IN = os.environ.get("SUPERFLOW_CUDA_TESTS_ON", "") == "cpu"
DEVICE = torch.device("cuda" if CUDA and not STAND_IN else "cpu")
# Every test module here sets `pytestmark = NEEDS_CUDA`: `pytest -m cuda` selects them, and without a
# GPU they are skipped before any fixture runs, so the CPU suite and CI pay nothing for them.
NEEDS_CUDA = [
    pytest.mark.cuda,
    pytest.mark.skipif(not (CUDA or STAND_IN), reason="needs a CUDA GPU (benchmarks/device_check.sh runs these on one)"),
]


def tensors_of(obj: Any) -> Iterator[torch.Tensor]:
    """Every tensor inside nested dataclasses, lists, tuples and dicts."""
    if isinstance(obj, torch.Tensor):
        yield obj
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            yield from tensors_of(getattr(obj, f.name))
    elif isinstance(obj, (list, tuple)):
        for item in obj:
            yield from tensors_of(item)
    elif isinstance(obj, dict):
        for item in obj.values():
            yield from tensors_of(item)


def stand_in_amp(mode: str, device: torch.device) -> Any:
    """`build.amp_setup` on CUDA; on the CPU stand-in the same `Amp` built by hand (CPU autocast)."""
    from superflow.trainer.pretrain.build import Amp, amp_setup

    if device.type == "cuda" or mode == "off":
        return amp_setup(mode, device)
    dtype = torch.bfloat16 if mode == "bf16" else torch.float16
    return Amp(dtype, torch.amp.GradScaler("cpu") if mode == "fp16" else None, "cpu")
