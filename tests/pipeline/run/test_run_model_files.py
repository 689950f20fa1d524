"""Bad values in model files, end to end on the tiny world (issue 20.3): a superpixel sidecar with a NaN
std or a mean of 1e308, a teacher whose weights are NaN or 1e30, a stored clusters fit of NaN or 3e38
centres. Before the checks each gave garbage shards (one class per image, NaN or all-zero features, an
all-zero class map) and exit 0. Now a bad model file stops the run in one line naming the file and the
fix, with no frames or shards written and no sample blamed; the repaired file is picked up by the same
command. A damaged clusters fit is the run's own output: it is refitted, giving the clean run's shards."""

from __future__ import annotations

import dataclasses
import json
import logging
import shutil
from pathlib import Path

import numpy as np
import pytest
from tests.pipeline.run_helpers import assert_same_output, cli_args, frames_rows, invoke, run_sync
from tests.pipeline.superpixels.superpixel_onnx_models import ColourLogits, export

from superflow.pipeline.dag import ArtifactStore
from superflow.pipeline.run.clusters import DATASET_UNIT, STEP_NAME, ClusterModel, read_cluster_model
from superflow.pipeline.superpixels.onnx_sidecar import Sidecar, file_sha256, sidecar_path
from superflow.pipeline.tools.validate import validate_output

pytestmark = pytest.mark.slow


def _error_line(output: str) -> str:
    """The run's one error line (the CLI prints 'Error: ...' last)."""
    lines = [line for line in output.splitlines() if line.startswith("Error:")]
    assert len(lines) == 1 and "Traceback" not in output, output
    return lines[0]


def _assert_nothing_written(out: Path) -> None:
    assert not (out / "frames.parquet").exists() and not (out / "manifest.parquet").exists()
    assert not list(out.glob("shards/*.zarr"))


def _onnx_with_sidecar(root: Path, **changes: object) -> tuple[Path, Path]:
    model = export(ColourLogits(), root / "colour.onnx")
    sidecar = Sidecar(arch="test", vocabulary=("a red car", "a green tree", "the blue sky"),
                      classes=("car", "vegetation", "ignore"), input_size=(32, 64), mean=(0.4, 0.4, 0.4),
                      std=(0.3, 0.3, 0.3), source={"model_id": "colour"}, onnx_sha256=file_sha256(model))
    good = sidecar.to_json()
    data = json.loads(good)
    data.update(changes)
    sidecar_path(model).write_text(json.dumps(data))  # json writes NaN as the bare token NaN, as a broken tool would
    kept = root / "good-sidecar.json"
    kept.write_text(good)
    return model, kept


@pytest.mark.parametrize("changes, message", [
    ({"std": [float("nan")] * 3}, r"'std' must be a list of 3 finite numbers, got \[nan, nan, nan\]"),
    ({"mean": [1e308, 0.4, 0.4]}, r"mean \[1e\+308, 0.4, 0.4\] must lie in \[0, 1\]"),
])
def test_a_sidecar_with_bad_values_stops_the_run_and_the_repaired_one_resumes(tiny_world, tmp_path: Path,
                                                                               changes: dict, message: str) -> None:
    model, good = _onnx_with_sidecar(tmp_path, **changes)
    out = tmp_path / "out"
    args = cli_args(tiny_world, out, "superpixels.backend=onnx", f"superpixels.onnx.model_path={model}")
    result = invoke(args)
    assert result.exit_code == 1
    line = _error_line(result.output)
    assert f"sidecar {sidecar_path(model)}: " in line and "re-export the model with superflow-pipeline export-vfm" in line
    assert __import__("re").search(message, line), line
    _assert_nothing_written(out)
    shutil.copyfile(good, sidecar_path(model))  # the repaired sidecar: the same command goes on
    again = invoke(args)
    assert again.exit_code == 0, again.output
    rows = frames_rows(out)
    assert len(rows) == 5 and {row["status"] for row in rows} == {"ok"}
    assert validate_output(out).ok
    # Damaged again after a good run in this process: loaded and checked again, not taken from a cache.
    data = json.loads(good.read_text())
    data.update(changes)
    sidecar_path(model).write_text(json.dumps(data))
    assert invoke(args).exit_code == 1
    assert frames_rows(out) == rows  # the good run's output is left as it was


def _hf_teacher(root: Path, *, nan: bool = False, scale: float | None = None) -> tuple[Path, bytes]:
    from safetensors.torch import load_file, save_file
    from tests.pipeline.teachers.hf_helpers import save_folder, tiny_dinov2

    folder = save_folder(tiny_dinov2(), root / "dinov2-tiny")
    weights = folder / "model.safetensors"
    good = weights.read_bytes()
    state = load_file(str(weights))
    if nan:
        key = next(k for k in sorted(state) if k.endswith("query.weight"))
        state[key][0, 0] = float("nan")
    if scale is not None:
        state = {k: v * scale if v.is_floating_point() else v for k, v in state.items()}
    save_file(state, str(weights), metadata={"format": "pt"})
    return folder, good


@pytest.mark.parametrize("damage, message", [
    ({"nan": True}, r"model.safetensors: tensor '.*query.weight' holds 1 NaN or infinite values"),
    ({"scale": 1e30}, r"teacher hf:dinov2-tiny \(.*dinov2-tiny\) gives .* on a probe image"),
])
def test_a_teacher_with_nan_or_huge_weights_stops_the_run_and_the_repaired_one_resumes(
        tiny_world, tmp_path: Path, damage: dict, message: str) -> None:
    folder, good = _hf_teacher(tmp_path, **damage)
    teacher = ("features.teacher.name=hf", f"features.teacher.checkpoint={folder}", "features.teacher.input_size=[70,140]")
    out = tmp_path / "out"
    result = invoke(cli_args(tiny_world, out, *teacher))
    assert result.exit_code == 1
    line = _error_line(result.output)
    assert "its input 'teacher' is unusable: CheckpointError: " in line and str(folder) in line, line
    assert __import__("re").search(message, line) and "copy the released checkpoint again" in line, line
    _assert_nothing_written(out)
    (folder / "model.safetensors").write_bytes(good)
    again = invoke(cli_args(tiny_world, out, *teacher))
    assert again.exit_code == 0, again.output
    assert {row["status"] for row in frames_rows(out)} == {"ok"} and validate_output(out).ok


CLUSTERS = ("superpixels.backend=feature_clusters", "superpixels.feature_clusters.k=6",
            "superpixels.feature_clusters.sample_images=10", "superpixels.feature_clusters.patches_per_image=64")


@pytest.fixture(scope="module")
def clusters_output(tiny_world, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("clusters") / "out"
    assert run_sync(tiny_world, out, *CLUSTERS).summary.ok
    return out


@pytest.mark.parametrize("value, reason", [(np.nan, "384 centre values are NaN or infinite"),
                                           (3e38, "a centre has norm")])
def test_a_damaged_clusters_fit_is_refitted_giving_the_clean_shards(clusters_output: Path, tiny_world, tmp_path: Path,
                                                                    caplog: pytest.LogCaptureFixture, value: float,
                                                                    reason: str) -> None:
    out = tmp_path / "out"
    shutil.copytree(clusters_output, out)
    store = ArtifactStore(out / "work")
    clean = read_cluster_model(store)
    damaged = ClusterModel(np.full_like(clean.centroids, value), dict(clean.meta))
    dataclasses.replace(store, types=(ClusterModel,)).write_outputs(STEP_NAME, DATASET_UNIT, {"model": damaged})
    with caplog.at_level(logging.WARNING):
        result = run_sync(tiny_world, out, *CLUSTERS, from_stage="superpixels", force=True)
    assert result.summary.ok
    assert any("refitting the clusters" in r.getMessage() and reason in r.getMessage() for r in caplog.records)
    np.testing.assert_array_equal(read_cluster_model(store).centroids, clean.centroids)
    assert_same_output(out, clusters_output)
    assert validate_output(out).ok


def test_nan_features_in_a_shard_get_advice_that_rewrites_it(tiny_world, tmp_path: Path,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """Shards of NaN features, as a run wrote them before teachers were checked: `validate` names the
    command that rewrites them: `--from-stage superpixels --force`, since the teacher runs in the
    superpixels stage (`--stage features --force` pools the same NaN maps again and leaves the shard)."""
    import os

    from superflow.pipeline.run import model_inputs
    from superflow.pipeline.teachers import catalog, checkpoints, hf_teacher

    folder, good = _hf_teacher(tmp_path, nan=True)
    weights = folder / "model.safetensors"
    stat = weights.stat()
    teacher = ("features.teacher.name=hf", f"features.teacher.checkpoint={folder}", "features.teacher.input_size=[70,140]")
    out = tmp_path / "out"
    with monkeypatch.context() as unchecked:  # the teacher as it loaded before the checks
        for module, name in ((catalog, "check_teacher"), (checkpoints, "check_finite"), (hf_teacher, "check_finite")):
            unchecked.setattr(module, name, lambda *args, **kwargs: None)
        assert run_sync(tiny_world, out, *teacher).summary.ok
    model_inputs._teacher.cache_clear()  # a real run is a new process: nothing cached
    report = validate_output(out)
    advice = [p for p in report.problems if "features/pooled has non-finite values" in p]
    assert advice and "superflow-pipeline run ... --from-stage superpixels --force" in advice[0], report.problems

    refused = invoke(cli_args(tiny_world, out, *teacher, "--from-stage", "superpixels", "--force"))
    assert refused.exit_code == 1 and str(weights) in _error_line(refused.output), refused.output  # names the file
    weights.write_bytes(good)
    os.utime(weights, ns=(stat.st_atime_ns, stat.st_mtime_ns))  # the same size and time: no run sees a change
    assert invoke(cli_args(tiny_world, out, *teacher)).exit_code == 0 and not validate_output(out).ok
    assert invoke(cli_args(tiny_world, out, *teacher, "--stage", "features", "--force")).exit_code == 0
    assert not validate_output(out).ok  # the old advice: the same NaN teacher maps pooled again
    assert invoke(cli_args(tiny_world, out, *teacher, "--from-stage", "superpixels", "--force")).exit_code == 0
    assert validate_output(out).ok
