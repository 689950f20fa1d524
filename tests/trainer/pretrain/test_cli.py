"""`superflow-train pretrain` end to end, and how bad input reaches the user."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
import zarr
from click.testing import CliRunner, Result

from superflow.trainer.cli import main
from superflow.trainer.pretrain.export import load_backbone
from tests.trainer.pretrain.pretrain_helpers import tiny_args


def invoke(*args: str) -> Result:
    return CliRunner().invoke(main, ["pretrain", *args], catch_exceptions=False)


def test_pretrain_runs_end_to_end_with_yaml_and_overrides(semantic_data: Path, tmp_path: Path) -> None:
    yaml_file = tmp_path / "pretrain.yaml"
    yaml_file.write_text("optim:\n  epochs: 2\nrun:\n  checkpoint_every: 2\n")
    run = tmp_path / "run"
    result = invoke("--data", str(semantic_data), "--out", str(run), "--config", str(yaml_file),
                    *tiny_args("run.max_steps=2"))
    assert result.exit_code == 0, result.output
    assert "pretrained 2 steps" in result.output and (run / "backbone.pt").is_file()
    assert "epochs: 2" in (run / "config.yaml").read_text()
    resumed = invoke("--data", str(semantic_data), "--out", str(run), "--config", str(yaml_file), "--resume",
                     *tiny_args("run.max_steps=3"))
    assert resumed.exit_code == 0, resumed.output
    assert load_backbone(run / "backbone.pt")[1].pretrain["steps"] == 3


def _copy(data: Path, tmp_path: Path) -> Path:
    out = tmp_path / "data"
    shutil.copytree(data, out)
    return out


def _break_schema_version(root: Path) -> None:
    zarr.open_group(root / "shards" / "shard-00001.zarr", mode="r+").attrs["schema_version"] = 99


def _drop_features(root: Path) -> None:
    shutil.rmtree(root / "shards" / "shard-00001.zarr" / "features")


def _empty_shard(root: Path) -> None:
    zarr.open_group(root / "shards" / "shard-00000.zarr", mode="r+").attrs["sample_tokens"] = []


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (_break_schema_version, "superflow-pipeline run --stage write --force"),
        (_drop_features, "superflow-pipeline run --from-stage superpixels --force"),
        (_empty_shard, "holds no sample"),
    ],
)
def test_bad_shards_exit_non_zero_with_the_fix(
    semantic_data: Path, tmp_path: Path, damage: Callable[[Path], None], message: str
) -> None:
    data = _copy(semantic_data, tmp_path)
    damage(data)
    result = invoke("--data", str(data), "--out", str(tmp_path / "run"), *tiny_args())
    assert result.exit_code == 1
    assert message in result.output
    assert not (tmp_path / "run").exists()  # refused before the run folder was made


def test_bad_config_and_missing_data_exit_non_zero(semantic_data: Path, tmp_path: Path) -> None:
    bad_key = invoke("--data", str(semantic_data), "--out", str(tmp_path / "run"), "optim.learning_rate=1")
    assert bad_key.exit_code == 1 and "unknown config key 'optim.learning_rate'" in bad_key.output
    missing = invoke("--data", str(tmp_path / "nowhere"), "--out", str(tmp_path / "run"), *tiny_args())
    assert missing.exit_code == 1 and "superflow-pipeline run" in missing.output


def test_pretrain_defaults_train_on_class_agnostic_shards(slic_data: Path, tmp_path: Path) -> None:
    # `make preprocess` writes slic_fast (class-agnostic) shards; pretrain with no loss switch set.
    run = tmp_path / "run"
    result = invoke("--data", str(slic_data), "--out", str(run), *tiny_args("run.max_steps=2"))
    assert result.exit_code == 0, result.output
    assert (run / "backbone.pt").is_file() and load_backbone(run / "backbone.pt")[1].pretrain["steps"] == 2
    refused = invoke("--data", str(slic_data), "--out", str(tmp_path / "refused"), *tiny_args("loss.ctl=true"))
    assert refused.exit_code != 0 and "class-agnostic" in refused.output


def test_a_scans_folder_is_refused_with_how_to_make_shards(tmp_path: Path) -> None:
    from tests.trainer.downstream.helpers import write_scans_folder

    scans = write_scans_folder(tmp_path / "scans")
    before = sorted(p.relative_to(scans) for p in scans.rglob("*"))
    result = invoke("--data", str(scans), "--out", str(tmp_path / "run"), *tiny_args())
    assert result.exit_code == 1
    text = " ".join(result.output.split())
    assert "is a labelled-scans folder" in text and "superflow-pipeline run --dataroot" in text
    assert "--force" not in text  # no advice that rewrites (and so deletes) the scans
    assert sorted(p.relative_to(scans) for p in scans.rglob("*")) == before
    assert not (tmp_path / "run").exists()
