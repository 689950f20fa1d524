"""Label-fraction splits: sizes, nesting, determinism, spread, small data, the splits file."""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path

import pytest

from superflow.schemas.errors import ArtifactNotFoundError, ConfigError, SchemaVersionError
from superflow.trainer.errors import TrainerError
from superflow.trainer.eval.splits import (
    DEFAULT_FRACTIONS,
    load_or_make_splits,
    make_fraction_splits,
    make_label_splits,
    read_splits,
    write_splits,
)


def make_scans(scenes: int, per_scene: int) -> list[tuple[str, str]]:
    return [(f"scene-{s:04d}", f"tok-{s:04d}-{i:03d}") for s in range(scenes) for i in range(per_scene)]


SCANS = make_scans(50, 20)  # 1,000 scans
SCENE_OF = dict((token, scene) for scene, token in SCANS)


def test_sizes_round_up() -> None:
    splits = make_fraction_splits(make_scans(7, 43))  # 301 scans
    assert {f: len(t) for f, t in splits.items()} == {0.01: 4, 0.05: 16, 0.1: 31, 0.25: 76, 1.0: 301}
    # 0.1 * 30 is 3.0000000000000004 in floats: still 3 scans, not 4.
    assert len(make_fraction_splits(make_scans(3, 10), (0.1,))[0.1]) == 3


def test_nested_and_in_time_order() -> None:
    splits = make_fraction_splits(SCANS, seed=3)
    order = {token: i for i, (_, token) in enumerate(SCANS)}
    fractions = sorted(splits)
    for small, large in zip(fractions, fractions[1:]):
        assert set(splits[small]) <= set(splits[large])
    for tokens in splits.values():
        assert [order[t] for t in tokens] == sorted(order[t] for t in tokens)
    assert splits[1.0] == [token for _, token in SCANS]


def test_deterministic_and_seeded() -> None:
    assert make_fraction_splits(SCANS, seed=5) == make_fraction_splits(SCANS, seed=5)
    assert make_fraction_splits(SCANS, seed=5)[0.05] != make_fraction_splits(SCANS, seed=6)[0.05]
    # Asking for fewer fractions does not change the others.
    assert make_fraction_splits(SCANS, (0.05,), seed=5)[0.05] == make_fraction_splits(SCANS, seed=5)[0.05]


def test_never_empty_on_three_scans() -> None:
    splits = make_fraction_splits([("a", "1"), ("a", "2"), ("b", "3")])
    assert all(len(tokens) >= 1 for tokens in splits.values())
    assert len(splits[0.01]) == 1 and len(splits[0.25]) == 1 and len(splits[1.0]) == 3


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_spread_over_scenes(seed: int) -> None:
    splits = make_fraction_splits(SCANS, seed=seed)
    # 5%: 50 scans over 50 scenes of 20 scans: exactly one per scene (a stratified draw).
    assert sorted(Counter(SCENE_OF[t] for t in splits[0.05]).values()) == [1] * 50
    # 25%: every scene gets its share, 5 scans each.
    assert sorted(Counter(SCENE_OF[t] for t in splits[0.25]).values()) == [5] * 50
    # Within a scene the chosen scans are spread in time (golden-ratio gaps around 4), never a burst.
    gaps = [int(b[-3:]) - int(a[-3:]) for a, b in zip(splits[0.25], splits[0.25][1:]) if SCENE_OF[a] == SCENE_OF[b]]
    assert min(gaps) >= 2 and max(gaps) <= 8
    # Fewer scans than scenes: every scan from another scene, and the scenes spread over the list.
    small = make_fraction_splits(SCANS, (0.01,), seed=seed)[0.01]
    scenes = sorted(int(SCENE_OF[t][-4:]) for t in small)
    assert len(small) == 10 and len(set(scenes)) == 10 and min(b - a for a, b in zip(scenes, scenes[1:])) >= 2


def test_unequal_scenes_get_proportional_shares() -> None:
    scans = make_scans(1, 60) + [(f"short-{s}", f"short-{s}-{i}") for s in range(4) for i in range(15)]
    splits = make_fraction_splits(scans, (0.2,), seed=0)[0.2]
    per_scene = Counter(token.rsplit("-", 1)[0] for token in splits)
    assert per_scene["tok-0000"] == 12 and all(per_scene[f"short-{s}"] == 3 for s in range(4))


def test_interleaved_input_is_grouped_by_scene() -> None:
    interleaved = [scan for pair in zip(SCANS[:20], SCANS[20:40]) for scan in pair]
    assert make_fraction_splits(interleaved, seed=1) == make_fraction_splits(SCANS[:40], seed=1)


def test_bad_inputs_raise() -> None:
    with pytest.raises(TrainerError, match="no training scans"):
        make_fraction_splits([])
    with pytest.raises(TrainerError, match="twice"):
        make_fraction_splits([("a", "1"), ("b", "1")])
    with pytest.raises(ConfigError):
        make_fraction_splits(SCANS, (0.0,))
    with pytest.raises(ConfigError, match="0.01"):
        make_fraction_splits(SCANS, (5,))


def test_write_then_read(tmp_path: Path) -> None:
    splits = make_label_splits(SCANS, seed=2)
    path = write_splits(tmp_path / "splits.json", splits)
    assert read_splits(path) == splits
    document = json.loads(path.read_text())
    assert document["version"] == 1 and document["seed"] == 2 and document["num_scans"] == 1000
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left behind


def test_load_or_make_writes_once_and_reuses(tmp_path: Path) -> None:
    path = tmp_path / "splits" / "nuscenes.json"
    first = load_or_make_splits(path, SCANS, seed=1)
    stamp = path.stat().st_mtime_ns
    again = load_or_make_splits(path, list(reversed(SCANS)), fractions=(0.01, 0.1), seed=1)  # same universe
    assert again == first and path.stat().st_mtime_ns == stamp
    with pytest.raises(TrainerError, match="1000 scans.*999 scans"):
        load_or_make_splits(path, SCANS[1:], seed=1)
    with pytest.raises(TrainerError, match="another training set|new splits path"):
        load_or_make_splits(path, SCANS[1:] + [("x", "new")], seed=1)
    with pytest.raises(ConfigError, match="seed"):
        load_or_make_splits(path, SCANS, seed=2)
    with pytest.raises(ConfigError, match="0.5"):
        load_or_make_splits(path, SCANS, fractions=(0.5,), seed=1)


def test_read_refuses_missing_and_other_versions(tmp_path: Path) -> None:
    with pytest.raises(ArtifactNotFoundError):
        read_splits(tmp_path / "none.json")
    path = write_splits(tmp_path / "s.json", make_label_splits(SCANS[:10]))
    document = json.loads(path.read_text())
    document["version"] = 99
    path.write_text(json.dumps(document))
    with pytest.raises(SchemaVersionError, match="delete"):
        read_splits(path)


def test_default_fractions_are_the_papers() -> None:
    assert DEFAULT_FRACTIONS == (0.01, 0.05, 0.10, 0.25, 1.0)
    assert all(math.isclose(f, g) for f, g in zip(sorted(make_fraction_splits(SCANS)), DEFAULT_FRACTIONS))
