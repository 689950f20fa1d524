"""The SemanticPOSS adapter (DATASETS.md section 5).

Layout (the annotation pipeline's, SemanticKITTI-like): `sequences/{00..05}/{velodyne/XXXXXX.bin,
labels/XXXXXX.label, tag/XXXXXX.tag, poses.txt, calib.txt}`. Formats:

- `.bin`: float32 x, y, z, intensity (N x 4), read by the KITTI layout's code; intensity is the sensor's
  0..255 byte as stored (not rescaled). Only range-image cells with a return are written.
- `.label`: int32 per point, **semantic id in the lower 16 bits, instance id in the upper 16** (the
  shared `.label` reader and mask), mapped with `semanticposs.yaml` (13 classes).
- `.tag`: one byte per cell of the sensor's 40 x 1800 range image, row-major, 1 where the cell produced
  a point; the points are in the order of the 1-cells, so `sum(tag) == N`. The adapter checks that
  (a tag that disagrees with its scan is a DataFileError naming both) and takes each point's beam from
  its row: `ring`, 0 = the lowest beam. Which end of the image is the top is UNVERIFIED, so the
  orientation is read from the scan itself (the rows whose points point lower get the lower rings).

Choices where the facts are UNVERIFIED (docs/datasets/semanticposs.md):
- poses: poses.txt/calib.txt are written by the annotation pipeline, whose generator says the pose is
  erroneous, and whether the release keeps them is unknown: `has_poses = False`, neither is read, records
  carry the identity, so temporal voting says it cannot vote.
- times: the release has no times.txt; scan i is at i * 0.1 s (the Pandora's 10 Hz, UNVERIFIED).
- split: train 00, 01, 02, 04, 05 / valid 03 (COSMIX and a second config; CENet validates on 02 instead:
  pass `dataset.scenes=[02]` for that).
Sensor: Hesai Pandora, `BEAMS` = 40 (the generator's 40-row range image).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from superflow.pipeline.base.errors import DataFileError, DatasetError
from superflow.pipeline.base.records import KeyframeRecord
from superflow.pipeline.datasets.files import MAX_POINTS, read_regular
from superflow.pipeline.datasets.kitti_layout.adapter import SequenceAdapter, select_sequences
from superflow.pipeline.datasets.kitti_layout.sequences import KittiScan, SequenceLayout, SequenceReader
from superflow.pipeline.datasets.label_config import resolve_label_config

DATASET_NAME = "semanticposs"
BEAMS = 40  # rows of the Pandora's range image (the .tag grid): 40 x 1800
TAG_DIR = "tag"
LABEL_CONFIGS = Path(__file__).parent
DEFAULT_LABEL_CONFIG = "semanticposs"
SPLITS: dict[str, tuple[str, ...]] = {"train": ("00", "01", "02", "04", "05"), "valid": ("03",)}

POSS_LAYOUT = SequenceLayout(
    dataset=DATASET_NAME, title="SemanticPOSS", splits=SPLITS, poses=False, times=False, frame_period_s=0.1,
    root_hint="the SemanticPOSS folder holding sequences/ (or dataset/sequences/)",
    points_hint="re-extract the SemanticPOSS sequence",
)


def tag_path(velodyne_path: Path) -> Path:
    """The `.tag` file beside a scan: `sequences/NN/tag/XXXXXX.tag` for `sequences/NN/velodyne/XXXXXX.bin`."""
    return velodyne_path.parent.parent / TAG_DIR / f"{velodyne_path.stem}.tag"


def read_tag(path: Path, n_points: int) -> np.ndarray:
    """(n_points,) int64 range-image row (0..BEAMS-1, as stored) of each point, from its `.tag` file.

    Raises:
        DataFileError: the file is missing, not a regular file (a FIFO, a device: refused unread), larger
            than MAX_POINTS bytes, not BEAMS rows of bytes, holds a value other than 0/1, or marks another
            number of cells than the scan has points.
    """
    cells = read_regular(path, max_bytes=MAX_POINTS, what="tag file",
                         cap_reason=f"one byte per cell of a range image of at most {MAX_POINTS} cells")
    if cells.size == 0 or cells.size % BEAMS != 0:
        raise DataFileError(f"tag file {path} has {cells.size} bytes, not {BEAMS} rows of cells (40 x 1800 = 72000 "
                            "in SemanticPOSS); it is truncated")
    if cells.max() > 1:
        raise DataFileError(f"tag file {path} holds values other than 0 and 1 ({int(cells.max())}); it is corrupt")
    cells_set = np.flatnonzero(cells)
    if cells_set.size != n_points:
        raise DataFileError(f"tag file {path} marks {cells_set.size} cells but its scan has {n_points} points; the "
                            "tag belongs to another scan, or one of the two files is truncated")
    return cells_set // (cells.size // BEAMS)


def rings_from_rows(rows: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """(N,) uint8 ring of each point, 0 = the lowest beam: the rows as stored, or flipped when the scan's
    points point lower at higher rows (the range image stores the top beam first)."""
    elevation = np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1]))
    top_first = rows.size > 1 and np.ptp(rows) > 0 and np.corrcoef(rows, elevation)[0, 1] < 0
    return (BEAMS - 1 - rows if top_first else rows).astype(np.uint8)


class SemanticPossAdapter(SequenceAdapter):
    """The sequences of one SemanticPOSS root (those of the official `split` -- train, valid -- or of
    `scenes`, if given), with the learning map `label_config` names (default: semanticposs)."""

    def __init__(self, dataroot: Path | str, *, split: str = "", scenes: tuple[str, ...] = (),
                 label_config: str = "") -> None:
        config = resolve_label_config(label_config, folder=LABEL_CONFIGS, default=DEFAULT_LABEL_CONFIG,
                                      dataset=DATASET_NAME)
        reader = SequenceReader(dataroot, POSS_LAYOUT, learning_map=config.learning_map,
                                class_names=config.class_names)
        for sequence in select_sequences(reader, split, scenes):
            folder = reader.sequence_dir(sequence) / TAG_DIR
            if not folder.is_dir():
                raise DatasetError(f"{folder} is missing: every SemanticPOSS sequence holds a {TAG_DIR}/ folder of "
                                   "XXXXXX.tag range-image masks beside velodyne/ and labels/; extract it into this "
                                   "root (docs/datasets/semanticposs.md)")
        self.label_config = config
        super().__init__(reader, split=split, scenes=scenes)

    def ring(self, record: KeyframeRecord, points: np.ndarray) -> np.ndarray:
        """The beam of each point, from the scan's tag file (see the module docstring)."""
        rows = read_tag(tag_path(record.lidar_path), points.shape[0])
        return rings_from_rows(rows, points[:, :3].astype(np.float64))

    def scan_files(self, s: KittiScan) -> list[Path]:
        return [*super().scan_files(s), tag_path(s.velodyne_path)]
