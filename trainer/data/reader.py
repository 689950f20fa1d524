"""Read one sample of one shard into `FrameArrays`: the only module of `trainer.data` that opens a shard.

A `ShardReader` opens (and validates) its Zarr group on first use, inside the worker process that reads
it, and keeps the array handles and the small offsets arrays for the samples that follow.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import zarr

from superflow.schemas import SHARD, open_group, read_rows, row_source
from superflow.schemas.zarr_files import ShardedArrayReader
from superflow.trainer.data.arrays import CloudArrays, FrameArrays, dense_sweep_mask, point_features
from superflow.trainer.errors import TrainerError

logger = logging.getLogger(__name__)

# The teacher runs in the pipeline's superpixels stage (its maps are pooled by `features`, written by
# `write`): only a run from there rebuilds the shards' features.
FEATURES_HINT = (
    "rebuild the shards' teacher features: `superflow-pipeline run --from-stage superpixels --force` "
    "(the teacher runs in the superpixels stage)"
)
_SPARSE = ("points/xyz", "points/intensity", "points/label", "points/superpoint")
_DENSE = ("dense/xyz", "dense/intensity", "dense/time_lag_s", "dense/superpoint")
_SUPERPIXELS = (
    "features/pooled", "superpixels/pixel_count", "superpixels/point_count", "superpixels/class_id"
)


def _offsets_of(key: str) -> str:
    """The offsets array that splits ``key``'s rows into samples, as SHARD declares it; a declared copy
    (features/offsets ``equal_to`` superpixels/offsets) reads as its original, so one array is read."""
    offsets = SHARD.array(key).offsets
    return SHARD.array(offsets).equal_to or offsets


_OFFSETS_OF = {key: _offsets_of(key) for key in _SPARSE + _DENSE + _SUPERPIXELS}
_OFFSETS = tuple(dict.fromkeys(_OFFSETS_OF.values()))
_MAX_SPAN = 4  # read neighbours one by one when they lie further apart than this (never, in practice)


class ShardReader:
    """Reads samples of one shard.

    Args:
        path: the shard's Zarr group.
        expected_tokens: index_in_shard -> sample token, from frames.parquet; checked against the
            shard's `sample_tokens` attribute when the shard is opened.
        load_dense: read the dense cloud too.
        max_dense_sweeps: see `DataConfig.max_dense_sweeps`.
        intensity_scale: factor applied to the stored intensity.
    """

    def __init__(
        self,
        path: Path,
        expected_tokens: Mapping[int, str],
        *,
        load_dense: bool,
        max_dense_sweeps: int | None,
        intensity_scale: float,
    ) -> None:
        self.path = path
        self._expected = dict(expected_tokens)
        self._load_dense = load_dense
        self._max_dense_sweeps = max_dense_sweeps
        self._intensity_scale = intensity_scale
        self._arrays: dict[str, zarr.Array | ShardedArrayReader] = {}
        self._offsets: dict[str, np.ndarray] = {}
        self._tokens: list[str] = []

    def read(self, index: int) -> FrameArrays:
        """Sample `index` (its position in the shard) as numpy arrays; ids stay sample-local."""
        return self.read_many([index])[0]

    def read_many(self, indices: Sequence[int]) -> list[FrameArrays]:
        """Several samples, e.g. a temporal triplet (i - 1, i, i + 1).

        Close indices are read with one slice per array spanning them all: a zarr read costs about the
        same for one sample as for three neighbours sharing the same chunks.
        """
        if not self._arrays:
            self._open()
        for index in indices:
            if not 0 <= index < len(self._tokens):
                raise TrainerError(
                    f"{self.path}: sample index {index} outside 0..{len(self._tokens) - 1}; frames.parquet "
                    "and the shard disagree: re-run `superflow-pipeline run --stage write --force`"
                )
        lo, hi = min(indices), max(indices)
        if hi - lo >= _MAX_SPAN:
            return [self.read_many([index])[0] for index in indices]
        keys = _SPARSE + _SUPERPIXELS + (_DENSE if self._load_dense else ())
        span = {key: self._read_span(key, lo, hi) for key in keys}
        return [self._frame(span, index, lo) for index in indices]

    def _read_span(self, key: str, lo: int, hi: int) -> np.ndarray:
        offsets = self._offsets[_OFFSETS_OF[key]]
        # A chunk that fails its checksum or does not decode is one CorruptChunkError naming the
        # shard and the array (the training loop stops with that line).
        rows = slice(int(offsets[lo]), int(offsets[hi + 1]))
        return read_rows(self._arrays[key], key, SHARD, str(self.path), rows)

    def _frame(self, span: Mapping[str, np.ndarray], index: int, lo: int) -> FrameArrays:
        def rows(key: str) -> np.ndarray:
            offsets = self._offsets[_OFFSETS_OF[key]]
            base = int(offsets[lo])
            return span[key][int(offsets[index]) - base : int(offsets[index + 1]) - base]

        sparse = CloudArrays(
            xyz=rows("points/xyz"),
            features=point_features(rows("points/intensity"), None, self._intensity_scale),
            superpoint=rows("points/superpoint"),
            label=rows("points/label"),
        )
        dense = None
        if self._load_dense:
            dense = self._dense(
                rows("dense/xyz"), rows("dense/intensity"), rows("dense/time_lag_s"), rows("dense/superpoint")
            )
        return FrameArrays(
            token=self._tokens[index],
            sparse=sparse,
            dense=dense,
            pooled=rows("features/pooled"),
            pixel_count=rows("superpixels/pixel_count"),
            point_count=rows("superpixels/point_count"),
            class_id=rows("superpixels/class_id"),
            aug_from_lidar=np.eye(4),
        )

    def _dense(
        self, xyz: np.ndarray, intensity: np.ndarray, lag: np.ndarray, superpoint: np.ndarray
    ) -> CloudArrays:
        keep = dense_sweep_mask(lag, self._max_dense_sweeps)
        if keep is not None:
            xyz, intensity, lag, superpoint = xyz[keep], intensity[keep], lag[keep], superpoint[keep]
        return CloudArrays(
            xyz=xyz,
            features=point_features(intensity, lag, self._intensity_scale),
            superpoint=superpoint,
            label=np.zeros(xyz.shape[0], dtype=np.uint8),  # the dense cloud carries no labels
        )

    def _open(self) -> None:
        # Checked before open_group so a missing teacher output names the features stage, not `write`.
        if not (self.path / "features").is_dir():
            raise TrainerError(
                f"{self.path}: the shard has no features/ group (teacher features were never pooled); "
                + FEATURES_HINT
            )
        group = open_group(self.path, SHARD)  # SchemaVersionError passes through: it names the stage
        tokens = list(group.attrs["sample_tokens"])
        if not tokens:
            raise TrainerError(
                f"{self.path}: the shard holds no sample although frames.parquet lists samples in it; "
                "re-run `superflow-pipeline run --stage write --force`"
            )
        feature_dim = int(group.attrs["feature_dim"])
        if feature_dim <= 0:
            raise TrainerError(
                f"{self.path}: teacher features have dimension E={feature_dim}; " + FEATURES_HINT
            )
        for index, token in self._expected.items():
            if index >= len(tokens) or tokens[index] != token:
                found = tokens[index] if index < len(tokens) else "nothing"
                raise TrainerError(
                    f"{self.path}: frames.parquet puts sample {token} at index {index}, the shard holds "
                    f"{found} there; re-run `superflow-pipeline run --stage write --force`"
                )
        keys = _SPARSE + _SUPERPIXELS + (_DENSE if self._load_dense else ())
        self._arrays = {key: row_source(group, self.path, key) for key in keys}
        self._offsets = {key: read_rows(group[key], key, SHARD, str(self.path)) for key in _OFFSETS}
        self._tokens = tokens
        logger.debug("opened %s (%d samples, E=%d)", self.path, len(tokens), feature_dim)
