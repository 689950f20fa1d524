"""The ScribbleKITTI adapter on the synthetic root: the contract, labels by split (scribbles for train,
dense for valid, none for test), SemanticKITTI's poses, the official split and the label config."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.datasets.catalog import adapter_entry, open_adapter
from superflow.pipeline.datasets.label_config import load_label_config
from superflow.pipeline.datasets.scribblekitti.adapter import LABEL_CONFIGS, ScribbleKittiAdapter
from superflow.pipeline.datasets.semantickitti.constants import CLASS_NAMES, LEARNING_MAP, LEARNING_MAP_INV
from superflow.schemas.errors import ConfigError
from superflow.synth.scribblekitti import SyntheticScribbleKitti
from tests.pipeline.datasets.adapter_contract import bump_mtime, check_adapter, check_stamp_follows_file, record_files

MAP = np.zeros(0x10000, dtype=np.uint8)
for _raw, _learned in LEARNING_MAP.items():
    MAP[_raw] = _learned


def _open(root: Path, **options: object) -> ScribbleKittiAdapter:
    return open_adapter(adapter_entry("scribblekitti"), str(root), "", **options)


def test_the_adapter_meets_the_contract(synthetic_scribble: SyntheticScribbleKitti) -> None:
    adapter = _open(synthetic_scribble.root)
    check_adapter(adapter)
    assert adapter.name == "scribblekitti" and adapter.has_poses and not adapter.has_cameras
    assert adapter.class_names == CLASS_NAMES
    assert [s.name for s in adapter.scenes()] == ["00", "08", "11"]


def test_train_reads_scribbles_valid_dense_test_none(synthetic_scribble: SyntheticScribbleKitti) -> None:
    adapter = _open(synthetic_scribble.root)
    sequences = synthetic_scribble.root / "sequences"
    for token in ("00_000000", "00_000001", "08_000001"):
        record = adapter.record(token)
        folder = "scribbles" if token.startswith("00") else "labels"
        assert record.lidarseg_path == sequences / token[:2] / folder / f"{token[3:]}.label"
        expected = MAP[np.fromfile(record.lidarseg_path, dtype="<u4") & 0xFFFF]
        np.testing.assert_array_equal(adapter.scan(record).label, expected)
    train = adapter.scan(adapter.record("00_000000")).label
    dense = MAP[np.fromfile(sequences / "00" / "labels" / "000000.label", dtype="<u4") & 0xFFFF]
    assert (train == 0).mean() > 0.85 and (dense == 0).mean() < 0.1  # scribbles, not the dense labels beside
    test = adapter.record("11_000000")
    assert test.lidarseg_path is None and not adapter.scan(test).label.any()


def test_poses_are_semantickittis(synthetic_scribble: SyntheticScribbleKitti) -> None:
    adapter = _open(synthetic_scribble.root)
    for sequence in ("00", "08"):
        for i in range(2):
            np.testing.assert_allclose(adapter.record(f"{sequence}_{i:06d}").global_from_lidar,
                                       synthetic_scribble.kitti.lidar_poses[sequence][i], atol=1e-9)
    assert adapter.record("00_000001").timestamp_us == 100_000


@pytest.mark.parametrize("split, sequences", [("train", ["00"]), ("valid", ["08"]), ("test", ["11"])])
def test_official_split(synthetic_scribble: SyntheticScribbleKitti, split: str, sequences: list[str]) -> None:
    assert [s.name for s in _open(synthetic_scribble.root, split=split).scenes()] == sequences


def test_unknown_split_and_scene(synthetic_scribble: SyntheticScribbleKitti) -> None:
    with pytest.raises(ConfigError, match="unknown ScribbleKITTI split 'val'; known: \\['test', 'train', 'valid'\\]"):
        _open(synthetic_scribble.root, split="val")
    with pytest.raises(ConfigError, match=r"names sequences \['00'\], which .* does not hold in split valid"):
        _open(synthetic_scribble.root, split="valid", scenes=("00",))


def test_label_config_is_semantickittis_map_and_can_be_replaced(synthetic_scribble: SyntheticScribbleKitti,
                                                                 tmp_path: Path) -> None:
    config = load_label_config(LABEL_CONFIGS / "scribblekitti.yaml", dataset="scribblekitti")
    assert dict(config.learning_map) == dict(LEARNING_MAP)  # VERIFIED identical (ScribbleKITTI's own yaml)
    assert dict(config.learning_map_inv) == dict(LEARNING_MAP_INV) and config.class_names == CLASS_NAMES
    text = (LABEL_CONFIGS / "scribblekitti.yaml").read_text()
    cars = text.split("learning_map:")[0] + "learning_map:\n" + "".join(
        f"  {raw}: {1 if learned == 1 else 0}\n" for raw, learned in LEARNING_MAP.items()) + \
        "learning_map_inv:\n  0: 0\n  1: 10\n"
    path = tmp_path / "cars.yaml"
    path.write_text(cars)
    adapter = _open(synthetic_scribble.root, label_config=str(path))
    assert adapter.class_names == ("car",)
    assert set(np.unique(adapter.scan(adapter.record("08_000000")).label).tolist()) == {0, 1}
    with pytest.raises(ConfigError, match="not a label config of scribblekitti"):
        _open(synthetic_scribble.root, label_config="semantickitti-20")
    poss = Path(LABEL_CONFIGS.parent / "semanticposs" / "semanticposs.yaml")
    with pytest.raises(ConfigError, match="is for dataset 'semanticposs', not 'scribblekitti'"):
        _open(synthetic_scribble.root, label_config=str(poss))


def test_stamps_follow_the_scribble_and_sequence_files(synthetic_scribble: SyntheticScribbleKitti,
                                                       tmp_path: Path) -> None:
    root = tmp_path / "dataset"
    shutil.copytree(synthetic_scribble.root, root)
    adapter = ScribbleKittiAdapter(root)
    record = adapter.record("00_000000")
    sequence = root / "sequences" / "00"
    assert record_files(record) == (sequence / "velodyne" / "000000.bin", sequence / "scribbles" / "000000.label")
    for path in (*record_files(record), sequence / "calib.txt", sequence / "poses.txt", sequence / "times.txt"):
        check_stamp_follows_file(adapter, "00_000000", path)
    check_stamp_follows_file(adapter, "08_000000", root / "sequences" / "08" / "labels" / "000000.label")
    before = adapter.input_stamp("00_000000")
    bump_mtime(sequence / "labels" / "000000.label")  # the dense labels beside the scribbles are not read
    assert adapter.input_stamp("00_000000") == before
