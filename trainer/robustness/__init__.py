"""Robustness under corruption: Robo3D's eight nuScenes-C corruptions at three severities, and the
mCE / mRR benchmark on top of the downstream evaluation. The table of corruptions is `table.CORRUPTIONS`;
`evaluate.evaluate_robustness` scores a trained model; docs/ROBUSTNESS.md says how to run it."""

from superflow.trainer.robustness.base import Corrupted, CorruptionError, ScanContext
from superflow.trainer.robustness.table import CORRUPTIONS, NAMES, SEVERITIES, corrupt, parse_spec

__all__ = ["CORRUPTIONS", "NAMES", "SEVERITIES", "Corrupted", "CorruptionError", "ScanContext", "corrupt", "parse_spec"]
