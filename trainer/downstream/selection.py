"""Which scans train and which validate: held-out validation scenes, then a label-fraction split file.

1. Validation = every scan of the scenes named in ``data.val_scenes``; when none is named, the last
   scene by sorted scene name (the synthetic world's last scene, e.g. ``scene-0002`` of two). A folder
   of one scene has nothing to hold out: it trains and validates on that scene (a smoke test only,
   logged as a warning).
2. The training universe = every other scan, grouped by scene in time order.
3. The fraction-f training scans come from the label-splits file (`trainer.eval.splits`): written once
   (default ``<data>/label_splits.json``, or ``<run>/label_splits.json`` when the data folder is not
   writable) and reused by every later run, so all runs of a benchmark fine-tune on the same scans.
   The file always holds the paper's fractions (1, 5, 10, 25, 100%) plus the one asked for.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from superflow.schemas.errors import ConfigError
from superflow.trainer.downstream.scans import ScanIndex, ScanRef
from superflow.trainer.eval.splits import DEFAULT_FRACTIONS, load_or_make_splits

logger = logging.getLogger(__name__)

SPLIT_FILE_NAME = "label_splits.json"


@dataclass(frozen=True)
class ScanSelection:
    """The scans of one downstream run.

    Attributes:
        val_scenes: the held-out scene names.
        val: validation scans, in time order per scene.
        universe: the training scans a fraction is drawn from.
        train: the fraction's scans (time order).
        fraction: the label fraction.
        split_file: the splits file used.
    """

    val_scenes: tuple[str, ...]
    val: tuple[ScanRef, ...]
    universe: tuple[ScanRef, ...]
    train: tuple[ScanRef, ...]
    fraction: float
    split_file: Path


def validation_scenes(index: ScanIndex, requested: Sequence[str]) -> tuple[str, ...]:
    """The validation scene names: ``requested`` (checked to exist), else the last scene by sorted name."""
    scenes = index.scenes()
    if not requested:
        return (sorted(scenes)[-1],)
    unknown = [name for name in requested if name not in scenes]
    if unknown:
        raise ConfigError(f"validation scenes {unknown} are unknown scenes (data.val_scenes, or evaluate --val-scenes); "
                          f"scenes of {index.root}: {sorted(scenes)}")
    return tuple(dict.fromkeys(requested))


def time_ordered(refs: Sequence[ScanRef]) -> list[ScanRef]:
    """Scans grouped by scene (first appearance), each scene's scans by timestamp."""
    first = {scene: i for i, scene in reversed(list(enumerate(r.scene for r in refs)))}
    return sorted(refs, key=lambda r: (first[r.scene], r.timestamp_us))


def default_split_file(data_dir: Path, run_dir: Path | None) -> Path:
    """``<data>/label_splits.json``, or ``<run>/label_splits.json`` when the data folder is read-only."""
    if os.access(data_dir, os.W_OK) or run_dir is None:
        return data_dir / SPLIT_FILE_NAME
    logger.warning("%s is not writable: the label splits go to the run folder %s", data_dir, run_dir)
    return run_dir / SPLIT_FILE_NAME


def select_scans(
    index: ScanIndex,
    *,
    val_scenes: Sequence[str],
    fraction: float,
    split_file: Path,
    seed: int = 0,
) -> ScanSelection:
    """Hold out the validation scenes and take the ``fraction`` split of the rest (see the module docstring)."""
    held_out = validation_scenes(index, val_scenes)
    val = time_ordered([r for r in index.scans if r.scene in held_out])
    universe = time_ordered([r for r in index.scans if r.scene not in held_out])
    if not universe:
        if len(index.scenes()) > 1:
            raise ConfigError(f"data.val_scenes {list(held_out)} leaves no scene to train on; hold out fewer scenes")
        logger.warning("%s holds one scene (%s): it trains AND validates on it, a smoke test only", index.root, held_out[0])
        universe = val
    fractions = tuple(dict.fromkeys((*DEFAULT_FRACTIONS, float(fraction))))
    splits = load_or_make_splits(split_file, [(r.scene, r.token) for r in universe], fractions, seed)
    chosen = set(splits.splits[float(fraction)])
    train = tuple(r for r in universe if r.token in chosen)
    logger.info("scans: %d validation (%s), %d of %d training scans at fraction %g (splits %s)",
                len(val), ", ".join(held_out), len(train), len(universe), fraction, split_file)
    return ScanSelection(held_out, tuple(val), tuple(universe), train, float(fraction), split_file)
