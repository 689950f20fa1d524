"""Errors of the preprocessing pipeline: bad datasets, bad calibration, failed stages."""

from __future__ import annotations

from superflow.schemas.errors import SuperFlowError


class DatasetError(SuperFlowError):
    """A dataset on disk is malformed: a missing table, file or record."""


class MissingTableError(DatasetError):
    """A required table (for example nuScenes `sample_data.json`) is absent or unreadable."""


class MissingRecordError(DatasetError):
    """A token refers to a record that its table does not hold (for example a missing ego pose)."""


class DataFileError(DatasetError):
    """A data file (point cloud, label file, image) is missing, truncated or corrupt."""


class PathOutsideDatarootError(DatasetError):
    """A table row points to a file outside the dataroot."""


class CalibrationError(DatasetError):
    """A calibration or pose is invalid (for example a rotation that is not a unit quaternion)."""


class StageError(SuperFlowError):
    """A pipeline stage failed or the stage graph is malformed (cycle, duplicate output)."""


class SuperpixelError(StageError):
    """A superpixel backend got an invalid image or config, or built an invalid result."""


class ModelContractError(SuperpixelError):
    """An ONNX model or its text-embedding file does not match the superpixel backend's contract."""


class FeatureError(SuperFlowError):
    """The features stage got malformed input: an image, feature map or segment map of the wrong shape or
    dtype, an unknown teacher option, or an ONNX model whose inputs and outputs are not the expected ones."""


class CheckpointError(FeatureError):
    """A teacher checkpoint is missing or unreadable, or its keys or shapes do not match the architecture."""


class ExportError(SuperFlowError):
    """A vision model cannot be exported to the superpixel ONNX contract: missing or mismatched weights,
    a hub id that cannot be fetched, a vocabulary without a label table, or a failed export or check."""
