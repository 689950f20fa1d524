"""The layout of the paper's tables: which dataset fills which column group, Table 3's fixed shape, Table 2's
groups and its one-dataset form (unchanged), extra portions, and a cell filled twice."""

from __future__ import annotations

import pytest

from superflow.schemas.errors import ConfigError
from superflow.trainer.eval.report import NO_VOTE
from superflow.trainer.eval.tables import TABLE3, TABLE3_CAPTION, Cell, dataset_group, render_tables

RANDOM = "Random init"


def _header(text: str, nth: int = 0) -> list[str]:
    line = [row for row in text.splitlines() if row.startswith("| Method")][nth]
    return [cell.strip() for cell in line.strip("|").split("|")]


def _row(text: str, name: str, nth: int = 0) -> list[str]:
    line = [row for row in text.splitlines() if row.startswith(f"| {name} ")][nth]
    return [cell.strip() for cell in line.strip("|").split("|")]


def test_datasets_find_their_groups() -> None:
    assert dataset_group("nuscenes/v1.0-mini")[1].title == "nuScenes"
    assert dataset_group("semantickitti") == (2, dataset_group("SemanticKITTI")[1])
    assert [dataset_group(n)[1].title for n in ("scribblekitti", "rellis3d", "semanticposs", "semanticstf",
                                                 "synlidar/19", "daps3d", "syn4d")] == [g.title for g in TABLE3]
    number, group = dataset_group("tiny-static")
    assert number == 2 and group.title == "tiny-static" and group.portions[0] == "LP"


def test_table3_has_the_papers_shape() -> None:
    cells = [
        Cell(RANDOM, "scribblekitti", "1%", 23.81, 24.5, "r1"),
        Cell("Pretrained: sf", "scribblekitti", "10%", 56.03, 56.9, "r2"),
        Cell("Pretrained: sf", "semanticstf", "Half", 56.75, NO_VOTE, "r3"),
        Cell(RANDOM, "daps3d/daps1", "Full", 79.38, None, "r4"),
    ]
    text = render_tables(cells, random_row=RANDOM)
    assert text.startswith(TABLE3_CAPTION + "\n\n| Method")
    assert _header(text) == ["Method", "ScriKITTI 1%", "ScriKITTI 10%", "Rellis-3D 1%", "Rellis-3D 10%", "SemPOSS Half",
                             "SemPOSS Full", "SemSTF Half", "SemSTF Full", "SynLiDAR 1%", "SynLiDAR 10%", "DAPS-3D Half",
                             "DAPS-3D Full", "Synth4D 1%", "Synth4D 10%"]
    assert [line.split("|")[1].strip() for line in text.splitlines() if line.startswith("| ")][2:] == \
        [RANDOM, "Pretrained: sf"]  # random init first, as in the paper
    random, pretrained = _row(text, RANDOM), _row(text, "Pretrained: sf")
    assert random[1] == "23.81 / 24.50" and random[12] == "79.38 / —" and set(random[2:12]) == {"—"}
    assert pretrained[2] == "56.03 / 56.90" and pretrained[7] == "56.75 / n/a"
    assert "n/a : cannot vote (the dataset has no poses)." in text


def test_table2_groups_and_its_one_dataset_form() -> None:
    one = render_tables([Cell(RANDOM, "nuscenes/v1.0-trainval", "LP", 8.1, 8.5, "a")], random_row=RANDOM)
    assert _header(one) == ["Method", "LP", "1%", "5%", "10%", "25%", "Full"] and TABLE3_CAPTION not in one
    other = render_tables([Cell(RANDOM, "tiny-static", "25%", 40.0, 41.0, "a")], random_row=RANDOM)
    assert _header(other) == ["Method", "LP", "1%", "5%", "10%", "25%", "Full"]  # as the table always printed
    both = render_tables([Cell(RANDOM, "nuscenes/v1.0-trainval", "1%", 30.3, 31.0, "a"),
                          Cell(RANDOM, "waymo", "1%", 39.41, 40.0, "b"),
                          Cell(RANDOM, "semantickitti", "1%", 39.5, 40.1, "c")], random_row=RANDOM)
    assert _header(both) == ["Method", "nuScenes LP", "nuScenes 1%", "nuScenes 5%", "nuScenes 10%", "nuScenes 25%",
                             "nuScenes Full", "KITTI 1%", "Waymo 1%"]
    assert _row(both, RANDOM)[2] == "30.30 / 31.00" and _row(both, RANDOM)[7:] == ["39.50 / 40.10", "39.41 / 40.00"]
    kitti = render_tables([Cell(RANDOM, "semantickitti", "1%", 39.5, 40.1, "c")], random_row=RANDOM)
    assert _header(kitti) == ["Method", "KITTI 1%"]


def test_both_tables_and_extra_portions() -> None:
    text = render_tables([Cell(RANDOM, "semantickitti", "10%", 50.0, 51.0, "a"),
                          Cell(RANDOM, "semanticposs", "1%", 30.0, 31.0, "b")], random_row=RANDOM)
    assert _header(text, 0) == ["Method", "KITTI 1%", "KITTI 10%"]
    assert _header(text, 1)[5:8] == ["SemPOSS 1%", "SemPOSS Half", "SemPOSS Full"]
    assert _row(text, RANDOM, 1)[5] == "30.00 / 31.00"
    with pytest.raises(ConfigError, match=r"two runs fill row 'Random init', column 'SemSTF Half' \(the second: y\)"):
        render_tables([Cell(RANDOM, "semanticstf", "Half", 1.0, None, "x"),
                       Cell(RANDOM, "semanticstf", "Half", 2.0, None, "y")], random_row=RANDOM)
    with pytest.raises(ConfigError, match="not table columns"):
        render_tables([Cell(RANDOM, "semanticstf", "2%", 1.0, None, "x")], random_row=RANDOM)
