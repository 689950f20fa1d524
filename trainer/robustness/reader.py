"""`CorruptedReader`: reads scans like `ScanReader` and corrupts each one on the way out.

Every scan is corrupted with its own seed, derived from (seed, corruption, severity, token) by
`table.scan_seed`, so a scan is the same whether it is being scored or lends its prediction to a
neighbour's temporal vote: the t-1 and t+1 scans get the same corruption, each with its own seed.
"""

from __future__ import annotations

import logging

import numpy as np
import zarr
from numpy.typing import NDArray

from superflow.trainer.downstream.scans import Scan, ScanIndex, ScanReader
from superflow.trainer.robustness.base import NUM_COLUMNS, ScanContext
from superflow.trainer.robustness.dataset import intensity_scale, num_beams, rings_of, scan_context
from superflow.trainer.robustness.table import corrupt, scan_seed

logger = logging.getLogger(__name__)


class RingReader:
    """``points/ring`` of a scan (the downstream `Scan` does not carry it); each group opened once."""

    def __init__(self, index: ScanIndex) -> None:
        self.index = index
        self._refs = index.by_token()
        self._groups: dict[str, tuple[zarr.Group, NDArray[np.int64]]] = {}

    def read(self, token: str) -> NDArray[np.int64]:
        """(N,) int64 stored rings of scan ``token``."""
        ref = self._refs[token]
        if ref.group not in self._groups:
            group = zarr.open_group(self.index.root / ref.group, mode="r", zarr_format=3)
            self._groups[ref.group] = (group, np.asarray(group["points/offsets"][...], dtype=np.int64))
        group, offsets = self._groups[ref.group]
        return np.asarray(group["points/ring"][int(offsets[ref.index]):int(offsets[ref.index + 1])], dtype=np.int64)


class CorruptedReader:
    """`ScanReader.read`, then corruption (name, severity) with the scan's derived seed."""

    def __init__(self, reader: ScanReader, name: str, severity: str, *, seed: int,
                 context: ScanContext | None = None) -> None:
        self.reader, self.name, self.severity, self.seed = reader, name, severity, seed
        index = reader.index
        self.context = context or scan_context(index.class_names, index.dataset)
        self.beams = num_beams(index.dataset)
        self.scale = intensity_scale(index.dataset)
        self.rings = RingReader(index)
        self.derived_rings = False

    def points(self, token: str) -> tuple[Scan, NDArray[np.float32]]:
        """The clean scan and its (N, 5) corruption input (intensity on the 0..255 scale, ring)."""
        scan = self.reader.read(token)
        stored = self.rings.read(token)
        rings = rings_of(scan.xyz, stored, self.beams)
        self.derived_rings = self.derived_rings or bool(stored.size and int(stored.max()) == 0)
        points = np.empty((scan.xyz.shape[0], NUM_COLUMNS), dtype=np.float32)
        points[:, :3] = scan.xyz
        points[:, 3] = scan.intensity * self.scale
        points[:, 4] = rings
        return scan, points

    def read(self, token: str) -> Scan:
        """Scan ``token``, corrupted."""
        scan, points = self.points(token)
        rng = np.random.default_rng(scan_seed(self.seed, self.name, self.severity, token))
        out = corrupt(points, scan.label, name=self.name, severity=self.severity, context=self.context, rng=rng)
        logger.debug("%s %s %s: %d -> %d points (%d moved)", token, self.name, self.severity, points.shape[0],
                     out.num_points, int(out.moved.sum()))
        return Scan(token=token, xyz=np.ascontiguousarray(out.points[:, :3]),
                    intensity=np.ascontiguousarray(out.points[:, 3] / self.scale), label=out.labels,
                    global_from_lidar=scan.global_from_lidar)
