"""SegFormer export: sidecar, contract, torch vs onnxruntime, the backend's folding, folder weights."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import onnxruntime as ort
import torch

from superflow.pipeline.superpixels.onnx_backend import OnnxBackend
from superflow.pipeline.superpixels.settings import OnnxConfig
from superflow.pipeline.superpixels.onnx_sidecar import file_sha256, read_sidecar, sidecar_path
from superflow.pipeline.superpixels.semantic import upsampled_argmax
from superflow.pipeline.vfm.labels import CITYSCAPES_CLASSES
from superflow.pipeline.vfm.segformer import build_segformer
from superflow.pipeline.vfm.weights import WeightSource, preprocessor_norm, state_dict_sha256
from superflow.schemas.constants import class_id
from tests.pipeline.vfm.conftest import SEGFORMER_SIZE

pytestmark = pytest.mark.slow  # the session export fixture takes ~40 s on one core


def test_sidecar_names_every_channel_and_says_random_init(segformer_export: tuple[Path, str]) -> None:
    model, output = segformer_export
    assert "RANDOM-INIT (seed 0)" in output
    side = read_sidecar(sidecar_path(model), model)
    assert side.vocabulary == CITYSCAPES_CLASSES and side.arch == "segformer"
    by_name = dict(zip(side.vocabulary, side.classes))
    assert by_name["sky"] == "ignore" and by_name["road"] == "driveable_surface" and by_name["person"] == "pedestrian"
    assert side.random_init and side.source["seed"] == 0 and side.input_size == SEGFORMER_SIZE
    assert side.onnx_sha256 == file_sha256(model) and side.max_abs_diff is not None and side.max_abs_diff < 1e-4
    assert json.loads(sidecar_path(model).read_text())["contract_version"] == 1
    assert sorted(p.name for p in model.parent.iterdir()) == ["segformer.onnx", "segformer.onnx.json"]


def test_export_passes_the_contract_inspector(segformer_export: tuple[Path, str]) -> None:
    backend = OnnxBackend(OnnxConfig(str(segformer_export[0])))
    contract = backend.contract
    assert contract.kind == "logits" and contract.channels == 19 and contract.input_size == SEGFORMER_SIZE
    assert contract.batch is None  # dynamic batch: six cameras in one run
    assert backend.num_classes == 17 and backend.sidecar is not None


def test_onnxruntime_matches_torch_on_random_input(segformer_export: tuple[Path, str]) -> None:
    module = build_segformer(WeightSource("random-init", "", 0), tiny=True).module
    image = torch.from_numpy(np.random.default_rng(7).standard_normal((3, 3, *SEGFORMER_SIZE), dtype=np.float32))
    with torch.no_grad():
        expected = module(image).numpy()
    (got,) = ort.InferenceSession(str(segformer_export[0])).run(["logits"], {"image": image.numpy()})
    assert got.shape == (3, 19, SEGFORMER_SIZE[0] // 4, SEGFORMER_SIZE[1] // 4)
    diff = float(np.abs(got - expected).max())
    print(f"segformer tiny 64x128: torch vs onnxruntime max |diff| {diff:.3g}")
    assert diff < 1e-4


def test_backend_folds_the_vocabulary_to_nuscenes_ids(segformer_export: tuple[Path, str]) -> None:
    model = segformer_export[0]
    backend = OnnxBackend(OnnxConfig(str(model)))
    image = np.random.default_rng(1).integers(0, 256, (108, 192, 3), dtype=np.uint8)
    result = backend(image)
    from superflow.pipeline.superpixels.onnx_backend import prepare_batch

    (logits,) = ort.InferenceSession(str(model)).run(["logits"], {"image": prepare_batch([image], SEGFORMER_SIZE,
                                                                                       OnnxConfig(str(model)))})
    lut = np.array([0 if c == "ignore" else class_id(c) for c in backend.sidecar.classes])
    np.testing.assert_array_equal(result.class_map, lut[upsampled_argmax(logits[0], 108, 192)])
    assert result.class_map.max() <= 16 and set(np.unique(result.class_map)) <= set(lut.tolist())


def test_weights_folder_round_trip_keeps_the_weights(tmp_path: Path) -> None:
    random = build_segformer(WeightSource("random-init", "", 0), tiny=True)
    folder = tmp_path / "segformer-folder"
    random.library.save_pretrained(folder)
    (folder / "preprocessor_config.json").write_text(json.dumps({"image_mean": [0.5, 0.5, 0.5],
                                                                 "image_std": [0.25, 0.25, 0.25]}))
    loaded = build_segformer(WeightSource("folder", str(folder)), tiny=False)
    assert state_dict_sha256(loaded.library) == state_dict_sha256(random.library)
    assert loaded.vocabulary == CITYSCAPES_CLASSES and loaded.model_id == str(folder)
    assert preprocessor_norm(WeightSource("folder", str(folder))) == ((0.5,) * 3, (0.25,) * 3)
