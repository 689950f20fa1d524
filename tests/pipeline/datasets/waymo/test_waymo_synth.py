"""The synthetic Waymo writer: the v2 layout and Arrow types (against the schemas generated from the v2
dataclasses, copied beside this file), unsorted rows in several row groups, determinism, bad arguments."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from superflow.schemas.errors import ConfigError
from superflow.synth.waymo import SyntheticWaymo, write_synthetic_waymo
from superflow.synth.waymo_tables import SCHEMAS

TAGS = ("camera_calibration", "camera_image", "lidar", "lidar_calibration", "lidar_camera_projection", "lidar_pose",
        "lidar_segmentation", "vehicle_pose")


def _declared() -> dict[str, dict[str, str]]:
    """tag -> {column: Arrow type} from waymo_v2_schemas.txt (`== tag/ (Class)` then `name: type` lines)."""
    out: dict[str, dict[str, str]] = {}
    tag = ""
    for line in (Path(__file__).parent / "waymo_v2_schemas.txt").read_text().splitlines():
        header = re.match(r"== (\w+)/ ", line)
        if header:
            tag = header[1]
            out[tag] = {}
        elif tag and not line.startswith(" ") and ": " in line:
            name, kind = line.split(": ", 1)
            out[tag][name] = kind
    return out


@pytest.mark.parametrize("tag", TAGS)
def test_columns_and_types_are_the_v2_schema(synthetic_waymo: SyntheticWaymo, tag: str) -> None:
    declared = _declared()[tag]
    for split, segments in synthetic_waymo.segments.items():
        for segment in segments:
            schema = pq.read_schema(synthetic_waymo.root / split / tag / f"{segment}.parquet")
            # Parquet names a list's child "element" where Arrow says "item": the same type.
            assert {f.name: str(f.type).replace("<element: ", "<item: ") for f in schema} == declared
    assert {f.name: str(f.type) for f in SCHEMAS[tag]} == declared


def test_layout_one_file_per_component_per_segment(synthetic_waymo: SyntheticWaymo) -> None:
    root = synthetic_waymo.root
    assert sorted(p.name for p in root.iterdir()) == ["training", "validation"]
    for split, segments in synthetic_waymo.segments.items():
        assert sorted(p.name for p in (root / split).iterdir()) == sorted(TAGS)
        for tag in TAGS:
            assert sorted(p.stem for p in (root / split / tag).glob("*.parquet")) == sorted(segments)
    segment = synthetic_waymo.segments["training"][0]
    lidar = pq.ParquetFile(root / "training" / "lidar" / f"{segment}.parquet")
    assert lidar.metadata.num_rows == 10 * 5 and lidar.metadata.num_row_groups > 1
    keys = lidar.read(columns=["key.frame_timestamp_micros", "key.laser_name"])
    stamps = keys.column(0).to_numpy()
    assert np.any(np.diff(stamps) < 0), "rows must not be sorted, as the bucket's are not"
    values = pq.read_table(root / "training" / "lidar" / f"{segment}.parquet",
                           columns=["[LiDARComponent].range_image_return1.shape", "key.laser_name"]).to_pylist()
    assert {(r["key.laser_name"], tuple(r["[LiDARComponent].range_image_return1.shape"])) for r in values} == {
        (1, (20, 240, 4)), (2, (6, 48, 4)), (3, (6, 48, 4)), (4, (6, 48, 4)), (5, (6, 48, 4))}
    labelled = pq.read_table(root / "training" / "lidar_segmentation" / f"{segment}.parquet",
                             columns=["key.frame_timestamp_micros", "key.laser_name"]).to_pydict()
    assert set(labelled["key.laser_name"]) == {1} and len(labelled["key.laser_name"]) == 2  # frames 0 and 5


def test_jpegs_and_calibrations(synthetic_waymo: SyntheticWaymo) -> None:
    segment = synthetic_waymo.segments["validation"][0]
    folder = synthetic_waymo.root / "validation"
    images = pq.read_table(folder / "camera_image" / f"{segment}.parquet",
                           columns=["key.camera_name", "[CameraImageComponent].image"]).to_pylist()
    assert len(images) == 10 * 5 and {r["key.camera_name"] for r in images} == {1, 2, 3, 4, 5}
    assert all(r["[CameraImageComponent].image"][:2] == b"\xff\xd8" for r in images)
    calibration = pq.read_table(folder / "lidar_calibration" / f"{segment}.parquet").to_pylist()
    values = {r["key.laser_name"]: r["[LiDARCalibrationComponent].beam_inclination.values"] for r in calibration}
    assert len(values[1]) == 20 and values[1] == sorted(values[1])  # TOP: its own table, ascending
    assert all(values[laser] is None for laser in (2, 3, 4, 5))  # the others: min and max only


def _files(root: Path) -> list[Path]:
    return sorted(p.relative_to(root) for p in root.rglob("*.parquet"))


def test_same_seed_same_bytes(tmp_path: Path) -> None:
    kwargs = dict(splits=(("training", 1),), frames=2, top_size=(8, 32), short_size=(2, 8), image_width=32)
    a = write_synthetic_waymo(tmp_path / "a", seed=3, **kwargs)
    b = write_synthetic_waymo(tmp_path / "b", seed=3, **kwargs)
    assert _files(a.root) == _files(b.root) and len(_files(a.root)) == len(TAGS)
    for rel in _files(a.root):
        assert (a.root / rel).read_bytes() == (b.root / rel).read_bytes(), rel


@pytest.mark.parametrize("kwargs, message", [
    ({"frames": 0}, "frames >= 1"), ({"splits": (("training", 0),)}, "segments >= 1"), ({"image_width": 8}, "image_width"),
])
def test_bad_arguments(tmp_path: Path, kwargs: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        write_synthetic_waymo(tmp_path, **kwargs)
