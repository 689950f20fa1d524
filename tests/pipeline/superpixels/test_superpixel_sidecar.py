"""The ONNX backend with a sidecar: vocabulary folded to nuScenes ids, settings taken, bad sidecars refused."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.base.errors import ModelContractError
from superflow.pipeline.superpixels.onnx_backend import OnnxBackend
from superflow.pipeline.superpixels.settings import OnnxConfig
from superflow.pipeline.superpixels.onnx_sidecar import Sidecar, file_sha256, read_sidecar, sidecar_path
from superflow.schemas.constants import class_id
from tests.pipeline.superpixels.superpixel_onnx_models import ColourLogits, export, stripes

VOCABULARY = ("a red car", "a green tree", "the blue sky")
CLASSES = ("car", "vegetation", "ignore")


def _model_with_sidecar(root: Path, **changes: object) -> Path:
    model = export(ColourLogits(), root / "colour.onnx")
    sidecar = Sidecar(arch="test", vocabulary=VOCABULARY, classes=CLASSES, input_size=(32, 64),
                      mean=(0.4, 0.4, 0.4), std=(0.3, 0.3, 0.3), source={"model_id": "colour", "weights": "test"},
                      onnx_sha256=file_sha256(model))
    data = json.loads(sidecar.to_json())
    data.update(changes)
    sidecar_path(model).write_text(json.dumps(data))
    return model


def test_sidecar_folds_channels_to_nuscenes_ids(tmp_path: Path) -> None:
    model = _model_with_sidecar(tmp_path)
    backend = OnnxBackend(OnnxConfig(str(model), mean=(0.485, 0.456, 0.406), std=(0.229, 0.224, 0.225)))
    image, classes, _ = stripes()
    result = backend(image)
    lut = np.array([class_id("car"), class_id("vegetation"), 0])
    np.testing.assert_array_equal(result.class_map, lut[classes])
    assert backend.num_classes == 17
    # Red stripes: two car segments; blue: two ignore segments; green: one vegetation segment.
    assert sorted(np.bincount(result.segment_class, minlength=17)[[0, 4, 16]].tolist()) == [1, 2, 2]


def test_sidecar_supplies_mean_std_and_input_size_unless_the_config_does(tmp_path: Path) -> None:
    model = _model_with_sidecar(tmp_path)
    backend = OnnxBackend(OnnxConfig(str(model)))
    assert backend._feed_config.mean == (0.4, 0.4, 0.4) and backend._feed_config.std == (0.3, 0.3, 0.3)
    assert backend._input_size(np.zeros((90, 160, 3), np.uint8)) == (32, 64)
    explicit = OnnxBackend(OnnxConfig(str(model), mean=(0.5, 0.5, 0.5), std=(0.2, 0.2, 0.2), input_size=(16, 32)))
    assert explicit._feed_config.mean == (0.5, 0.5, 0.5) and explicit._input_size(np.zeros((9, 9, 3))) == (16, 32)


def test_no_sidecar_keeps_raw_channel_ids(tmp_path: Path) -> None:
    model = export(ColourLogits(), tmp_path / "plain.onnx")
    backend = OnnxBackend(OnnxConfig(str(model)))
    image, classes, _ = stripes()
    np.testing.assert_array_equal(backend(image).class_map, classes)
    assert backend.sidecar is None and backend.num_classes == 3


def test_vocabulary_length_differs_from_channels(tmp_path: Path) -> None:
    short = {"vocabulary": list(VOCABULARY[:2]), "classes": list(CLASSES[:2])}
    (tmp_path / "fixed").mkdir()
    fixed = _model_with_sidecar(tmp_path / "fixed", **short)
    message = r"colour.onnx has 3 output channels but its sidecar .*colour.onnx.json names 2.*re-export"
    with pytest.raises(ModelContractError, match=message):
        OnnxBackend(OnnxConfig(str(fixed)))
    (tmp_path / "dynamic").mkdir()
    dynamic = OnnxBackend(OnnxConfig(str(_model_with_sidecar(tmp_path / "dynamic"))))
    with pytest.raises(ModelContractError, match=r"2 output channels but its sidecar .*colour.onnx.json names 3"):
        # What a model with a dynamic channel axis returning 2 channels meets after its first run.
        dynamic._check_outputs(np.zeros((1, 2, 4, 4), np.float32), None, 1)


def test_stale_or_malformed_sidecar_is_refused(tmp_path: Path) -> None:
    (tmp_path / "a").mkdir()
    stale = _model_with_sidecar(tmp_path / "a", onnx_sha256="0" * 64)
    with pytest.raises(ModelContractError, match=r"colour.onnx.json describes another file.*re-export"):
        OnnxBackend(OnnxConfig(str(stale)))
    (tmp_path / "b").mkdir()
    unknown = _model_with_sidecar(tmp_path / "b", classes=["car", "spaceship", "ignore"])
    with pytest.raises(ModelContractError, match="spaceship"):
        OnnxBackend(OnnxConfig(str(unknown)))
    (tmp_path / "c").mkdir()
    versioned = _model_with_sidecar(tmp_path / "c", contract_version=99)
    with pytest.raises(ModelContractError, match="contract_version 99"):
        read_sidecar(sidecar_path(versioned))


def test_contract_breaking_model_beside_a_sidecar_names_the_file(tmp_path: Path) -> None:
    model = export(ColourLogits(), tmp_path / "broken.onnx", output_names=("scores",))
    sidecar_path(model).write_text("{}")
    with pytest.raises(ModelContractError, match=r"broken.onnx.*exactly one of"):
        OnnxBackend(OnnxConfig(str(model)))


@pytest.mark.parametrize("changes, message", [
    ({"std": [float("nan")] * 3}, r"'std' must be a list of 3 finite numbers, got \[nan"),
    ({"mean": [1e308, 0.4, 0.4]}, r"mean \[1e\+308, 0.4, 0.4\] must lie in \[0, 1\]"),
    ({"std": [0.0, 0.3, 0.3]}, r"std \[0.0, 0.3, 0.3\] must lie in \[1/255, 1\]"),
    ({"std": [1e-300, 0.3, 0.3]}, r"must lie in \[1/255, 1\]"),
    ({"source": 5}, r"'source' must be a mapping .* got 5"),
    ({"max_abs_diff": "tiny"}, r"'max_abs_diff' must be a number"),
    ({"input_size": [0, 64]}, r"'input_size' must be two positive whole numbers"),
    ({"arch": 7}, r"'arch' must be a string"),
])
def test_bad_values_in_a_sidecar_are_refused_naming_it_and_the_fix(tmp_path: Path, changes: dict, message: str) -> None:
    model = _model_with_sidecar(tmp_path, **changes)
    with pytest.raises(ModelContractError, match=rf"sidecar .*colour.onnx.json.*{message}.*re-export") as caught:
        OnnxBackend(OnnxConfig(str(model)))
    assert "\n" not in str(caught.value)


def test_a_config_std_of_zero_is_refused_too(tmp_path: Path) -> None:
    model = export(ColourLogits(), tmp_path / "plain.onnx")
    with pytest.raises(ModelContractError, match=r"superpixel model .*plain.onnx: std \[1e-06, 0.2, 0.2\] must lie"):
        OnnxBackend(OnnxConfig(str(model), mean=(0.5, 0.5, 0.5), std=(1e-6, 0.2, 0.2)))


@pytest.mark.parametrize("value", [float("nan"), 3e38])
def test_a_model_with_nan_or_huge_weights_is_refused_on_its_probe_image(tmp_path: Path, value: float) -> None:
    import torch

    net = ColourLogits()
    with torch.no_grad():
        for parameter in net.parameters():
            parameter.fill_(value)
    model = export(net, tmp_path / "damaged.onnx")
    with pytest.raises(ModelContractError, match=r"damaged.onnx gives NaN or infinite logits on a probe image.*re-export"):
        OnnxBackend(OnnxConfig(str(model)))
