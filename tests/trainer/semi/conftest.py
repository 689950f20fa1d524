"""The downstream tests' tiny scans folders, reused for the semi-supervised tests."""

from __future__ import annotations

from tests.trainer.downstream.conftest import scans_dir, scans_master

__all__ = ["scans_dir", "scans_master"]
