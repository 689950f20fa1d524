"""Label-fraction splits for few-shot fine-tuning (1%, 5%, 10%, 25%, 100% of the training scans, Table 2).

How a split is drawn (deterministic, nested, stratified by scene, never empty):

1. Scans are grouped by scene (scenes in order of first appearance, each scene's scans in the given
   time order). Scene s (of L_s scans) draws an offset ``u_s`` and a start ``w_s`` from the golden-ratio
   sequence ``frac(u0 + s / phi)`` (u0 and the second start from ``seed``).
2. Within a scene, scan i gets the within-scene rank r_i of ``frac(w_s + i / phi)``: the scans a scene
   gives first are spread over its time span (golden-ratio gaps, no bursts of consecutive scans).
3. Every scan gets the priority ``(r_i + u_s) / L_s``; the fraction-f split is the ``ceil(f * N)`` scans
   of smallest priority, returned in time order. A scene therefore gives about f * L_s scans (it is a
   stratified draw); with scenes of about one length (nuScenes: ~40 scans), a split smaller than the
   number of scenes takes at most one scan per scene.
4. Nesting follows from 3: every split is a prefix of one priority order (1% is inside 5%, etc.), and
   asking for other fractions does not move the scans of a given one.
5. Small data rounds *up* and never to zero: a split holds at least one scan. A peer's 1% split, drawn by
   ``floor``, is empty on small data (ANCHORS.md); on 3 scans every fraction here holds 1 to 3 scans.

The splits are written once to a JSON file (`write_splits`) and reused (`load_or_make_splits`), so every
run of a benchmark fine-tunes on the same scans even if this code changes.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from superflow.trainer.atomic import atomic_write_json
from superflow.schemas.errors import ArtifactNotFoundError, ConfigError, SchemaError, SchemaVersionError
from superflow.trainer.errors import TrainerError

logger = logging.getLogger(__name__)

DEFAULT_FRACTIONS: tuple[float, ...] = (0.01, 0.05, 0.10, 0.25, 1.0)
SPLITS_SCHEMA = "superflow.label_splits"
SPLITS_VERSION = 1
_INV_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True)
class LabelSplits:
    """The label-fraction splits of one training set, as stored in the splits file.

    Attributes:
        splits: fraction -> scan tokens of that split, in global time order.
        seed: the seed the splits were drawn with.
        num_scans: size of the scan universe (the training set).
        universe_sha256: digest of the sorted scan tokens of the universe (see `universe_digest`).
    """

    splits: dict[float, list[str]]
    seed: int
    num_scans: int
    universe_sha256: str


def universe_digest(tokens: Sequence[str]) -> str:
    """sha256 of the sorted, newline-joined tokens: the identity of a scan universe, independent of order."""
    return hashlib.sha256("\n".join(sorted(tokens)).encode("utf-8")).hexdigest()


def _split_size(fraction: float, num_scans: int) -> int:
    # Fraction(repr(f)) is the decimal the user wrote: 0.1 * 30 is 3.0000000000000004 in floats,
    # which ceil would turn into 4.
    return min(num_scans, max(1, math.ceil(Fraction(repr(fraction)) * num_scans)))


def _check_fractions(fractions: Sequence[float]) -> None:
    if not fractions:
        raise ConfigError("fractions must name at least one label fraction, e.g. (0.01, 0.05, 0.1, 0.25, 1.0)")
    for fraction in fractions:
        if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) or not 0 < fraction <= 1:
            raise ConfigError(f"a label fraction must be a number in (0, 1]; got {fraction!r} (write 1% as 0.01)")


def _time_order(scans: Sequence[tuple[str, str]]) -> tuple[list[str], list[int]]:
    """Tokens grouped by scene (scenes by first appearance, each scene's given order) and the scene sizes."""
    by_scene: dict[str, list[str]] = {}
    seen: set[str] = set()
    for entry in scans:
        if len(entry) != 2:
            raise TrainerError(f"each scan must be a (scene, scan token) pair; got {entry!r}")
        scene, token = entry
        if token in seen:
            raise TrainerError(f"scan token {token!r} appears twice; each training scan must be listed once")
        seen.add(token)
        by_scene.setdefault(scene, []).append(token)
    return [token for tokens in by_scene.values() for token in tokens], [len(t) for t in by_scene.values()]


def _priority_order(scene_sizes: Sequence[int], seed: int) -> NDArray[np.int64]:
    """Scan indices (in the grouped time order) sorted by the priority of steps 1-3 of the module docstring."""
    start_offset, start_within = np.random.default_rng(seed).random(2)
    sizes = np.asarray(scene_sizes, dtype=np.int64)
    scene_index = np.arange(sizes.size, dtype=np.float64)
    offset = np.mod(start_offset + scene_index * _INV_GOLDEN, 1.0)
    within_start = np.mod(start_within + scene_index * _INV_GOLDEN, 1.0)
    scene = np.repeat(np.arange(sizes.size), sizes)
    position = np.arange(scene.size) - np.repeat(np.cumsum(sizes) - sizes, sizes)
    within_key = np.mod(within_start[scene] + position * _INV_GOLDEN, 1.0)
    # Rank of each scan inside its scene by within_key: sort by (scene, key), then subtract scene starts.
    by_key = np.lexsort((within_key, scene))
    rank = np.empty(scene.size, dtype=np.int64)
    rank[by_key] = np.arange(scene.size) - np.repeat(np.cumsum(sizes) - sizes, sizes)
    priority = (rank + offset[scene]) / sizes[scene]
    return np.argsort(priority, kind="stable")


def make_fraction_splits(
    scans: Sequence[tuple[str, str]], fractions: Sequence[float] = DEFAULT_FRACTIONS, seed: int = 0
) -> dict[float, list[str]]:
    """Draw nested, scene-spread label-fraction splits of the training scans (see the module docstring).

    Args:
        scans: (scene, scan token) pairs of the training set, each scene's scans in time order.
        fractions: label fractions in (0, 1]; 1.0 is the full set.
        seed: picks the starts of the golden-ratio sequences; the same seed gives the same splits.
    Returns:
        fraction -> ``ceil(fraction * N)`` scan tokens (at least 1: small data rounds up), in global
        time order. A smaller fraction's split is a subset of every larger one's.
    Raises:
        TrainerError: no scans, a malformed entry, or a token listed twice.
        ConfigError: a fraction outside (0, 1].
    """
    _check_fractions(fractions)
    tokens, scene_sizes = _time_order(scans)
    if not tokens:
        raise TrainerError("no training scans to draw label splits from; check the training split")
    priority = _priority_order(scene_sizes, seed)
    splits: dict[float, list[str]] = {}
    for fraction in fractions:
        chosen = np.sort(priority[: _split_size(float(fraction), len(tokens))])
        splits[float(fraction)] = [tokens[i] for i in chosen]
        logger.debug("label split %.4g: %d of %d scans", fraction, chosen.size, len(tokens))
    return splits


def make_label_splits(
    scans: Sequence[tuple[str, str]], fractions: Sequence[float] = DEFAULT_FRACTIONS, seed: int = 0
) -> LabelSplits:
    """`make_fraction_splits` plus what the splits file records (seed, universe size and digest)."""
    splits = make_fraction_splits(scans, fractions, seed)
    tokens = [token for _, token in scans]
    return LabelSplits(splits=splits, seed=seed, num_scans=len(tokens), universe_sha256=universe_digest(tokens))


def write_splits(path: str | os.PathLike[str], splits: LabelSplits) -> Path:
    """Write the splits as one JSON document, atomically; returns the path."""
    document = {
        "schema": SPLITS_SCHEMA,
        "version": SPLITS_VERSION,
        "seed": splits.seed,
        "num_scans": splits.num_scans,
        "universe_sha256": splits.universe_sha256,
        # repr keeps the float exact, so read_splits gives back the same keys.
        "splits": {repr(float(fraction)): list(tokens) for fraction, tokens in splits.splits.items()},
    }
    final = Path(path)
    atomic_write_json(document, final)
    logger.info("wrote label splits %s (%s)", final, ", ".join(f"{f:g}: {len(t)}" for f, t in splits.splits.items()))
    return final


def read_splits(path: str | os.PathLike[str]) -> LabelSplits:
    """Read a file written by `write_splits`, checking its schema id and version."""
    final = Path(path)
    if not final.is_file():
        raise ArtifactNotFoundError(f"{final}: no label-splits file; make one with load_or_make_splits")
    try:
        document = json.loads(final.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise SchemaError(f"{final}: not a JSON label-splits file ({error}); delete it to draw new splits") from error
    if not isinstance(document, dict) or document.get("schema") != SPLITS_SCHEMA:
        raise SchemaError(f"{final}: not a {SPLITS_SCHEMA} document")
    if document.get("version") != SPLITS_VERSION:
        raise SchemaVersionError(
            f"{final}: label splits version {document.get('version')!r}, this code reads {SPLITS_VERSION}; "
            "delete the file to draw the splits again"
        )
    try:
        splits = {float(key): [str(token) for token in tokens] for key, tokens in document["splits"].items()}
        return LabelSplits(
            splits=splits,
            seed=int(document["seed"]),
            num_scans=int(document["num_scans"]),
            universe_sha256=str(document["universe_sha256"]),
        )
    except (KeyError, TypeError, ValueError, AttributeError) as error:
        raise SchemaError(f"{final}: malformed label-splits file ({error!r}); delete it to draw new splits") from error


def load_or_make_splits(
    path: str | os.PathLike[str],
    scans: Sequence[tuple[str, str]],
    fractions: Sequence[float] = DEFAULT_FRACTIONS,
    seed: int = 0,
) -> LabelSplits:
    """Reuse the splits file at ``path`` if it exists, else draw the splits and write it.

    Raises:
        TrainerError: the file was drawn from another scan universe (other training scans).
        ConfigError: the file was drawn with another seed, or lacks a requested fraction.
    """
    final = Path(path)
    if not final.exists():
        return read_splits(write_splits(final, make_label_splits(scans, fractions, seed)))
    stored = read_splits(final)
    tokens = [token for _, token in scans]
    digest = universe_digest(tokens)
    if stored.num_scans != len(tokens) or stored.universe_sha256 != digest:
        raise TrainerError(
            f"{final} was drawn from {stored.num_scans} scans (sha256 {stored.universe_sha256[:12]}), but the "
            f"training set now has {len(tokens)} scans (sha256 {digest[:12]}). Splits of another training set "
            "would leak or miss scans: pass a new splits path, or delete this file to draw new splits."
        )
    if stored.seed != seed:
        raise ConfigError(f"{final} was drawn with seed {stored.seed}, not {seed}; pass seed={stored.seed} or a new path")
    missing = [f for f in fractions if float(f) not in stored.splits]
    if missing:
        raise ConfigError(
            f"{final} holds fractions {sorted(stored.splits)}, not {missing}; pass a new splits path to draw them"
        )
    logger.info("reusing label splits %s", final)
    return stored


def split_sizes(splits: Mapping[float, Sequence[str]]) -> dict[float, int]:
    """fraction -> number of scans, for logs and reports."""
    return {fraction: len(tokens) for fraction, tokens in splits.items()}
