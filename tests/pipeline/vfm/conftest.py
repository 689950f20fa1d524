"""Tiny random-init exports, made once per test session through the CLI (export is CPU heavy)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from click.testing import CliRunner

from superflow.cli import pipeline_main as main

torch.set_num_threads(1)

SEGFORMER_SIZE = (64, 128)
CLIPSEG_SIZE = (64, 64)


def export_cli(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(main, ["--log-level", "WARNING", "export-vfm", *args], catch_exceptions=False)
    return result.exit_code, result.output


@pytest.fixture(scope="session")
def segformer_export(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """(tiny random-init SegFormer at 64x128, seed 0, the command's output)."""
    out = tmp_path_factory.mktemp("vfm_segformer") / "segformer.onnx"
    code, output = export_cli("--arch", "segformer", "--random-init", "--tiny", "--input-size", "64x128",
                              "--out", str(out))
    assert code == 0, output
    return out, output


@pytest.fixture(scope="session")
def clipseg_export(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """(tiny random-init CLIPSeg at 64x64, seed 3, the command's output)."""
    out = tmp_path_factory.mktemp("vfm_clipseg") / "clipseg.onnx"
    code, output = export_cli("--arch", "clipseg", "--random-init", "--tiny", "--seed", "3", "--input-size", "64x64",
                              "--out", str(out))
    assert code == 0, output
    return out, output
