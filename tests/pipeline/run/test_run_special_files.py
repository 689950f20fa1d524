"""Special files in a dataset's place, end to end (issue 20.4): a camera JPEG replaced by a FIFO or by a
link to /dev/zero quarantines its sample with the file's name and kind (it used to hang the worker
forever, or read without limit); the run ends, and once the real files are back the same command gives
the clean run's output."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

from superflow.pipeline.datasets.catalog import adapter_entry, open_adapter
from superflow.pipeline.tools.validate import validate_output
from superflow.schemas import QUARANTINED_PREFIX
from tests.conftest import TinyWorld
from tests.pipeline.run.test_run_resume import cli_command
from tests.pipeline.run_helpers import assert_same_output, baseline_output, cli_args, frames_rows, keyframe_tokens

pytestmark = pytest.mark.slow


def _camera_image(world: TinyWorld, token: str, channel: str) -> Path:
    record = open_adapter(adapter_entry("nuscenes"), str(world.dataroot), world.version, num_sweeps=2).record(token)
    return next(c.image_path for c in record.cameras if c.channel == channel)


def _run(world: TinyWorld, out: Path) -> subprocess.CompletedProcess:
    """The CLI in its own process, so that a hang fails the test (timeout) instead of stalling it."""
    args = cli_args(world, out, scheduler="processes")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([*cli_command(), "--log-level", "WARNING", *args], capture_output=True, text=True,
                          timeout=240, env=env)


def test_a_fifo_or_dev_zero_in_a_jpegs_place_quarantines_its_sample_and_a_repair_resumes(
        tiny_world, tmp_path: Path, tmp_path_factory: pytest.TempPathFactory) -> None:
    root = tmp_path / "world"
    shutil.copytree(tiny_world.dataroot, root)
    world = TinyWorld(dataroot=root, version=tiny_world.version)
    tokens = keyframe_tokens(world)
    fifo, zero = _camera_image(world, tokens[0], "CAM_FRONT"), _camera_image(world, tokens[3], "CAM_BACK")
    originals = {path: path.read_bytes() for path in (fifo, zero)}
    fifo.unlink()
    os.mkfifo(fifo)
    zero.unlink()
    zero.symlink_to("/dev/zero")
    out = tmp_path / "out"
    result = _run(world, out)
    assert result.returncode == 1 and "Traceback" not in result.stderr, result.stderr[-3000:]
    rows = {row["sample_token"]: row for row in frames_rows(out)}
    assert rows[tokens[0]]["status"].startswith(QUARANTINED_PREFIX)
    assert f"image {fifo} is a FIFO (named pipe), not a regular file" in rows[tokens[0]]["status"]
    assert f"image {zero} is a character device, not a regular file" in rows[tokens[3]]["status"]
    assert [t for t, row in rows.items() if row["status"] == "ok"] == [tokens[1], tokens[2], tokens[4]]
    assert validate_output(out).ok

    for path, data in originals.items():
        path.unlink()
        path.write_bytes(data)
    again = _run(world, out)
    assert again.returncode == 0, again.stderr[-3000:]
    assert {row["status"] for row in frames_rows(out)} == {"ok"}
    assert_same_output(out, baseline_output(tmp_path_factory, tiny_world))
