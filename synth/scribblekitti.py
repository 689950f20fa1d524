"""A small ScribbleKITTI-format dataset: the synthetic SemanticKITTI (`kitti.py`) plus scribbles.

`write_synthetic_scribblekitti(out)` writes what `kitti.write_synthetic_kitti` writes (velodyne,
dense labels/, calib, poses, times under `out/dataset/sequences/NN/`) and, for each train sequence
(00-07, 09, 10), `scribbles/XXXXXX.label` beside `labels/`, as ScribbleKITTI's archive extracts
(DATASETS.md section 3). The trap: a train sequence holds BOTH folders, and only the scribbles are its
training labels; the validation sequence 08 has the dense labels only.

A scribble file is SemanticKITTI's `.label` format (one uint32 per point, raw SemanticKITTI id in
the lower 16 bits): strokes, i.e. runs of consecutive points in firing order (a vertical stripe of
beams, column after column), keep their dense semantic id (instance bits cleared), about
`scribble_share` of the points in all (ScribbleKITTI: 8.06 %); every other point is 0 (unlabeled).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from superflow.pipeline.datasets.semantickitti.constants import SPLITS
from superflow.schemas.atomic import atomic_write_bytes
from superflow.schemas.errors import ConfigError
from superflow.synth.kitti import SyntheticKitti, write_synthetic_kitti

logger = logging.getLogger(__name__)

SCRIBBLE_SHARE = 0.08
STROKE_POINTS = (20, 120)  # points per stroke, drawn uniformly


@dataclass(frozen=True)
class SyntheticScribbleKitti:
    """What `write_synthetic_scribblekitti` wrote: the synthetic SemanticKITTI (`kitti`, its root the
    folder holding `sequences/`) and the sequences given scribbles."""

    kitti: SyntheticKitti
    scribbled: tuple[str, ...]

    @property
    def root(self) -> Path:
        return self.kitti.root


def scribbles(dense: np.ndarray, rng: np.random.Generator, share: float) -> np.ndarray:
    """(N,) uint32 scribble words from (N,) dense words: strokes of consecutive points keep their semantic
    id (no instance), about `share` of the points; the rest 0."""
    out = np.zeros_like(dense, dtype=np.uint32)
    budget = int(round(share * dense.size))
    labelled = 0
    while labelled < budget:
        length = int(rng.integers(*STROKE_POINTS))
        start = int(rng.integers(0, max(dense.size - length, 1)))
        stroke = slice(start, start + length)
        labelled += int(np.count_nonzero(out[stroke] == 0))
        out[stroke] = dense[stroke] & 0xFFFF
    return out


def write_synthetic_scribblekitti(out: Path | str, *, sequences: Sequence[str] = ("00", "08"),
                                  scans_per_sequence: int = 2, seed: int = 0, azimuth_steps: int = 360,
                                  scribble_share: float = SCRIBBLE_SHARE) -> SyntheticScribbleKitti:
    """Write a ScribbleKITTI-format dataset under `out/dataset/sequences/`; same arguments -> same bytes.

    Args:
        out, sequences, scans_per_sequence, seed, azimuth_steps: as `kitti.write_synthetic_kitti` (64 beams).
        scribble_share: the share of points a scribble file labels, in (0, 1].

    Raises:
        ConfigError: a bad argument.
    """
    if not 0.0 < scribble_share <= 1.0:
        raise ConfigError(f"synthetic ScribbleKITTI: scribble_share must lie in (0, 1], got {scribble_share}")
    kitti = write_synthetic_kitti(out, sequences=sequences, scans_per_sequence=scans_per_sequence, seed=seed,
                                  azimuth_steps=azimuth_steps)
    scribbled = tuple(s for s in kitti.sequences if s in SPLITS["train"])
    for sequence in scribbled:
        folder = kitti.root / "sequences" / sequence
        for i in range(scans_per_sequence):
            dense = np.fromfile(folder / "labels" / f"{i:06d}.label", dtype="<u4")
            words = scribbles(dense, np.random.default_rng([seed, int(sequence), i, 29]), scribble_share)
            atomic_write_bytes(folder / "scribbles" / f"{i:06d}.label", words.astype("<u4").tobytes())
    logger.info("synthetic ScribbleKITTI %s: scribbles in %s", kitti.root, list(scribbled))
    return SyntheticScribbleKitti(kitti=kitti, scribbled=scribbled)
