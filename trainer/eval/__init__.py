"""Downstream evaluation primitives: mIoU, temporal voting (paper Sec. 4.4), Lovasz loss, label splits, reports.

Every module here is a set of pure functions on torch tensors or numpy arrays; only `splits` reads and
writes a file (one JSON document) and only `report` draws images. Nothing here imports
`superflow.pipeline`: the trainer and the pipeline share only the shard schemas.
"""

from __future__ import annotations

from superflow.trainer.eval.lovasz import lovasz_softmax
from superflow.trainer.eval.metrics import SegmentationMeter, confusion_matrix, iou_per_class, mean_iou
from superflow.trainer.eval.report import paper_table, plot_bev, plot_per_class_iou
from superflow.trainer.eval.splits import (
    DEFAULT_FRACTIONS,
    LabelSplits,
    load_or_make_splits,
    make_fraction_splits,
    make_label_splits,
    read_splits,
    write_splits,
)
from superflow.trainer.eval.voting import VotingResult, nearest_within_radius, temporal_voting, to_global

__all__ = [
    "DEFAULT_FRACTIONS",
    "LabelSplits",
    "SegmentationMeter",
    "VotingResult",
    "confusion_matrix",
    "iou_per_class",
    "load_or_make_splits",
    "lovasz_softmax",
    "make_fraction_splits",
    "make_label_splits",
    "mean_iou",
    "nearest_within_radius",
    "paper_table",
    "plot_bev",
    "plot_per_class_iou",
    "read_splits",
    "temporal_voting",
    "to_global",
    "write_splits",
]
