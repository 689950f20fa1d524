"""The files a teacher reads, for the run's fingerprint and its preflight (no torch imported).

A `.pth` / `.onnx` teacher reads its one checkpoint file; the `hf` teacher reads its folder's
config.json and safetensors weights (`hf_source.py`); the demo teacher reads nothing.
"""

from __future__ import annotations

from pathlib import Path

from superflow.pipeline.base.errors import CheckpointError
from superflow.pipeline.teachers.hf_source import (
    HF_TEACHER_NAME,
    hf_teacher_files,
    read_hf_config,
    resolve_hf_folder,
    weight_files,
)
from superflow.pipeline.teachers.settings import TeacherConfig
from superflow.schemas.errors import ConfigError

NO_FILES_TEACHERS = ("demo",)


def teacher_files(config: TeacherConfig) -> tuple[str, ...]:
    """The paths whose size and mtime make the teacher's fingerprint (a missing one stats as absent)."""
    if not config.checkpoint:
        return ()
    if config.name == HF_TEACHER_NAME:
        return hf_teacher_files(config.checkpoint)
    return (config.checkpoint,)


def check_teacher_inputs(config: TeacherConfig) -> None:
    """Refuse, before any work, a teacher whose weights are not there.

    Raises:
        ConfigError: naming `features.teacher.checkpoint` and what to pass instead.
    """
    if config.name in NO_FILES_TEACHERS:
        return
    if config.name == HF_TEACHER_NAME:
        _check_hf(config.checkpoint)
        return
    if not config.checkpoint or not Path(config.checkpoint).is_file():
        raise ConfigError(f"features.teacher.checkpoint={config.checkpoint!r} is not a file: teacher "
                          f"{config.name!r} needs its released weights (nothing is downloaded); "
                          "or use features.teacher.name=demo for a labelled random-init run")


def _check_hf(location: str | None) -> None:
    if not location:
        raise ConfigError(f"features.teacher.name={HF_TEACHER_NAME} needs features.teacher.checkpoint=<a Hugging "
                          "Face model folder, or a hub id in the local cache such as facebook/dinov2-base>")
    try:
        source = resolve_hf_folder(location)
        read_hf_config(source)
        weight_files(source)
    except CheckpointError as error:
        raise ConfigError(f"features.teacher.checkpoint={location!r}: {error}") from error
