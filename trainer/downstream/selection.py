"""Which scans train and which validate: held-out validation scenes, then the portion of the rest.

1. Validation = every scan of the scenes named in ``data.val_scenes``; when none is named, the last
   scene by sorted scene name (the synthetic world's last scene, e.g. ``scene-0002`` of two). A folder
   of one scene has nothing to hold out: it trains and validates on that scene (a smoke test only,
   logged as a warning).
2. The training universe = every other scan, grouped by scene in time order.
3. The fraction-f training scans, by ``data.portion_rule`` (`resolve_rule`: ``auto`` picks
   ``scene_nested`` for nuScenes, whose Table 2 fractions the paper takes from SuperFlow's own lists,
   and ``stride`` for every other dataset):

   * ``stride`` (`trainer.eval.portions`, SLidR's SemanticKITTI protocol): the universe sorted by
     (scene, time), every k-th scan for f = 1/k. The lists of the Table 3 portions (1%, 10%, Half,
     Full) and of f are written once to the folder ``portions/`` beside the splits file (default
     ``<data>/portions/1pct.txt`` ..., or ``<run>/portions/`` when the data folder is not writable)
     and reused by every later run.
   * ``scene_nested`` (`trainer.eval.splits`): nested, scene-stratified fractions, written once to the
     label-splits file (default ``<data>/label_splits.json``, or ``<run>/label_splits.json``), which
     always holds the paper's fractions (1, 5, 10, 25, 100%) plus the one asked for.
   * a user's list (``--portion-file``, any rule): its tokens, checked to be training scans.

Whatever the source, a run writes the scans it trained on to ``<run>/portion.txt`` (`write_run_portion`),
a list file that ``--portion-file`` takes back.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from superflow.schemas.errors import ConfigError
from superflow.trainer.downstream.scans import ScanIndex, ScanRef
from superflow.trainer.eval.portions import (
    RULE_AUTO,
    RULE_FILE,
    RULE_SCENE_NESTED,
    TABLE3_PORTIONS,
    UniverseScan,
    check_portion,
    parse_portion,
    portion_header,
    portion_label,
    portion_stem,
    read_portion_file,
    resolve_rule,
    stride_portion,
    stride_rule_text,
    universe_sha256,
    write_portion_file,
)
from superflow.trainer.eval.splits import DEFAULT_FRACTIONS, load_or_make_splits
from superflow.trainer.errors import TrainerError

logger = logging.getLogger(__name__)

SPLIT_FILE_NAME = "label_splits.json"
PORTIONS_DIR_NAME = "portions"
RUN_PORTION_FILE = "portion.txt"


@dataclass(frozen=True)
class ScanSelection:
    """The scans of one downstream run.

    Attributes:
        val_scenes: the held-out scene names.
        val: validation scans, in time order per scene.
        universe: the training scans a fraction is drawn from.
        train: the fraction's scans (time order).
        fraction: the label fraction.
        split_file: the file that fixed the training scans (splits JSON, stride list or the user's list).
        rule: ``stride``, ``scene_nested`` or ``file`` (a user's list).
    """

    val_scenes: tuple[str, ...]
    val: tuple[ScanRef, ...]
    universe: tuple[ScanRef, ...]
    train: tuple[ScanRef, ...]
    fraction: float
    split_file: Path
    rule: str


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
    rule: str = RULE_AUTO,
    portion_file: Path | None = None,
) -> ScanSelection:
    """Hold out the validation scenes and take the ``fraction`` portion of the rest (module docstring).

    Args:
        split_file: the scene_nested rule's splits file; the stride rule's lists go to ``portions/`` beside it.
        rule: ``auto``, ``stride`` or ``scene_nested`` (``data.portion_rule``).
        portion_file: a user's list of training scans (replaces the rule); its header's portion, if it
            names one, must be ``fraction``.
    """
    held_out = validation_scenes(index, val_scenes)
    val = time_ordered([r for r in index.scans if r.scene in held_out])
    universe = time_ordered([r for r in index.scans if r.scene not in held_out])
    if not universe:
        if len(index.scenes()) > 1:
            raise ConfigError(f"data.val_scenes {list(held_out)} leaves no scene to train on; hold out fewer scenes")
        logger.warning("%s holds one scene (%s): it trains AND validates on it, a smoke test only", index.root, held_out[0])
        universe = val
    used = RULE_FILE if portion_file is not None else resolve_rule(rule, index.dataset)
    if used == RULE_FILE:
        chosen, source = _user_portion(Path(portion_file), universe, val, float(fraction))  # type: ignore[arg-type]
    elif used == RULE_SCENE_NESTED:
        fractions = tuple(dict.fromkeys((*DEFAULT_FRACTIONS, float(fraction))))
        splits = load_or_make_splits(split_file, [(r.scene, r.token) for r in universe], fractions, seed)
        chosen, source = set(splits.splits[float(fraction)]), split_file
    else:
        folder = split_file.parent / PORTIONS_DIR_NAME
        chosen = set(load_or_make_portion(folder, universe, held_out, index.dataset, float(fraction)))
        source = folder / f"{portion_stem(float(fraction))}.txt"
    train = tuple(r for r in universe if r.token in chosen)
    logger.info("scans: %d validation (%s), %d of %d training scans at %s by %s (%s)", len(val), ", ".join(held_out),
                len(train), len(universe), portion_label(float(fraction)), used, source)
    return ScanSelection(held_out, tuple(val), tuple(universe), train, float(fraction), source, used)


def load_or_make_portion(folder: Path, universe: Sequence[ScanRef], val_scenes: Sequence[str], dataset: str,
                         fraction: float) -> list[str]:
    """The stride rule's list of ``fraction`` from ``folder``, writing the Table 3 portions' lists (and this
    one's) there first when missing; a stored list of another universe is refused."""
    scans = [UniverseScan(r.scene, r.timestamp_us, r.token) for r in universe]
    tokens = [r.token for r in universe]
    digest = universe_sha256(tokens)
    for value in dict.fromkeys((*TABLE3_PORTIONS, fraction)):
        path = folder / f"{portion_stem(value)}.txt"
        if path.is_file():
            continue
        kept = stride_portion(scans, value)
        write_portion_file(path, kept, portion_header(value, rule=stride_rule_text(value), dataset=dataset,
                                                      universe=tokens, val_scenes=val_scenes, scans=len(kept)))
    path = folder / f"{portion_stem(fraction)}.txt"
    stored = read_portion_file(path)
    if digest not in stored.header.get("universe", ""):
        raise TrainerError(
            f"{path} was written for another training set ({stored.header.get('universe', 'no universe header')}); "
            f"this one is {len(tokens)} training scans, sha256 {digest}. A list of another training set would leak "
            f"or miss scans: delete {folder} to write the lists again, or pass --portion-file"
        )
    check_portion(stored, tokens, ())
    return list(stored.tokens)


def _user_portion(path: Path, universe: Sequence[ScanRef], val: Sequence[ScanRef],
                  fraction: float) -> tuple[set[str], Path]:
    """The tokens of a user's list, checked against the training and validation scans and its header's portion."""
    portion = read_portion_file(path)
    named = header_portion(portion.path, portion.header)
    if named is not None and portion_label(named) != portion_label(fraction):
        named = portion_label(named)
        raise ConfigError(f"{path} is the {named} portion (its header), but this run asks for "
                          f"{portion_label(fraction)}; pass --fraction {named} or another list")
    training = {r.token for r in universe}  # a one-scene folder trains on its validation scans (a smoke test)
    check_portion(portion, training, [r.token for r in val if r.token not in training])
    logger.info("user portion %s: %d scans (%s)", path, len(portion.tokens), portion_label(fraction))
    return set(portion.tokens), path


def header_portion(path: Path, header: dict[str, str]) -> float | None:
    """The fraction a list file's ``# portion:`` header names (None without one)."""
    named = header.get("portion")
    if not named:
        return None
    try:
        return parse_portion(named)
    except ConfigError as error:
        raise ConfigError(f"{path}: header '# portion: {named}': {error}") from None


def write_run_portion(selection: ScanSelection, run_dir: Path, dataset: str) -> Path:
    """``<run>/portion.txt``: the scans the run trained on, as a list file ``--portion-file`` takes back."""
    tokens = [r.token for r in selection.train]
    universe = [r.token for r in selection.universe]
    header = portion_header(selection.fraction, rule=f"{selection.rule} ({selection.split_file})", dataset=dataset,
                            universe=universe, val_scenes=selection.val_scenes, scans=len(tokens))
    return write_portion_file(run_dir / RUN_PORTION_FILE, tokens, header)


def selection_record(selection: ScanSelection) -> dict[str, object]:
    """What model.pt's ``data`` records of the scans (`checkpoint.segmentation_record`)."""
    return {
        "val_scenes": list(selection.val_scenes), "fraction": selection.fraction,
        "portion": portion_label(selection.fraction), "portion_rule": selection.rule,
        "split_file": str(selection.split_file), "num_train_scans": len(selection.train),
        "num_val_scans": len(selection.val),
    }


def rule_portions(index: ScanIndex, *, val_scenes: Sequence[str], rule: str, split_file: Path,
                  seed: int = 0) -> list[ScanSelection]:
    """The selections of the rule's portions (stride: 1%, 10%, Half, Full; scene_nested: 1, 5, 10, 25,
    100%), writing their files as a first training run would (`superflow-train portions`)."""
    used = resolve_rule(rule, index.dataset)
    fractions = TABLE3_PORTIONS if used != RULE_SCENE_NESTED else DEFAULT_FRACTIONS
    return [select_scans(index, val_scenes=val_scenes, fraction=f, split_file=split_file, seed=seed, rule=used)
            for f in fractions]
