"""`describe_data`: what an output folder holds, for the training loop to size its model and schedule."""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import numpy as np

from superflow.schemas import SHARD, open_group
from superflow.trainer.data.index import DataIndex, load_index
from superflow.trainer.data.reader import FEATURES_HINT
from superflow.trainer.errors import TrainerError

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class DataSummary:
    """A dataset summary.

    Attributes:
        num_samples: ok samples (the ones the loader streams).
        num_shards: shards holding them.
        num_quarantined: frames the pipeline left out.
        feature_dim: E, the teacher feature dimension.
        superpixel_backend: e.g. "slic".
        teacher: e.g. "dinov2_vitb14".
        semantic: superpixels carry a class id (class_id >= 0), as semantic backends give.
        superpixels_per_sample: M when every sample has the same number of superpixels (semantic
            backends: the class vocabulary K), else None.
        num_sweeps: previous sweeps in the dense cloud (the largest over the shards read).
    """

    num_samples: int
    num_shards: int
    num_quarantined: int
    feature_dim: int
    superpixel_backend: str
    teacher: str
    semantic: bool
    superpixels_per_sample: int | None
    num_sweeps: int


def describe_data(data_dir: str | os.PathLike[str], *, index: DataIndex | None = None) -> DataSummary:
    """Summarise `data_dir` from frames.parquet and the first shard (same errors as the loader)."""
    index = index if index is not None else load_index(data_dir)
    path = index.shard_path(0)
    if not (path / "features").is_dir():
        raise TrainerError(f"{path}: the shard has no features/ group; " + FEATURES_HINT)
    group = open_group(path, SHARD)  # SchemaVersionError passes through: it names the stage to re-run
    feature_dim = int(group.attrs["feature_dim"])
    if feature_dim <= 0:
        raise TrainerError(f"{path}: teacher features have dimension E={feature_dim}; " + FEATURES_HINT)
    class_id = np.asarray(group["superpixels/class_id"][...])
    summary = DataSummary(
        num_samples=index.num_samples,
        num_shards=len(index.shards),
        num_quarantined=index.num_quarantined,
        feature_dim=feature_dim,
        superpixel_backend=index.superpixel_backend,
        teacher=index.teacher,
        semantic=bool(class_id.size) and bool(np.all(class_id >= 0)),
        superpixels_per_sample=index.superpixels_per_sample,
        num_sweeps=int(group.attrs["num_sweeps"]),
    )
    logger.info("data in %s: %s", index.root, summary)
    return summary
