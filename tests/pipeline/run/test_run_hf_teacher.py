"""End to end on tiny_world with a Hugging Face teacher folder (`features.teacher.name=hf`): valid shards
carrying the teacher's name and width, and the folder's files in the fingerprint."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from tests.pipeline.run_helpers import actions, cli_args, frames_rows, invoke, read_shard, run_sync
from tests.pipeline.teachers.hf_helpers import save_folder, tiny_dinov2

from superflow.pipeline.tools.validate import validate_output
from superflow.schemas.errors import ConfigError


def _touch(path: Path) -> None:
    stat = path.stat()
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))


def test_pipeline_with_an_hf_teacher_folder(tiny_world, tmp_path: Path) -> None:
    folder = save_folder(tiny_dinov2(), tmp_path / "dinov2-tiny")
    teacher = ("features.teacher.name=hf", f"features.teacher.checkpoint={folder}")
    out = tmp_path / "out"
    result = run_sync(tiny_world, out, *teacher, keep_intermediates=True)  # kept: the rerun reuses calibrate, project
    assert result.summary.ok and result.frames_written, result.summary.format()
    report = validate_output(out)
    assert report.ok, report.format()
    rows = frames_rows(out)
    assert {r["teacher"] for r in rows} == {"hf:dinov2-tiny"}
    arrays, attrs = read_shard(out / rows[0]["shard"])
    assert attrs["feature_dim"] == 32  # the folder's hidden_size, not the demo teacher's 64
    pooled = arrays["features/pooled"]
    assert pooled.shape[1] == 32 and np.isfinite(pooled).all() and np.abs(pooled).max() > 0

    assert set(actions(run_sync(tiny_world, out, *teacher, keep_intermediates=True).summary).values()) == {"current"}
    _touch(folder / "model.safetensors")  # a re-exported model: the stages that ran the teacher run again
    rerun = run_sync(tiny_world, out, *teacher, keep_intermediates=True)
    assert actions(rerun.summary) == {
        "calibrate": "current", "neighbours": "current", "project": "current",
        "superpixels": "run", "unify": "run", "sweeps": "run", "features": "run", "write": "run",
    }
    np.testing.assert_array_equal(read_shard(out / frames_rows(out)[0]["shard"])[0]["features/pooled"], pooled)


def test_preflight_refuses_an_uncached_hub_id_before_any_work(tiny_world, tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    import huggingface_hub.constants

    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(tmp_path / "empty-cache"))
    with pytest.raises(ConfigError, match=r"'facebook/dinov2-small' is not in the local Hugging Face cache"):
        run_sync(tiny_world, tmp_path / "out", "features.teacher.name=hf",
                 "features.teacher.checkpoint=facebook/dinov2-small")
    assert not (tmp_path / "out" / "frames.parquet").exists()


def test_a_teacher_with_nan_weights_stops_the_run_naming_its_file(tiny_world, tmp_path: Path) -> None:
    from safetensors.torch import load_file, save_file

    folder = save_folder(tiny_dinov2(), tmp_path / "dinov2-tiny")
    weights = folder / "model.safetensors"
    good = weights.read_bytes()
    state = load_file(str(weights))
    state[sorted(state)[0]].view(-1)[0] = float("nan")
    save_file(state, str(weights), metadata={"format": "pt"})
    teacher = ("features.teacher.name=hf", f"features.teacher.checkpoint={folder}")
    out = tmp_path / "out"
    result = invoke(cli_args(tiny_world, out, *teacher))
    assert result.exit_code == 1 and "Traceback" not in result.output, result.output
    assert "its input 'teacher' is unusable: CheckpointError" in result.output and "holds 1 NaN" in result.output
    assert str(weights) in result.output
    assert not (out / "frames.parquet").exists()  # the run stopped: no sample was blamed for the model
    weights.write_bytes(good)  # the repaired file: picked up by the same command
    assert run_sync(tiny_world, out, *teacher).summary.ok
