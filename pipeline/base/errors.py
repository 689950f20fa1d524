"""Errors of the preprocessing pipeline: bad datasets, bad calibration, failed stages."""

from __future__ import annotations

import errno

from superflow.schemas.errors import SuperFlowError

# Defined with the project's one lock in `superflow.schemas` (the trainer takes it too); re-exported here.
from superflow.schemas.errors import OutputLockedError  # noqa: E402,F401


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


class DiskError(SuperFlowError):
    """A file could not be written or read for a reason outside the data: a read-only or full disk,
    missing permissions, an I/O error. The run stops (nothing is quarantined); fix it and re-run."""


_ADVICE = {
    errno.ENOSPC: "free some space on that disk (or use --out on another one) and run the same command again",
    errno.EDQUOT: "free some of your disk quota (or use --out on another disk) and run the same command again",
    errno.EROFS: "the disk is mounted read-only: use --out on a writable disk, or remount it, and run again",
    errno.EACCES: "give this user write permission there (or use another --out) and run the same command again",
    errno.EPERM: "give this user write permission there (or use another --out) and run the same command again",
}


def disk_error(exc: OSError, doing: str) -> DiskError:
    """One clear line for an OSError: what failed, on which file, and what to do about it.

    `doing` says what the pipeline was doing ("stage 'write' on unit 'scene-0001-000'").
    """
    where = exc.filename if exc.filename is not None else "(no file named)"
    what = exc.strerror or type(exc).__name__
    advice = _ADVICE.get(exc.errno or -1, "check that disk and that path, then run the same command again")
    return DiskError(f"{doing}: cannot write or read {where}: {what} [errno {exc.errno}]; {advice} "
                     "(finished work is kept)")

class ExportError(SuperFlowError):
    """A vision model cannot be exported to the superpixel ONNX contract: missing or mismatched weights,
    a hub id that cannot be fetched, a vocabulary without a label table, or a failed export or check."""
