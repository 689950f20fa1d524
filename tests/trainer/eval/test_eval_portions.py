"""The stride rule of the data portions: SLidR's SemanticKITTI 1% list exactly, nesting, names, and the
list files (written, read back, refused when they name what they must not)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from superflow.schemas.errors import ArtifactNotFoundError, ConfigError
from superflow.trainer.errors import PortionFileError
from superflow.trainer.eval.portions import (
    TABLE3_PORTIONS,
    UniverseScan,
    check_portion,
    parse_portion,
    portion_label,
    portion_stem,
    read_portion_file,
    resolve_rule,
    sorted_universe,
    stride_of,
    stride_portion,
    write_portion_file,
)

# Scans per sequence of the SemanticKITTI release (the KITTI odometry counts: 19,130 train scans over
# 00-07, 09, 10; 08 is validation). Quoted, not read from a primary source here (DATASETS.md section 11);
# the equality below is structural and is checked on other sizes too.
KITTI_TRAIN_SIZES = {"00": 4541, "01": 1101, "02": 4661, "03": 801, "04": 271, "05": 2761, "06": 1101,
                     "07": 1101, "09": 1591, "10": 1201}


def slidr_list(sizes: dict[str, int], skip: int) -> list[str]:
    """SLidR's `downstream/dataloader_kitti.py` list: every train velodyne path, sorted, then [::skip]."""
    files = [f"datasets/semantic_kitti/dataset/sequences/{seq}/velodyne/{i:06d}.bin"
             for seq, n in sizes.items() for i in range(n)]
    return sorted(files)[::skip]


def token_of(path: str) -> str:
    """A velodyne path's scan token (the SemanticKITTI adapter's ``SS_FFFFFF``)."""
    parts = path.split("/")
    return f"{parts[-3]}_{parts[-1][:-4]}"


def kitti_universe(sizes: dict[str, int], rng: np.random.Generator) -> list[UniverseScan]:
    """The training scans as a scans folder lists them: tokens, sequences, times.txt-like times, shuffled."""
    scans = []
    for seq, n in sizes.items():
        times = np.cumsum(rng.uniform(0.099, 0.105, n)) * 1e6
        scans += [UniverseScan(seq, int(times[i]), f"{seq}_{i:06d}") for i in range(n)]
    order = rng.permutation(len(scans))
    return [scans[i] for i in order]


def test_the_rule_is_slidr_semantickitti_one_percent() -> None:
    universe = kitti_universe(KITTI_TRAIN_SIZES, np.random.default_rng(0))
    ours = stride_portion(universe, parse_portion("1%"))
    expected = [token_of(path) for path in slidr_list(KITTI_TRAIN_SIZES, 100)]
    assert ours == expected
    assert len(ours) == math.ceil(19130 / 100) == 192
    assert ours[:3] == ["00_000000", "00_000100", "00_000200"] and ours[46] == "01_000059"


@pytest.mark.parametrize("seed", [1, 2])
def test_the_equality_holds_for_other_sizes_and_strides(seed: int) -> None:
    rng = np.random.default_rng(seed)
    sizes = {f"{s:02d}": int(rng.integers(1, 400)) for s in rng.choice(22, size=6, replace=False)}
    universe = kitti_universe(sizes, rng)
    for skip in (100, 10, 2, 1):
        assert stride_portion(universe, 1.0 / skip) == [token_of(p) for p in slidr_list(sizes, skip)]


def test_unpadded_names_follow_time_not_the_name_order() -> None:
    # Synth4D-like names 0.npy .. 11.npy: sorting the names would give 0, 1, 10, 11, 2, ...; the rule sorts by time.
    universe = [UniverseScan("town01", 1000 * i, f"town01/{i}") for i in range(12)]
    assert sorted(s.token for s in universe)[:4] == ["town01/0", "town01/1", "town01/10", "town01/11"]
    assert stride_portion(universe, 0.5) == [f"town01/{i}" for i in (0, 2, 4, 6, 8, 10)]


def test_a_missing_scan_moves_the_picks_after_it() -> None:
    # What a quarantined scan does (the module docstring says so): the stride counts ok scans.
    universe = [UniverseScan("00", i, f"00_{i:06d}") for i in range(10)]
    assert stride_portion(universe, 0.5) == ["00_000000", "00_000002", "00_000004", "00_000006", "00_000008"]
    assert stride_portion(universe[:3] + universe[4:], 0.5) == ["00_000000", "00_000002", "00_000005", "00_000007",
                                                                "00_000009"]


def test_portions_nest_and_round_up() -> None:
    universe = kitti_universe({"00": 57, "01": 130, "02": 5}, np.random.default_rng(3))
    sets = [set(stride_portion(universe, f)) for f in TABLE3_PORTIONS]
    assert [len(s) for s in sets] == [math.ceil(192 / k) for k in (100, 10, 2, 1)] == [2, 20, 96, 192]
    assert sets[0] < sets[1] < sets[2] < sets[3]
    assert stride_portion(universe[:1], 0.01) == [universe[0].token]  # never empty
    assert sorted_universe(universe)[0] == "00_000000" and sorted_universe(universe)[-1] == "02_000004"


def test_names_fractions_and_strides() -> None:
    assert [parse_portion(t) for t in ("1%", "10%", "Half", "half", "FULL", "0.25", "5%")] == \
        [0.01, 0.1, 0.5, 0.5, 1.0, 0.25, 0.05]
    assert [portion_label(f) for f in (0.01, 0.1, 0.5, 1.0, 0.05, 0.25)] == ["1%", "10%", "Half", "Full", "5%", "25%"]
    assert [portion_stem(f) for f in TABLE3_PORTIONS] == ["1pct", "10pct", "half", "full"]
    assert [stride_of(f) for f in (0.01, 0.05, 0.1, 0.25, 0.5, 1.0)] == [100, 20, 10, 4, 2, 1]
    with pytest.raises(ConfigError, match="not 1/k"):
        stride_of(0.3)
    for bad in ("0", "150%", "quarter", "-1%"):
        with pytest.raises(ConfigError):
            parse_portion(bad)
    assert resolve_rule("auto", "nuscenes/v1.0-mini") == "scene_nested"
    assert resolve_rule("auto", "semantickitti") == resolve_rule("auto", "semanticstf") == "stride"
    assert resolve_rule("stride", "nuscenes/v1.0-trainval") == "stride"
    with pytest.raises(ConfigError, match="data.portion_rule"):
        resolve_rule("random", "semantickitti")


def test_list_files_round_trip(tmp_path: Path) -> None:
    path = write_portion_file(tmp_path / "p" / "1pct.txt", ["00_000000", "00_000100"], {"portion": "1%", "scans": 2})
    text = path.read_text()
    assert text.splitlines() == ["# superflow.portion v1", "# portion: 1%", "# scans: 2", "00_000000", "00_000100"]
    back = read_portion_file(path)
    assert back.tokens == ("00_000000", "00_000100") and back.header == {"portion": "1%", "scans": "2"}
    # A user's list: no header, blank lines, comments and surrounding spaces are fine.
    (tmp_path / "mine.txt").write_text("\n  00_000007  \n# a comment: not a header key after a token\n00_000009\n\n")
    mine = read_portion_file(tmp_path / "mine.txt")
    assert mine.tokens == ("00_000007", "00_000009") and mine.header == {}


def test_bad_lists_are_refused_naming_the_file(tmp_path: Path) -> None:
    universe = [f"00_{i:06d}" for i in range(10)]
    validation = ["08_000000", "08_000001"]
    with pytest.raises(ArtifactNotFoundError, match="nope.txt"):
        read_portion_file(tmp_path / "nope.txt")
    for name, text, message in (
        ("empty.txt", "# only a comment\n\n", "no scan token"),
        ("two.txt", "00_000001 00_000002\n", "line 1: '00_000001 00_000002' holds more than one word"),
    ):
        (tmp_path / name).write_text(text)
        with pytest.raises(PortionFileError, match=f"{name}.*{message}"):
            read_portion_file(tmp_path / name)
    (tmp_path / "binary.txt").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(PortionFileError, match="binary.txt: not a text file"):
        read_portion_file(tmp_path / "binary.txt")
    cases = (
        (["00_000001", "00_000001"], r"1 token\(s\) listed twice: 00_000001"),
        (["00_000001", "08_000001"], r"1 token\(s\) are validation scans.*08_000001"),
        (["00_000001", "00_999999", "01_000000"], r"2 of 3 token\(s\) are not training scans of this folder: "
                                                   r"00_999999, 01_000000\. .*e\.g\. 00_000000"),
        ([f"x{i}" for i in range(8)], r"8 of 8 .*x0, x1, x2, x3, x4 \.\.\. and 3 more"),
    )
    for tokens, message in cases:
        path = write_portion_file(tmp_path / "bad.txt", tokens, {})
        with pytest.raises(PortionFileError, match=rf"bad\.txt: {message}"):
            check_portion(read_portion_file(path), universe, validation)
    check_portion(read_portion_file(write_portion_file(tmp_path / "ok.txt", universe[:3], {})), universe, validation)
