"""Errors of the trainer."""

from __future__ import annotations

from superflow.schemas.errors import SuperFlowError


class TrainerError(SuperFlowError):
    """Training cannot go on (bad shards, a NaN loss, an unreadable checkpoint)."""
