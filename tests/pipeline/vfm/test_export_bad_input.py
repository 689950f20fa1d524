"""Bad input to `export-vfm`: one clear error each, naming the file and the fix; nothing half-written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from superflow.pipeline.base.errors import ExportError, ModelContractError
from superflow.pipeline.vfm import export as export_module
from superflow.pipeline.vfm.clipseg import random_config
from superflow.pipeline.vfm.export import ExportRequest, check_exported, export_vfm
from tests.pipeline.superpixels.superpixel_onnx_models import ColourLogits, export
from tests.pipeline.vfm.conftest import export_cli


def test_missing_weights_folder(tmp_path: Path) -> None:
    code, output = export_cli("--arch", "segformer", "--weights", str(tmp_path / "nowhere"), "--out",
                              str(tmp_path / "m.onnx"))
    assert code == 1 and "weights folder" in output and "nowhere" in output and "save_pretrained" in output
    assert not (tmp_path / "m.onnx").exists()


def test_weights_folder_of_another_architecture(tmp_path: Path) -> None:
    folder = tmp_path / "a-clipseg-model"
    random_config(tiny=True, image_size=64).save_pretrained(folder)
    (folder / "model.safetensors").write_bytes(b"")
    code, output = export_cli("--arch", "segformer", "--weights", str(folder), "--out", str(tmp_path / "m.onnx"))
    assert code == 1 and "a-clipseg-model" in output and "'clipseg'" in output and "--arch clipseg" in output


def test_folder_without_config(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(ExportError, match=r"empty has no config.json"):
        export_vfm(ExportRequest("segformer", tmp_path / "m.onnx", weights=str(tmp_path / "empty")))


def test_hub_id_without_network(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("HTTPS_PROXY", "https_proxy", "HTTP_PROXY", "http_proxy", "ALL_PROXY", "all_proxy", "HF_HUB_OFFLINE"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HF_ENDPOINT", "http://127.0.0.1:9")  # the discard port: nothing listens
    with pytest.raises(ExportError, match=r"superflow-tests/no-such-model.*unreachable.*--weights DIR"):
        export_vfm(ExportRequest("segformer", tmp_path / "m.onnx", weights="superflow-tests/no-such-model"))
    assert list(tmp_path.iterdir()) == []


def test_weights_and_random_init_exclusive(tmp_path: Path) -> None:
    code, output = export_cli("--arch", "segformer", "--out", str(tmp_path / "m.onnx"))
    assert code == 1 and "--random-init" in output
    with pytest.raises(ExportError, match="--tiny applies to --random-init"):
        export_vfm(ExportRequest("segformer", tmp_path / "m.onnx", weights="x/y", tiny=True))
    with pytest.raises(ExportError, match="must end in .onnx"):
        export_vfm(ExportRequest("segformer", tmp_path / "m.bin", random_init=True, tiny=True))


def test_contract_breaking_file_is_named(tmp_path: Path) -> None:
    broken = export(ColourLogits(), tmp_path / "scores.onnx", output_names=("scores",))
    with pytest.raises(ModelContractError, match=r"wanted.onnx.*exactly one of"):
        check_exported(broken, ColourLogits(), (32, 64), 3, name=tmp_path / "wanted.onnx")


def test_failed_export_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def junk_export(module: object, size: object, path: Path) -> None:
        path.write_bytes(b"not an onnx file")

    monkeypatch.setattr(export_module, "export_onnx", junk_export)
    out = tmp_path / "out" / "vfm.onnx"
    with pytest.raises(ModelContractError, match=r"vfm.onnx"):
        export_vfm(ExportRequest("segformer", out, random_init=True, tiny=True, input_size=(32, 64)))
    assert list(out.parent.iterdir()) == []


def test_failed_export_keeps_the_previous_files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "vfm.onnx"
    out.write_bytes(b"previous model")
    (tmp_path / "vfm.onnx.json").write_text(json.dumps({"previous": True}))
    monkeypatch.setattr(export_module, "export_onnx", lambda module, size, path: path.write_bytes(b"junk"))
    with pytest.raises(ModelContractError):
        export_vfm(ExportRequest("segformer", out, random_init=True, tiny=True, input_size=(32, 64)))
    assert out.read_bytes() == b"previous model" and json.loads((tmp_path / "vfm.onnx.json").read_text())["previous"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["vfm.onnx", "vfm.onnx.json"]
