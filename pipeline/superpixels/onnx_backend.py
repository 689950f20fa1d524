"""Semantic superpixels from a segmentation model exported to ONNX, run with onnxruntime.

Model contract (checked when the model is loaded; a mismatch raises ModelContractError naming the
file and what to change):

Input, exactly one:
    ``image``: float32 (B, 3, H, W), RGB, values ``(pixel / 255 - mean) / std`` with the ImageNet
    mean (0.485, 0.456, 0.406) and std (0.229, 0.224, 0.225) (configurable). B may be fixed or
    dynamic; H and W may be fixed (we resize every image to them) or dynamic (we resize to
    `OnnxConfig.input_size`, or feed the native size when that is None). Resizing is ours.

Outputs, by name, exactly one of:
    (a) ``logits``: float (B, K, h, w) per-pixel class scores, K classes;
    (b) ``embeddings``: float (B, D, h, w) per-pixel embeddings, scored by cosine similarity against
        the (K, D) float array in `OnnxConfig.text_embeddings` (a ``.npy`` of text-prompt embeddings,
        one row per class: the language-guided semantic superpixels of SuperFlow Section 4.1);
    and optionally
    (c) ``instances``: integer (B, h', w') instance ids (any values, any resolution).
No other outputs. h, w may be lower than the input size: the score maps are bilinearly upsampled to
the image size before the argmax; instance ids are upsampled by nearest neighbour.

Sidecar: when ``FILE.onnx.json`` sits beside ``FILE.onnx`` (as `superflow-pipeline export-vfm` writes
it; format in `onnx_sidecar`), it names every logits channel and maps it to a nuScenes-16 class or to
ignore: the class map then holds ids 0..16 (0 = ignore) and K = 17, as `synthetic_gt`. Its mean, std
and input size apply unless the config sets them; a vocabulary whose length differs from the model's
channel count is refused.

Result per image: class_map (H, W) int16 = argmax class; segments = instances, where an instance is
an 8-connected component of one class (cv2.connectedComponents) or, with (c), one (instance id,
class) pair; instance_area and segment_class per segment.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import onnxruntime as ort
from onnxruntime.capi.onnxruntime_pybind11_state import Fail, InvalidArgument, InvalidGraph, InvalidProtobuf

from superflow.pipeline.base.errors import ModelContractError, SuperpixelError
from superflow.pipeline.base.probe import probe_image
from superflow.pipeline.superpixels.onnx_contract import ModelContract, inspect_model, load_text_embeddings
from superflow.pipeline.superpixels.onnx_sidecar import (
    SIDECAR_NUM_CLASSES,
    Sidecar,
    check_normalisation,
    read_sidecar,
    sidecar_path,
)
from superflow.pipeline.superpixels.result import SuperpixelResult, check_image
from superflow.pipeline.superpixels.semantic import cosine_scores, semantic_result
from superflow.pipeline.superpixels.settings import OnnxConfig

logger = logging.getLogger(__name__)

# Fastest first; CPU is always last so a machine without a GPU still runs.
_PREFERRED_PROVIDERS = ("TensorrtExecutionProvider", "CUDAExecutionProvider", "CPUExecutionProvider")
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def resolve_providers(requested: tuple[str, ...] | None) -> list[str]:
    """Execution providers to use: the requested ones (all must be available) or the fastest ones."""
    available = ort.get_available_providers()
    if requested is None:
        return [name for name in _PREFERRED_PROVIDERS if name in available]
    missing = [name for name in requested if name not in available]
    if missing or not requested:
        raise SuperpixelError(
            f"onnxruntime providers {missing or list(requested)} are not available; known: {available}"
        )
    return list(requested)


def prepare_batch(images_rgb: Sequence[np.ndarray], size: tuple[int, int], config: OnnxConfig) -> np.ndarray:
    """Resize and normalise images into the model's input.

    Args:
        images_rgb: B images, (H, W, 3) uint8 RGB (sizes may differ).
        size: (h, w) model input size.
        config: normalisation.

    Returns:
        (B, 3, h, w) float32, contiguous.
    """
    h, w = size
    scale = np.float32(1.0 / 255.0)
    mean = np.asarray(IMAGENET_MEAN if config.mean is None else config.mean, dtype=np.float32)
    inv_std = 1.0 / np.asarray(IMAGENET_STD if config.std is None else config.std, dtype=np.float32)
    batch = np.empty((len(images_rgb), 3, h, w), dtype=np.float32)
    for i, image in enumerate(images_rgb):
        if image.shape[:2] != (h, w):
            shrink = h * w < image.shape[0] * image.shape[1]
            image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
        batch[i] = ((image.astype(np.float32) * scale - mean) * inv_std).transpose(2, 0, 1)
    return batch


class OnnxBackend:
    """`SuperpixelBackend` running an ONNX segmentation model (contract in the module docstring).

    Pickling keeps only the config; the session is rebuilt on load, so the backend can be sent to
    worker processes.
    """

    name = "onnx"
    semantic = True

    def __init__(self, config: OnnxConfig) -> None:
        self.config = config
        path = Path(config.model_path)
        if not path.is_file():
            raise ModelContractError(f"ONNX model {path} does not exist; set superpixels.onnx.model_path")
        options = ort.SessionOptions()
        options.intra_op_num_threads = config.threads
        try:
            self._session = ort.InferenceSession(str(path), options, providers=resolve_providers(config.providers))
        except (Fail, InvalidArgument, InvalidGraph, InvalidProtobuf) as error:
            raise ModelContractError(f"onnxruntime cannot load {path}: {error}") from error
        self._text = load_text_embeddings(config.text_embeddings) if config.text_embeddings else None
        self.contract: ModelContract = inspect_model(self._session, path, self._text)
        self.sidecar: Sidecar | None = _load_sidecar(path, self.contract)
        self._lut = None if self.sidecar is None else self.sidecar.class_lut()
        self._feed_config = _with_sidecar(config, self.sidecar)
        if self.contract.input_size is not None and config.input_size not in (None, self.contract.input_size):
            raise ModelContractError(
                f"{path} takes a fixed input of {self.contract.input_size} but input_size={config.input_size}; "
                "drop input_size or export the model with a dynamic size"
            )
        self._probe()
        logger.info("superpixel model %s on %s: %s", path, self._session.get_providers(), self.contract)
        if self.sidecar is not None and self.sidecar.random_init:
            logger.warning("superpixel model %s has RANDOM-INIT weights (%s): its classes mean nothing", path,
                           self.sidecar.source.get("model_id"))

    def __reduce__(self) -> tuple[type, tuple[OnnxConfig]]:
        return (OnnxBackend, (self.config,))

    @property
    def num_classes(self) -> int:
        """K, the size of the class id space: the text prompts' count, or the logits' channel count."""
        if self._text is not None:
            return int(self._text.shape[0])
        if self.sidecar is not None:
            return SIDECAR_NUM_CLASSES
        if self.contract.channels is None:
            raise ModelContractError(f"{self.config.model_path}: the logits output has no fixed channel count; "
                                     "export the model with a static number of classes")
        return int(self.contract.channels)

    @property
    def providers(self) -> list[str]:
        """Execution providers the session actually uses."""
        return list(self._session.get_providers())

    def __call__(self, image_rgb: np.ndarray) -> SuperpixelResult:
        return self.batch([image_rgb])[0]

    def batch(self, images_rgb: Sequence[np.ndarray]) -> list[SuperpixelResult]:
        """Results for several images (for example a sample's six cameras), batched per input size."""
        for image in images_rgb:
            check_image(image)
        size_of = [self._input_size(image) for image in images_rgb]
        limit = self.config.batch_size
        if self.contract.batch is not None:
            limit = min(limit, self.contract.batch)
        results: list[SuperpixelResult | None] = [None] * len(images_rgb)
        for size in dict.fromkeys(size_of):
            members = [i for i, s in enumerate(size_of) if s == size]
            for start in range(0, len(members), limit):
                chunk = members[start : start + limit]
                if self.contract.batch is not None and len(chunk) != self.contract.batch:
                    # A fixed batch dimension larger than what is left: pad with copies, drop later.
                    chunk = chunk + [chunk[-1]] * (self.contract.batch - len(chunk))
                for index, result in zip(chunk, self._run([images_rgb[i] for i in chunk], size)):
                    results[index] = result
        return [result for result in results if result is not None]

    def _input_size(self, image: np.ndarray) -> tuple[int, int]:
        if self.contract.input_size is not None:
            return self.contract.input_size
        if self.config.input_size is not None:
            return (int(self.config.input_size[0]), int(self.config.input_size[1]))
        if self.sidecar is not None:
            return self.sidecar.input_size
        return (int(image.shape[0]), int(image.shape[1]))

    def _run(self, images: list[np.ndarray], size: tuple[int, int]) -> list[SuperpixelResult]:
        feed = {self.contract.input_name: prepare_batch(images, size, self._feed_config)}
        outputs = dict(zip(self.contract.output_names, self._session.run(list(self.contract.output_names), feed)))
        scores_all = outputs[self.contract.kind]
        instances_all = outputs.get("instances")
        self._check_outputs(scores_all, instances_all, len(images))
        results = []
        for i, image in enumerate(images):
            scores = scores_all[i] if self._text is None else cosine_scores(scores_all[i], self._text)
            instances = None if instances_all is None else instances_all[i]
            results.append(semantic_result(scores, image.shape[0], image.shape[1], instances, class_lut=self._lut))
        return results

    def _probe(self) -> None:
        """Run the model once on a probe image: damaged weights (NaN, or values so large that they
        overflow) give scores that are not finite, and would otherwise yield one class per image."""
        size = self.contract.input_size or self.config.input_size or (self.sidecar.input_size if self.sidecar else (64, 64))
        image = probe_image(int(size[0]), int(size[1]))
        feed = {self.contract.input_name: prepare_batch([image] * (self.contract.batch or 1), tuple(size), self._feed_config)}
        scores = self._session.run([self.contract.kind], feed)[0]
        if not np.all(np.isfinite(scores)):
            raise ModelContractError(
                f"superpixel model {self.config.model_path} gives NaN or infinite {self.contract.kind} on a probe "
                "image: its weights are damaged (NaN, or too large for float32); re-export it with "
                "superflow-pipeline export-vfm")

    def _check_outputs(self, scores: np.ndarray, instances: np.ndarray | None, batch: int) -> None:
        """Dynamic dimensions can only be checked once the model has run."""
        path = self.config.model_path
        if scores.ndim != 4 or scores.shape[0] != batch:
            raise ModelContractError(
                f"{path}: {self.contract.kind} came back {scores.shape}, expected ({batch}, C, h, w)"
            )
        if self._text is not None and scores.shape[1] != self._text.shape[1]:
            raise ModelContractError(
                f"{path}: embeddings have D={scores.shape[1]} but {self.config.text_embeddings} "
                f"has D={self._text.shape[1]}"
            )
        if self.sidecar is not None and scores.shape[1] != len(self.sidecar.vocabulary):
            raise ModelContractError(
                f"{path}: {scores.shape[1]} output channels but its sidecar {sidecar_path(path)} names "
                f"{len(self.sidecar.vocabulary)}; re-export both with superflow-pipeline export-vfm"
            )
        if instances is not None and (instances.ndim != 3 or instances.shape[0] != batch):
            raise ModelContractError(f"{path}: instances came back {instances.shape}, expected ({batch}, h, w)")


def _load_sidecar(path: Path, contract: ModelContract) -> Sidecar | None:
    """The model's sidecar if it has one, checked against what the model outputs."""
    side = sidecar_path(path)
    if not side.is_file():
        return None
    sidecar = read_sidecar(side, path)
    if contract.kind != sidecar.output:
        raise ModelContractError(f"{side} describes a {sidecar.output!r} model but {path} outputs {contract.kind!r}; "
                                 "re-export both with superflow-pipeline export-vfm")
    if contract.channels is not None and contract.channels != len(sidecar.vocabulary):
        raise ModelContractError(
            f"{path} has {contract.channels} output channels but its sidecar {side} names "
            f"{len(sidecar.vocabulary)}; re-export both with superflow-pipeline export-vfm (or delete the sidecar)"
        )
    return sidecar


def _with_sidecar(config: OnnxConfig, sidecar: Sidecar | None) -> OnnxConfig:
    """The config with mean and std filled in: explicit values first, then the sidecar's, then ImageNet
    (ModelContractError for values that cannot normalise an image)."""
    mean = config.mean or (sidecar.mean if sidecar else IMAGENET_MEAN)
    std = config.std or (sidecar.std if sidecar else IMAGENET_STD)
    check_normalisation(mean, std, f"superpixel model {config.model_path}")
    return replace(config, mean=tuple(mean), std=tuple(std))
