"""Where the `hf` teacher's files come from (folder, cached hub id), what it refuses, and its fingerprint."""

from __future__ import annotations

import json
import os
from pathlib import Path

import huggingface_hub.constants
import pytest
import torch
from tests.pipeline.teachers.hf_helpers import cache_snapshot, dinov2_features, save_folder, tiny_dinov2

from superflow.pipeline.base.errors import CheckpointError
from superflow.pipeline.run.model_inputs import file_stats
from superflow.pipeline.teachers.catalog import build_teacher
from superflow.pipeline.teachers.inputs import check_teacher_inputs, teacher_files
from superflow.pipeline.teachers.settings import TeacherConfig
from superflow.schemas.errors import ConfigError


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One tiny DINOv2 folder, shared read-only by the tests of this module (copy it to change it)."""
    return save_folder(tiny_dinov2(), tmp_path_factory.mktemp("hf") / "dinov2-tiny")


@pytest.fixture()
def hub_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty local Hugging Face cache, in place of the user's (HF_HUB_CACHE)."""
    cache = tmp_path / "hub"
    cache.mkdir()
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(cache))
    return cache


def _config(checkpoint: str | Path | None, **options: object) -> TeacherConfig:
    return TeacherConfig(name="hf", checkpoint=None if checkpoint is None else str(checkpoint),
                         input_size=(28, 56), **options)  # type: ignore[arg-type]


def _copy(folder: Path, dst: Path) -> Path:
    dst.mkdir()
    for path in folder.iterdir():
        (dst / path.name).write_bytes(path.read_bytes())
    return dst


def test_hub_id_resolves_from_the_local_cache_only(folder: Path, hub_cache: Path) -> None:
    snapshot = cache_snapshot(hub_cache, "org/dinov2-tiny", folder)
    teacher = build_teacher(_config("org/dinov2-tiny"))
    assert teacher.name == "hf:org/dinov2-tiny"
    images = torch.randn(1, 3, 28, 56, generator=torch.Generator().manual_seed(12))
    torch.testing.assert_close(teacher(images), build_teacher(_config(folder))(images), atol=0, rtol=0)
    assert teacher_files(_config("org/dinov2-tiny")) == (str(snapshot / "config.json"),
                                                         str(snapshot / "model.safetensors"))
    check_teacher_inputs(_config("org/dinov2-tiny"))  # no error


def test_uncached_hub_id_names_the_id_and_what_to_do(hub_cache: Path) -> None:
    with pytest.raises(CheckpointError, match=r"'facebook/dinov2-base' is not in the local Hugging Face cache.*"
                                              r"hf download facebook/dinov2-base"):
        build_teacher(_config("facebook/dinov2-base"))
    with pytest.raises(ConfigError, match=r"features\.teacher\.checkpoint='facebook/dinov2-base'.*local Hugging"):
        check_teacher_inputs(_config("facebook/dinov2-base"))
    with pytest.raises(ConfigError, match="needs features.teacher.checkpoint"):
        check_teacher_inputs(_config(None))
    with pytest.raises(CheckpointError, match="needs checkpoint"):
        build_teacher(_config(None))


def test_missing_folder_is_not_taken_for_a_hub_id(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match=r"folder .*/no/such/dir does not exist"):
        build_teacher(_config(tmp_path / "no" / "such" / "dir"))


def test_folder_fingerprint_follows_its_config_and_weights(folder: Path, tmp_path: Path) -> None:
    copy = _copy(folder, tmp_path / "m")
    config = _config(copy)
    assert teacher_files(config) == (str(copy / "config.json"), str(copy / "model.safetensors"))
    before = file_stats(teacher_files(config))
    (copy / "notes.txt").write_text("not read by the teacher")
    assert file_stats(teacher_files(config)) == before
    stat = (copy / "model.safetensors").stat()
    os.utime(copy / "model.safetensors", ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))
    after_weights = file_stats(teacher_files(config))
    assert after_weights != before
    stat = (copy / "config.json").stat()
    os.utime(copy / "config.json", ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))
    assert file_stats(teacher_files(config)) != after_weights


def test_sharded_folder_fingerprint_lists_the_index_and_every_shard(tmp_path: Path) -> None:
    sharded = save_folder(tiny_dinov2(), tmp_path / "s", max_shard_size="20KB")
    files = teacher_files(_config(sharded))
    shards = sorted(str(p) for p in sharded.glob("model-*.safetensors"))
    assert files == (str(sharded / "config.json"), str(sharded / "model.safetensors.index.json"), *shards)
    (sharded / Path(shards[-1]).name).unlink()
    with pytest.raises(CheckpointError, match=rf"{Path(shards[-1]).name} does not exist \(its index names it\)"):
        build_teacher(_config(sharded))


def test_pickle_only_folder_is_refused_without_unpickling(folder: Path, tmp_path: Path) -> None:
    copy = _copy(folder, tmp_path / "bin-only")
    (copy / "model.safetensors").unlink()
    # Not even a valid pickle: loading it would fail differently, so the refusal proves it is never opened.
    (copy / "pytorch_model.bin").write_bytes(b"\x80\x04 pickled code would run here")
    with pytest.raises(CheckpointError, match=r"bin-only holds only pickled weights \(pytorch_model\.bin\).*"
                                              r"save_pretrained\(DIR\)"):
        build_teacher(_config(copy))
    with pytest.raises(ConfigError, match="pickled weights"):
        check_teacher_inputs(_config(copy))


def test_bad_files_raise_checkpoint_errors_naming_the_file(folder: Path, tmp_path: Path) -> None:
    corrupt = _copy(folder, tmp_path / "corrupt")
    (corrupt / "model.safetensors").write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00{not json")
    with pytest.raises(CheckpointError, match=r"cannot read .*corrupt/model\.safetensors as safetensors"):
        build_teacher(_config(corrupt))
    broken = _copy(folder, tmp_path / "broken")
    (broken / "config.json").write_text("{ not json")
    with pytest.raises(CheckpointError, match=r"cannot read .*broken/config\.json"):
        build_teacher(_config(broken))
    no_config = _copy(folder, tmp_path / "no-config")
    (no_config / "config.json").unlink()
    with pytest.raises(ConfigError, match=r"no-config/config\.json does not exist"):
        check_teacher_inputs(_config(no_config))


def _with_config(folder: Path, dst: Path, **changes: object) -> Path:
    copy = _copy(folder, dst)
    data = json.loads((copy / "config.json").read_text())
    (copy / "config.json").write_text(json.dumps({**data, **changes}))
    return copy


def test_architectures_our_definitions_cannot_hold_are_refused(folder: Path, tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match=r"config\.json: model_type 'vit' is not supported.*'dinov2', 'resnet'"):
        build_teacher(_config(_with_config(folder, tmp_path / "vit", model_type="vit")))
    with pytest.raises(CheckpointError, match=r"config\.json: use_swiglu_ffn=True"):
        build_teacher(_config(_with_config(folder, tmp_path / "swiglu", use_swiglu_ffn=True)))
    with pytest.raises(CheckpointError, match=r"config\.json is not a valid dinov2 config.*hidden_size"):
        build_teacher(_config(_with_config(folder, tmp_path / "typo", hidden_size="32")))


def test_weights_that_do_not_match_config_json_are_refused_strictly(folder: Path, tmp_path: Path) -> None:
    deeper = _with_config(folder, tmp_path / "deeper", num_hidden_layers=3)
    with pytest.raises(CheckpointError, match=r"deeper/model\.safetensors does not match the DinoVisionTransformer "
                                              r"definition: \d+ missing keys .*blocks\.2\."):
        build_teacher(_config(deeper))


def test_processor_with_other_normalisation_is_refused(folder: Path, tmp_path: Path) -> None:
    copy = _copy(folder, tmp_path / "clip-normalised")
    processor = {"image_mean": [0.481, 0.458, 0.408], "image_std": [0.269, 0.261, 0.276]}
    (copy / "preprocessor_config.json").write_text(json.dumps(processor))
    with pytest.raises(CheckpointError, match=r"preprocessor_config\.json: the model was trained on images "
                                              r"normalised with mean \(0\.481"):
        build_teacher(_config(copy))
    imagenet = {"image_mean": [0.485, 0.456, 0.406], "image_std": [0.229, 0.224, 0.225]}
    (copy / "preprocessor_config.json").write_text(json.dumps(imagenet))
    images = torch.randn(1, 3, 70, 70, generator=torch.Generator().manual_seed(13))
    teacher = build_teacher(TeacherConfig(name="hf", checkpoint=str(copy), input_size=(70, 70)))
    torch.testing.assert_close(teacher(images), dinov2_features(tiny_dinov2(), images))


def test_official_teachers_keep_their_single_file_inputs(tmp_path: Path) -> None:
    pth = tmp_path / "dinov2_vitb14_pretrain.pth"
    config = TeacherConfig(name="dinov2_vitb14", checkpoint=str(pth))
    assert teacher_files(config) == (str(pth),)
    assert teacher_files(TeacherConfig(name="demo")) == ()
    with pytest.raises(ConfigError, match="is not a file"):
        check_teacher_inputs(config)
    pth.write_bytes(b"")
    check_teacher_inputs(config)
    check_teacher_inputs(TeacherConfig(name="demo"))
