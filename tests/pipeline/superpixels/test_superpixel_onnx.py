"""The ONNX backend reproduces known class maps and instance splits for each output kind, and
refuses models that break the contract."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
from tests.pipeline.superpixels.superpixel_onnx_models import (
    ColourEmbeddings,
    ColourLogits,
    ColourLogitsWithInstances,
    OneChannelInput,
    blobs,
    export,
    stripes,
)

from superflow.pipeline.base.errors import ModelContractError, SuperpixelError
from superflow.pipeline.superpixels.backends import make_backend
from superflow.pipeline.superpixels.onnx_backend import OnnxBackend
from superflow.pipeline.superpixels.settings import OnnxConfig, SuperpixelConfig
from superflow.pipeline.superpixels.onnx_backend import resolve_providers
from superflow.pipeline.superpixels.quality import achievable_segmentation_accuracy


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """All test models, exported once per module."""
    root = tmp_path_factory.mktemp("superpixel_models")
    return {
        "logits": export(ColourLogits(), root / "logits.onnx"),
        "logits_pooled": export(ColourLogits(pool=4), root / "logits_pooled.onnx"),
        "logits_fixed": export(ColourLogits(pool=2), root / "logits_fixed.onnx", dynamic=False),
        "embeddings": export(ColourEmbeddings(pool=2), root / "embeddings.onnx", output_names=("embeddings",)),
        "instances": export(
            ColourLogitsWithInstances(pool=4), root / "instances.onnx", output_names=("logits", "instances")
        ),
        "embeddings_any_dim": export(
            ColourEmbeddings(), root / "embeddings_any_dim.onnx", output_names=("embeddings",), dynamic_channels=True
        ),
        "wrong_input_name": export(ColourLogits(), root / "wrong_input_name.onnx", input_names=("pixels",)),
        "wrong_output_name": export(ColourLogits(), root / "wrong_output_name.onnx", output_names=("scores",)),
        "grey_input": export(OneChannelInput(), root / "grey_input.onnx", channels=1),
    }


def _same_partition(segments: np.ndarray, truth: np.ndarray) -> bool:
    """True when two label maps split the image into the same regions (ids may differ)."""
    return achievable_segmentation_accuracy(segments, truth) == 1.0 == achievable_segmentation_accuracy(truth, segments)


def _text_file(path: Path, rows: list[tuple[float, ...]]) -> Path:
    np.save(path, np.asarray(rows, dtype=np.float32))
    return path


def test_logits_at_full_resolution_give_classes_and_components(models: dict[str, Path]) -> None:
    image, classes, components = blobs()
    result = OnnxBackend(OnnxConfig(str(models["logits"])))(image)
    np.testing.assert_array_equal(result.class_map, classes)
    assert result.n_segments == 4  # green background, red square, two separate blue squares
    assert _same_partition(result.segments, components)
    np.testing.assert_array_equal(result.segment_class[result.segments], classes)
    np.testing.assert_array_equal(np.sort(result.instance_area), np.sort(np.bincount(components.ravel())))


def test_low_resolution_logits_are_upsampled_before_argmax(models: dict[str, Path]) -> None:
    image, classes, components = stripes()
    backend = make_backend(SuperpixelConfig(backend="onnx", onnx=OnnxConfig(str(models["logits_pooled"]))))
    assert backend.semantic and backend.name == "onnx"
    result = backend(image)  # logits are 8x16 for a 32x64 image
    np.testing.assert_array_equal(result.class_map, classes)
    assert result.n_segments == 5 and _same_partition(result.segments, components)


def test_embeddings_are_scored_against_text_prompts(models: dict[str, Path], tmp_path: Path) -> None:
    image, classes, components = stripes()
    # Prompt rows in another order than the colour channels, plus a "white" prompt that never wins.
    text = _text_file(tmp_path / "prompts.npy", [(0, 1, 0, 0), (1, 0, 0, 0), (0, 0, 1, 0), (1, 1, 1, 0)])
    result = OnnxBackend(OnnxConfig(str(models["embeddings"]), text_embeddings=str(text)))(image)
    by_prompt = np.select([classes == 1, classes == 0, classes == 2], [0, 1, 2]).astype(np.int16)
    np.testing.assert_array_equal(result.class_map, by_prompt)
    assert result.n_segments == 5 and _same_partition(result.segments, components)


def test_model_instances_replace_connected_components(models: dict[str, Path]) -> None:
    image, classes, _ = stripes()
    result = OnnxBackend(OnnxConfig(str(models["instances"])))(image)
    np.testing.assert_array_equal(result.class_map, classes)
    # Instance 0 covers every non-green stripe, so the two red stripes form one segment and the two
    # blue stripes another: (0, red), (0, blue), (1, green).
    assert result.n_segments == 3
    assert _same_partition(result.segments, classes)


def test_batches_mix_sizes_and_respect_a_fixed_model_size(models: dict[str, Path]) -> None:
    small, small_classes, _ = stripes(32, 64)
    large, large_classes, _ = stripes(64, 128)
    backend = OnnxBackend(OnnxConfig(str(models["logits_pooled"]), batch_size=2))
    results = backend.batch([small, large, small])
    np.testing.assert_array_equal(results[1].class_map, large_classes)
    np.testing.assert_array_equal(results[2].class_map, small_classes)
    fixed = OnnxBackend(OnnxConfig(str(models["logits_fixed"])))
    assert fixed.contract.batch == 1 and fixed.contract.input_size == (32, 64)
    for result, truth in zip(fixed.batch([large, small, large]), (large_classes, small_classes, large_classes)):
        np.testing.assert_array_equal(result.class_map, truth)  # the large image is resized to 32x64 and back
    with pytest.raises(ModelContractError, match="fixed input"):
        OnnxBackend(OnnxConfig(str(models["logits_fixed"]), input_size=(64, 128)))


def test_backend_pickles_to_workers(models: dict[str, Path]) -> None:
    image, classes, _ = blobs()
    backend = pickle.loads(pickle.dumps(OnnxBackend(OnnxConfig(str(models["logits"])))))
    np.testing.assert_array_equal(backend(image).class_map, classes)
    assert "CPUExecutionProvider" in backend.providers


@pytest.mark.parametrize(
    ("name", "match"),
    [
        ("wrong_input_name", "one input named 'image'"),
        ("wrong_output_name", "exactly one of"),
        ("grey_input", r"\(B, 3, H, W\)"),
    ],
)
def test_models_breaking_the_contract_raise_naming_the_file(models: dict[str, Path], name: str, match: str) -> None:
    with pytest.raises(ModelContractError, match=match) as error:
        OnnxBackend(OnnxConfig(str(models[name])))
    assert str(models[name]) in str(error.value)


def test_text_embeddings_must_fit_the_model(models: dict[str, Path], tmp_path: Path) -> None:
    with pytest.raises(ModelContractError, match="set text_embeddings"):
        OnnxBackend(OnnxConfig(str(models["embeddings"])))
    text = _text_file(tmp_path / "ok.npy", [(1, 0, 0, 0), (0, 1, 0, 0)])
    with pytest.raises(ModelContractError, match="only to an embeddings model"):
        OnnxBackend(OnnxConfig(str(models["logits"]), text_embeddings=str(text)))
    wrong_dim = _text_file(tmp_path / "dim3.npy", [(1, 0, 0), (0, 1, 0)])
    with pytest.raises(ModelContractError, match="D=4 embeddings but the text embeddings have D=3"):
        OnnxBackend(OnnxConfig(str(models["embeddings"]), text_embeddings=str(wrong_dim)))
    # With a symbolic D the mismatch shows only when the model has run.
    late = OnnxBackend(OnnxConfig(str(models["embeddings_any_dim"]), text_embeddings=str(wrong_dim)))
    with pytest.raises(ModelContractError, match="embeddings have D=4 but"):
        late(stripes()[0])
    flat = tmp_path / "flat.npy"
    np.save(flat, np.ones(4, dtype=np.float32))
    with pytest.raises(ModelContractError, match="flat.npy"):
        OnnxBackend(OnnxConfig(str(models["embeddings"]), text_embeddings=str(flat)))


def test_missing_or_corrupt_model_files_raise(tmp_path: Path) -> None:
    with pytest.raises(ModelContractError, match="does not exist"):
        OnnxBackend(OnnxConfig(str(tmp_path / "absent.onnx")))
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model")
    with pytest.raises(ModelContractError, match="junk.onnx"):
        OnnxBackend(OnnxConfig(str(junk)))


def test_providers_default_to_the_fastest_available_and_unknown_ones_raise() -> None:
    chosen = resolve_providers(None)
    assert chosen[-1] == "CPUExecutionProvider" and set(chosen) <= set(ort.get_available_providers())
    if "CUDAExecutionProvider" in ort.get_available_providers():
        assert chosen[0] in ("TensorrtExecutionProvider", "CUDAExecutionProvider")
    with pytest.raises(SuperpixelError, match="not available"):
        resolve_providers(("NoSuchExecutionProvider",))

