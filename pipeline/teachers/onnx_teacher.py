"""A teacher served by onnxruntime from an ONNX file, and the export that writes such files.

Contract of the file: one input named `image` (B, 3, H, W) float32, normalised with the ImageNet mean and
std; one output (B, E, h, w) float32 with h = H / stride, w = W / stride. Files written by
`export_onnx` also carry metadata (`superflow.teacher_name`, `superflow.input_size`) so the teacher
keeps the name of the network it was exported from: a demo teacher stays "demo-random-init" through ONNX.
"""

from __future__ import annotations

import copy
import logging
import warnings
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

from superflow.pipeline.base.errors import CheckpointError, FeatureError
from superflow.pipeline.teachers.base import TorchTeacher, check_images, imagenet_preprocess
from superflow.schemas.atomic import atomic_path

logger = logging.getLogger(__name__)

INPUT_NAME = "image"
OUTPUT_NAME = "features"
META_NAME = "superflow.teacher_name"
META_INPUT_SIZE = "superflow.input_size"  # "H,W"


def export_onnx(teacher: TorchTeacher, path: str | Path, *, opset: int = 17) -> Path:
    """Write `teacher` as an ONNX file with a dynamic batch axis and the teacher's name in its metadata."""
    import onnx  # only exporting needs the onnx package; running needs onnxruntime alone

    path = Path(path)
    module = copy.deepcopy(teacher.module).cpu().eval()
    dummy = torch.zeros(1, 3, *teacher.input_size)
    # Written under a hidden temporary name and renamed when complete: a kill or a failed export leaves
    # no half-written file at `path` (an earlier file there stays as it was).
    with atomic_path(path) as tmp:
        with warnings.catch_warnings():
            # The TorchScript exporter (dynamo=False) is deprecated upstream but is the one that handles our
            # plain conv/attention graphs without extra dependencies; its notice is not actionable here.
            warnings.simplefilter("ignore", DeprecationWarning)
            # Shapes become constants when traced: intended, the file is exported for one input size.
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            torch.onnx.export(
                module,
                (dummy,),
                str(tmp),
                input_names=[INPUT_NAME],
                output_names=[OUTPUT_NAME],
                dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}},
                opset_version=opset,
                dynamo=False,
            )
        model = onnx.load(str(tmp))
        for key, value in ((META_NAME, teacher.name), (META_INPUT_SIZE, "{},{}".format(*teacher.input_size))):
            entry = model.metadata_props.add()
            entry.key, entry.value = key, value
        onnx.save(model, str(tmp))
    logger.info("exported teacher %s to %s", teacher.name, path)
    return path


class OnnxTeacher:
    """The Teacher Protocol on an onnxruntime session. See the module docstring for the file contract.

    `input_size` comes from the argument, else the file's metadata, else its static input shape. The
    feature dim and stride are read off one dummy run, so any conforming file works.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        input_size: tuple[int, int] | None = None,
        name: str | None = None,
        providers: list[str] | None = None,
    ) -> None:
        path = Path(path)
        if not path.is_file():
            raise CheckpointError(f"ONNX teacher file {path} does not exist")
        try:
            self._session = ort.InferenceSession(str(path), providers=providers or ["CPUExecutionProvider"])
        except Exception as error:  # onnxruntime raises its own untyped errors for bad files
            raise CheckpointError(f"cannot load ONNX teacher {path}: {error}") from error
        inputs, outputs = self._session.get_inputs(), self._session.get_outputs()
        if [i.name for i in inputs] != [INPUT_NAME] or len(outputs) != 1:
            raise FeatureError(
                f"{path}: expected one input named {INPUT_NAME!r} and one output, got inputs "
                f"{[i.name for i in inputs]} and {len(outputs)} outputs"
            )
        meta = self._session.get_modelmeta().custom_metadata_map
        self._input_size = input_size or _input_size_from(meta, inputs[0].shape, path)
        self._name = name or meta.get(META_NAME) or f"onnx:{path.stem}"
        try:
            probe = self._run(np.zeros((1, 3, *self._input_size), np.float32))
        except Exception as error:  # onnxruntime's errors are untyped
            raise FeatureError(f"{path} does not run on a (1, 3, {self._input_size}) input: {error}") from error
        self._feature_dim, self._stride = _dim_and_stride(probe.shape, self._input_size, path)
        logger.info("ONNX teacher %s: E=%d stride=%d", self._name, self._feature_dim, self._stride)

    @property
    def name(self) -> str:
        return self._name

    @property
    def feature_dim(self) -> int:
        return self._feature_dim

    @property
    def stride(self) -> int:
        return self._stride

    @property
    def input_size(self) -> tuple[int, int]:
        return self._input_size

    def preprocess(self, image_rgb: np.ndarray) -> torch.Tensor:
        """(H0, W0, 3) uint8 RGB -> (3, H, W) float32 normalised (ImageNet mean/std)."""
        return imagenet_preprocess(image_rgb, self._input_size)

    def __call__(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) float32 normalised -> (B, E, h, w) float32 CPU tensor."""
        check_images(images, self._input_size, self._name)
        array = images.detach().cpu().numpy()
        return torch.from_numpy(self._run(np.ascontiguousarray(array)))

    def _run(self, images: np.ndarray) -> np.ndarray:
        (features,) = self._session.run(None, {INPUT_NAME: images})
        return np.asarray(features, dtype=np.float32)


def _input_size_from(meta: dict[str, str], shape: list[object], path: Path) -> tuple[int, int]:
    if META_INPUT_SIZE in meta:
        height, width = (int(v) for v in meta[META_INPUT_SIZE].split(","))
        return height, width
    if len(shape) == 4 and all(isinstance(v, int) for v in shape[2:]):
        return int(shape[2]), int(shape[3])  # type: ignore[arg-type]
    raise FeatureError(f"{path}: the input size is dynamic and not in the metadata; pass input_size=(H, W)")


def _dim_and_stride(shape: tuple[int, ...], input_size: tuple[int, int], path: Path) -> tuple[int, int]:
    if len(shape) != 4:
        raise FeatureError(f"{path}: the output must be (B, E, h, w), got shape {shape}")
    _, dim, rows, cols = shape
    height, width = input_size
    if rows == 0 or cols == 0 or height % rows or width % cols or height // rows != width // cols:
        raise FeatureError(f"{path}: output grid {rows}x{cols} is not an integer stride of input {height}x{width}")
    return int(dim), height // rows
