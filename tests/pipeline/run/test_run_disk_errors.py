"""A full or read-only output disk gives one clear line (what, where, what to do), never a traceback and
never "This is a bug" (issue 12, item 5). The disk is simulated: tests run as root, where chmod binds
nothing, and a full disk cannot be made on demand."""

from __future__ import annotations

import errno
from pathlib import Path
from typing import Any

import pytest

from superflow.pipeline.run import outputs as outputs_module
from superflow.pipeline.run import preprocess as run_module
from superflow.pipeline.dag import store as store_module
from tests.pipeline.run_helpers import cli_args, invoke


def assert_one_clear_line(output: str, *parts: str) -> None:
    assert "Traceback" not in output and "This is a bug" not in output, output
    errors = [line for line in output.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1 and len(output.strip().splitlines()) == 1, output
    assert all(p in errors[0] for p in parts), errors[0]


def test_full_disk_while_storing_a_stage_output(tiny_world, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    real = store_module.atomic_write

    def full(path: Path, write: Any) -> None:
        if path.suffix == ".npz":
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        real(path, write)

    monkeypatch.setattr(store_module, "atomic_write", full)
    out = tmp_path / "out"
    result = invoke(cli_args(tiny_world, out))
    assert result.exit_code == 1
    assert_one_clear_line(result.output, "No space left on device", str(out / "work" / "stages"), "free some space")
    assert not (out / ".lock").exists()


def test_read_only_disk_inside_a_stage(tiny_world, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def read_only(path: Path, *args: object, **kwargs: object) -> None:
        raise OSError(errno.EROFS, "Read-only file system", str(path))

    monkeypatch.setattr(outputs_module, "write_group", read_only)  # the run's sink writes the shard
    out = tmp_path / "out"
    result = invoke(cli_args(tiny_world, out))
    assert result.exit_code == 1
    assert_one_clear_line(result.output, "stage 'write'", "Read-only file system", "shard-00000.zarr", "writable disk")


def test_unwritable_output_folder(tiny_world, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "out"

    def denied(config: object, path: Path) -> None:
        raise PermissionError(errno.EACCES, "Permission denied", str(path))

    monkeypatch.setattr(run_module, "save_resolved_config", denied)
    result = invoke(cli_args(tiny_world, out))
    assert result.exit_code == 1
    assert_one_clear_line(result.output, "Permission denied", str(out / "config.yaml"), "write permission")
    assert not (out / ".lock").exists()
