"""`superflow-train predict`: a trained model's predictions of every point, in a benchmark's own format.

* `run`: `predict_folder`, which scans are predicted and how (as `evaluate` scores them);
* `formats`: the explicit list of formats (`FORMATS`): ``nuscenes-lidarseg``, ``semantickitti``;
* `nuscenes`, `semantickitti`: one writer each; `base`: what the writers share, including the check that
  a stored scan is its dataset file's cloud, point for point.
"""
