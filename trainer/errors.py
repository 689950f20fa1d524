"""Errors of the trainer."""

from __future__ import annotations

from superflow.schemas.errors import SuperFlowError


class TrainerError(SuperFlowError):
    """Training cannot go on (bad shards, a NaN loss, an unreadable checkpoint)."""


class NonFiniteLossError(TrainerError):
    """A loss or gradient became NaN or infinite; the run stopped before the weights were touched."""


class CheckpointError(TrainerError):
    """A checkpoint or exported backbone is missing, unreadable, of another format, or does not fit the run."""


class PortionFileError(TrainerError):
    """A data-portion list is not a list of scan tokens, or names repeated, validation or unknown scans."""


class AblationError(TrainerError):
    """An ablation cell cannot run or be read: its folder holds another config, or a cell failed."""
