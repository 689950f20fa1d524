"""Robustness under corruption: Robo3D's eight nuScenes-C corruptions at three severities, and the
mCE / mRR benchmark on top of the downstream evaluation. The table of corruptions is `table.CORRUPTIONS`;
`evaluate.evaluate_robustness` scores a trained model; docs/ROBUSTNESS.md says how to run it.

Modules: `base` (`Corrupted`, `ScanContext`, `CorruptionError`), one module per family of corruptions
(`fog`, `snow`, `wet_ground`, `noise`, `sensor`), `table` (`CORRUPTIONS`, `corrupt`, `parse_spec`),
`cache`, `dataset`, `reader` (`CorruptedReader`), `metrics` (CE, RR, mCE, mRR), `evaluate`.
Import a name from the module that defines it.
"""
