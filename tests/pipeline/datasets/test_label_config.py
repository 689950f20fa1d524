"""Label configs (`superflow.pipeline.datasets.label_config`): a learning map as a checked YAML file, and
raw ids mapped through it with an error naming the file for an id the map does not define."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.base.errors import DataFileError
from superflow.pipeline.datasets.label_config import (
    UNDEFINED,
    learning_labels,
    learning_lut,
    load_label_config,
    packaged_configs,
    resolve_label_config,
)
from superflow.schemas.errors import ConfigError

GOOD = """\
dataset: toyset
source: "written by this test"
labels:
  0: unlabeled
  4: person
  5: rider
  9: car
  12: road
learning_map:
  0: 0
  4: 1
  5: 1
  9: 2
  12: 3
learning_map_inv:
  0: 0
  1: 4
  2: 9
  3: 12
"""


def _write(folder: Path, name: str, text: str) -> Path:
    path = folder / f"{name}.yaml"
    path.write_text(text)
    return path


def test_a_good_config_reads_back_exactly(tmp_path: Path) -> None:
    config = load_label_config(_write(tmp_path, "toyset", GOOD), dataset="toyset")
    assert config.name == "toyset" and config.source == "written by this test"
    assert config.class_names == ("person", "car", "road")  # labels of learning_map_inv[1..3]
    assert config.num_classes == 3
    assert dict(config.learning_map) == {0: 0, 4: 1, 5: 1, 9: 2, 12: 3}
    lut = config.lut(15)
    assert lut.shape == (16,) and lut[[0, 4, 5, 9, 12]].tolist() == [0, 1, 1, 2, 3]
    assert lut[[1, 2, 3, 15]].tolist() == [UNDEFINED] * 4
    explicit = GOOD + "class_names: [human, vehicle, ground]\n"
    assert load_label_config(_write(tmp_path, "named", explicit)).class_names == ("human", "vehicle", "ground")


@pytest.mark.parametrize(("edit", "message"), [
    (lambda t: t.replace("  9: 2\n  12: 3\n", "  9: 2\n  12: 4\n"), r"exactly 0\.\.C"),
    (lambda t: t.replace("  2: 9\n", "  2: 12\n"), r"learning_map_inv\[2\] = 12"),
    (lambda t: t.replace("  3: 12\n", ""), "a raw id for each class"),
    (lambda t: t.replace("  12: road\n", ""), r"raw ids \[12\] that 'labels' does not name"),
    (lambda t: t.replace("  5: 1\n", "  5: 1\n  5: 2\n"), r"key 5 appears twice \(lines 12 and 13\)"),
    (lambda t: t.replace("dataset: toyset\n", "dataset: toyset\ndataset: other\n"), "key 'dataset' appears twice"),
    (lambda t: t.replace("  4: 1\n", "  4: -1\n"), r"learning_map\[4\] = -1"),
    (lambda t: t.replace("  9: car\n", "  9: 7\n"), r"labels\[9\] = 7 is not a str"),
    (lambda t: t.replace("dataset: toyset\n", ""), "'dataset'"),
    (lambda t: t + "class_names: [a, a, b]\n", "3 distinct class names"),
    (lambda t: "[1, 2", "not valid YAML"),
    (lambda t: "- a\n- b\n", "expected a mapping"),
])
def test_a_bad_config_is_refused_naming_the_file(tmp_path: Path, edit, message: str) -> None:
    path = _write(tmp_path, "bad", edit(GOOD))
    with pytest.raises(ConfigError, match=message) as info:
        load_label_config(path)
    assert str(path) in str(info.value)


def test_a_config_for_another_dataset_or_a_missing_file_is_refused(tmp_path: Path) -> None:
    path = _write(tmp_path, "toyset", GOOD)
    with pytest.raises(ConfigError, match="is for dataset 'toyset', not 'semanticposs'"):
        load_label_config(path, dataset="semanticposs")
    with pytest.raises(ConfigError, match="cannot be read"):
        load_label_config(tmp_path / "absent.yaml")


def test_resolve_picks_the_default_a_packaged_variant_or_a_file(tmp_path: Path) -> None:
    folder = tmp_path / "package"
    folder.mkdir()
    _write(folder, "toyset", GOOD)
    _write(folder, "toyset-2", GOOD.replace("  9: 2\n  12: 3\n", "  9: 2\n  12: 2\n").replace("  3: 12\n", ""))
    assert packaged_configs(folder) == ("toyset", "toyset-2")
    assert resolve_label_config("", folder=folder, default="toyset", dataset="toyset").num_classes == 3
    assert resolve_label_config("toyset-2", folder=folder, default="toyset", dataset="toyset").num_classes == 2
    own = _write(tmp_path, "mine", GOOD)
    assert resolve_label_config(str(own), folder=folder, default="toyset", dataset="toyset").path == own
    with pytest.raises(ConfigError, match=r"packaged: toyset, toyset-2"):
        resolve_label_config("toyset-3", folder=folder, default="toyset", dataset="toyset")


def test_learning_labels_maps_known_ids_and_names_the_file_for_others() -> None:
    lut = learning_lut({0: 0, 4: 1, 9: 2}, max_raw=20)
    np.testing.assert_array_equal(learning_labels(np.array([4, 0, 9, 4], np.uint32), lut, where="a.label"),
                                  np.array([1, 0, 2, 1], np.uint8))
    with pytest.raises(DataFileError, match=r"x/000001\.label holds ids \[7, 40\] .* \(3 points\)"):
        learning_labels(np.array([4, 7, 40, 7]), lut, where="x/000001.label")
    with pytest.raises(DataFileError, match=r"holds ids \[-1\]"):
        learning_labels(np.array([-1, 0]), lut, where="y.label")
    with pytest.raises(ConfigError, match="must map a raw id 0..20"):
        learning_lut({21: 1}, max_raw=20)
