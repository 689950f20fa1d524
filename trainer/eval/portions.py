"""Data portions (1%, 10%, Half, Full) by one deterministic stride rule, kept as list files.

The rule ("stride", SLidR's SemanticKITTI protocol generalised to every dataset; Seal publishes no
portion lists and no sampling code, `../shared/DATASETS.md` section 1; docs/DATASETS.md):

1. The universe is the training scans: every ok scan of the folder outside the validation scenes.
2. Sort it: scenes by name, each scene's scans by timestamp (ties by token). For a dataset stored as one
   file per scan under one folder per sequence with zero-padded names (SemanticKITTI and the layouts
   like it), this is the order of the sorted file paths, which SLidR sorts; for unpadded names
   (Synth4D may have them) it is the time order, where sorting the names would put 10 before 2.
3. The portion of fraction 1/k keeps every k-th scan from the first, positions 0, k, 2k, ...
   (``sorted(universe)[::k]``): 1% is k = 100, 10% k = 10, Half k = 2, Full k = 1 (5% and 25%, the
   other Table 2 fractions, are k = 20 and 4). It holds ceil(N / k) scans, never none. 1% is inside 10%,
   10% inside Half, every portion inside Full. A fraction that is not 1/k for an integer k has no stride
   portion (`stride_of` refuses it).

SLidR's list is this rule's 1% on SemanticKITTI's train sequences (00-07, 09, 10) when every scan of
them is an ok scan of the folder: a quarantined scan is missing from the universe and moves the scans
after it by one position.

Which rule a run uses is ``data.portion_rule`` (`resolve_rule`): ``auto`` keeps nuScenes on the nested,
scene-stratified splits of `trainer.eval.splits` (Table 2's 1/5/10/25/100%, whose real lists are
SuperFlow's own) and takes the stride rule for every other dataset.

A list file holds one scan token per line (frames.parquet ``sample_token``; SemanticKITTI-layout
tokens are ``SS_FFFFFF``, e.g. ``00_000100``); lines starting with ``#`` are comments, and the header
comments ``# key: value`` that `write_portion_file` writes record the portion, the rule and the
universe. A user's list needs no header. `check_portion` refuses tokens that are not ok scans of the
folder, repeated tokens and validation scans, naming the file.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
from collections import Counter
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

from superflow.schemas.atomic import atomic_path
from superflow.schemas.errors import ArtifactNotFoundError, ConfigError
from superflow.trainer.errors import PortionFileError

logger = logging.getLogger(__name__)

PORTION_FORMAT = "superflow.portion v1"
RULE_AUTO, RULE_STRIDE, RULE_SCENE_NESTED, RULE_FILE = "auto", "stride", "scene_nested", "file"
PORTION_RULES: tuple[str, ...] = (RULE_AUTO, RULE_STRIDE, RULE_SCENE_NESTED)
# Datasets whose portions keep the scene-nested splits (`trainer.eval.splits`) under `auto` (the name before
# any "/"): nuScenes, for Table 2's 1/5/10/25/100% (and the synthetic world, which is written as nuScenes).
SCENE_NESTED_DATASETS: tuple[str, ...] = ("nuscenes",)
# The portions of the paper's Table 3 (Seal's), in the order the lists are written.
TABLE3_PORTIONS: tuple[float, ...] = (0.01, 0.10, 0.5, 1.0)
_NAMES: dict[str, float] = {"half": 0.5, "full": 1.0}
_LABELS: dict[float, str] = {0.5: "Half", 1.0: "Full"}
_SHOWN = 5  # tokens a message names before "... and N more"


@dataclass(frozen=True)
class UniverseScan:
    """One training scan as the stride rule sorts it: scene name, then timestamp, then token."""

    scene: str
    timestamp_us: int
    token: str


@dataclass(frozen=True)
class PortionList:
    """A list file's scan tokens (file order) and its header comments (``# key: value``)."""

    path: Path
    tokens: tuple[str, ...]
    header: dict[str, str] = field(default_factory=dict)


def resolve_rule(rule: str, dataset: str) -> str:
    """``stride`` or ``scene_nested``: ``rule`` itself, or for ``auto`` the dataset's: ``scene_nested`` for
    `SCENE_NESTED_DATASETS`, ``stride`` for every other."""
    if rule not in PORTION_RULES:
        raise ConfigError(f"data.portion_rule must be one of {list(PORTION_RULES)}, got {rule!r}")
    if rule != RULE_AUTO:
        return rule
    return RULE_SCENE_NESTED if dataset.split("/")[0].lower() in SCENE_NESTED_DATASETS else RULE_STRIDE


def parse_portion(text: str) -> float:
    """The fraction a portion is written as: ``1%``, ``10%``, ``half``, ``full`` (any case), or a number.

    Raises:
        ConfigError: anything else, or a value outside (0, 1].
    """
    word = str(text).strip().lower()
    if word in _NAMES:
        return _NAMES[word]
    try:
        value = float(word[:-1]) / 100.0 if word.endswith("%") else float(word)
    except ValueError:
        raise ConfigError(f"portion {text!r}: write 1%, 10%, half, full or a fraction such as 0.01") from None
    if not 0.0 < value <= 1.0:
        raise ConfigError(f"portion {text!r} is not a share of the training scans in (0, 1] (1% is 0.01)")
    return value


def portion_label(fraction: float) -> str:
    """How tables and files name a fraction: 0.01 -> ``1%``, 0.5 -> ``Half``, 1.0 -> ``Full``, 0.05 -> ``5%``."""
    for value, label in _LABELS.items():
        if math.isclose(fraction, value):
            return label
    return f"{100.0 * fraction:g}%"


def portion_stem(fraction: float) -> str:
    """A file-name stem for a fraction: ``1pct``, ``10pct``, ``half``, ``full``."""
    return portion_label(fraction).lower().replace("%", "pct").replace(".", "p")


def stride_of(fraction: float) -> int:
    """k of the stride rule for fraction 1/k (0.01 -> 100, 0.5 -> 2, 1.0 -> 1).

    Raises:
        ConfigError: the fraction is not 1/k for an integer k.
    """
    inverse = 1 / Fraction(repr(float(fraction)))
    stride = round(inverse)
    if stride < 1 or abs(inverse - stride) > Fraction(1, 10**6):
        raise ConfigError(
            f"fraction {fraction:g} is not 1/k for an integer k, so the stride rule has no portion for it "
            "(1%, 5%, 10%, 25%, half, full are); use one of those, pass --portion-file, or choose "
            "data.portion_rule=scene_nested (any fraction)"
        )
    return stride


def sorted_universe(scans: Sequence[UniverseScan]) -> list[str]:
    """The universe's tokens in the rule's order (step 2 of the module docstring)."""
    return [s.token for s in sorted(scans, key=lambda s: (s.scene, s.timestamp_us, s.token))]


def stride_portion(scans: Sequence[UniverseScan], fraction: float) -> list[str]:
    """The stride rule's portion of ``fraction``: every k-th token of `sorted_universe` from the first."""
    ordered = sorted_universe(scans)
    if not ordered:
        raise PortionFileError("no training scans to take a portion of; check the validation scenes")
    return ordered[:: stride_of(fraction)]


def universe_sha256(tokens: Collection[str]) -> str:
    """sha256 of the sorted, newline-joined tokens: the identity of a universe, independent of order."""
    return hashlib.sha256("\n".join(sorted(tokens)).encode("utf-8")).hexdigest()


def write_portion_file(path: str | os.PathLike[str], tokens: Sequence[str], header: Mapping[str, object]) -> Path:
    """Write a list file atomically: the format line, ``# key: value`` per header entry, one token a line."""
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    lines = [f"# {PORTION_FORMAT}", *(f"# {key}: {value}" for key, value in header.items()), *tokens]
    with atomic_path(final) as tmp:
        tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    logger.info("wrote portion list %s (%d scans)", final, len(tokens))
    return final


def read_portion_file(path: str | os.PathLike[str]) -> PortionList:
    """The tokens and header of a list file (ours or a user's); only its form is checked here.

    Raises:
        ArtifactNotFoundError: no such file.
        PortionFileError: not text, a line holding more than one word, or no token at all.
    """
    final = Path(path)
    if not final.is_file():
        raise ArtifactNotFoundError(f"{final}: no portion list file (one scan token per line)")
    try:
        text = final.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise PortionFileError(f"{final}: not a text file ({error}); a portion list holds one scan token per line") from None
    header: dict[str, str] = {}
    tokens: list[str] = []
    for number, line in enumerate(text.splitlines(), start=1):
        entry = line.strip()
        if entry.startswith("#"):
            key, colon, value = entry[1:].partition(":")
            if colon and not tokens:
                header[key.strip()] = value.strip()
            continue
        if not entry:
            continue
        if len(entry.split()) > 1:
            raise PortionFileError(f"{final}, line {number}: {entry[:60]!r} holds more than one word; "
                                   "write one scan token per line")
        tokens.append(entry)
    if not tokens:
        raise PortionFileError(f"{final}: no scan token in it; a portion list holds one scan token per line")
    return PortionList(final, tuple(tokens), header)


def _some(tokens: Sequence[str]) -> str:
    shown = ", ".join(tokens[:_SHOWN])
    return shown + (f" ... and {len(tokens) - _SHOWN} more" if len(tokens) > _SHOWN else "")


def check_portion(portion: PortionList, universe: Collection[str], validation: Collection[str]) -> None:
    """Refuse a list that names repeated tokens, validation scans, or tokens that are not training scans.

    Args:
        portion: the list as read.
        universe: the training scans' tokens.
        validation: the validation scans' tokens (a list naming one would train on it).
    Raises:
        PortionFileError: naming the file and the tokens.
    """
    repeated = [token for token, count in Counter(portion.tokens).items() if count > 1]
    if repeated:
        raise PortionFileError(f"{portion.path}: {len(repeated)} token(s) listed twice: {_some(repeated)}; list each scan once")
    known, held_out = set(universe), set(validation)
    leaking = [t for t in portion.tokens if t in held_out]
    if leaking:
        raise PortionFileError(f"{portion.path}: {len(leaking)} token(s) are validation scans, which training must "
                               f"not see: {_some(leaking)}; remove them or hold out other scenes (data.val_scenes)")
    unknown = [t for t in portion.tokens if t not in known]
    if unknown:
        example = min(known) if known else "none"
        raise PortionFileError(
            f"{portion.path}: {len(unknown)} of {len(portion.tokens)} token(s) are not training scans of this folder: "
            f"{_some(unknown)}. Tokens are frames.parquet sample_token values of ok scans (e.g. {example}); the "
            "full portion's list names every training scan"
        )


def portion_header(fraction: float, *, rule: str, dataset: str, universe: Collection[str],
                   val_scenes: Sequence[str], scans: int) -> dict[str, object]:
    """The header comments of a list file: what it is a portion of, and by which rule."""
    return {
        "portion": portion_label(fraction), "dataset": dataset, "rule": rule,
        "universe": f"{len(universe)} training scans, sha256 {universe_sha256(universe)}",
        "val_scenes": ",".join(val_scenes), "scans": scans,
    }


def stride_rule_text(fraction: float) -> str:
    """The ``rule`` header of a stride list: what was kept."""
    k = stride_of(fraction)
    return f"stride {k}: the training scans sorted by (scene, time), positions 0, {k}, {2 * k}, ..."
