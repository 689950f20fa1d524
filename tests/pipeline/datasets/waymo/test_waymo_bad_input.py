"""Every malformed Waymo input fails with our error type, naming the file (and the segment, the component,
the frame) and what to do; a dataroot of another layout names what was expected and what it looks like."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from superflow.pipeline.base.errors import DataFileError, DatasetError, MissingTableError
from superflow.pipeline.datasets.catalog import ADAPTERS, adapter_entry, open_adapter
from superflow.pipeline.datasets.waymo.adapter import WaymoAdapter
from superflow.synth.waymo import SyntheticWaymo, write_synthetic_waymo

TOP_VALUES = "[LiDARCalibrationComponent].beam_inclination.values"
SEMANTIC_VALUES = "[LiDARSegmentationLabelComponent].range_image_return1.values"


def _segment(root: Path) -> str:
    return sorted(p.stem for p in (root / "training" / "vehicle_pose").glob("*.parquet"))[0]


def _rewrite(root: Path, tag: str, segment: str, edit: Callable[[pa.Table], pa.Table]) -> Path:
    path = root / "training" / tag / f"{segment}.parquet"
    pq.write_table(edit(pq.read_table(path)), path)
    return path


def _first_frame(adapter: WaymoAdapter, segment: str) -> str:
    return next(s for s in adapter.scenes() if s.name == segment).sample_tokens[0]


def test_a_missing_component_names_it_and_the_segment(waymo_copy: Path) -> None:
    segment = _segment(waymo_copy)
    (waymo_copy / "training" / "lidar_pose" / f"{segment}.parquet").unlink()
    adapter = WaymoAdapter(waymo_copy)
    record = adapter.record(_first_frame(adapter, segment))  # the record reads no lidar_pose
    with pytest.raises(DataFileError, match=rf"segment {segment} has no lidar_pose component: .*lidar_pose/{segment}"
                                            r"\.parquet is missing; download the lidar_pose files of this segment"):
        adapter.scan(record)
    (waymo_copy / "training" / "camera_image" / f"{segment}.parquet").unlink()
    with pytest.raises(DataFileError, match=rf"segment {segment} has no camera_image component"):
        adapter.record(adapter.scenes()[0].sample_tokens[1])


def test_inclination_count_disagreeing_with_the_image_is_a_frame_error(waymo_copy: Path) -> None:
    segment = _segment(waymo_copy)

    def drop_one_beam(table: pa.Table) -> pa.Table:
        values = [None if v is None else v[:-1] for v in table.column(TOP_VALUES).to_pylist()]
        return table.set_column(table.schema.get_field_index(TOP_VALUES), TOP_VALUES,
                                pa.array(values, pa.list_(pa.float64())))

    _rewrite(waymo_copy, "lidar_calibration", segment, drop_one_beam)
    adapter = WaymoAdapter(waymo_copy)
    token = _first_frame(adapter, segment)
    with pytest.raises(DataFileError, match=rf"frame {token.split('/')[1]} of segment {segment} .* laser TOP return 1: "
                                            "the range image has 20 rows but lidar_calibration of laser 1 stores 19 beam"):
        adapter.scan(adapter.record(token))
    other = next(s for s in adapter.scenes() if s.name != segment).sample_tokens[0]
    assert len(adapter.scan(adapter.record(other))) > 0  # other segments are untouched


def test_a_label_outside_the_map_names_the_file(waymo_copy: Path) -> None:
    segment = _segment(waymo_copy)

    def type_30(table: pa.Table) -> pa.Table:
        values = table.column(SEMANTIC_VALUES).to_pylist()
        values[0] = [30 if i % 2 else v for i, v in enumerate(values[0])]
        return table.set_column(table.schema.get_field_index(SEMANTIC_VALUES), SEMANTIC_VALUES,
                                pa.array(values, pa.list_(pa.int32())))

    path = _rewrite(waymo_copy, "lidar_segmentation", segment, type_30)
    stamp = pq.read_table(path, columns=["key.frame_timestamp_micros"]).column(0)[0].as_py()
    adapter = WaymoAdapter(waymo_copy)
    with pytest.raises(DataFileError, match=rf"label file frame {stamp} of segment {segment} \({path}\) holds ids \[30\]"):
        adapter.scan(adapter.record(f"{segment}/{stamp}"))


def test_a_truncated_file(waymo_copy: Path) -> None:
    segment = _segment(waymo_copy)
    adapter = WaymoAdapter(waymo_copy)
    token = _first_frame(adapter, segment)
    path = waymo_copy / "training" / "lidar" / f"{segment}.parquet"
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(DataFileError, match=rf"{path} \(lidar of segment {segment}\) is not a readable Parquet file"):
        adapter.scan(adapter.record(token))


def test_a_frame_missing_from_a_component(waymo_copy: Path) -> None:
    segment = _segment(waymo_copy)
    adapter = WaymoAdapter(waymo_copy)
    token = _first_frame(adapter, segment)
    stamp = int(token.split("/")[1])
    path = _rewrite(waymo_copy, "lidar_pose", segment,
                    lambda t: t.filter(pc.not_equal(t.column("key.frame_timestamp_micros"), stamp)))
    with pytest.raises(DataFileError, match=rf"{path} \(lidar_pose of segment {segment}\) has no row for "
                                            rf"frame_timestamp_micros={stamp}, laser_name=1"):
        adapter.scan(adapter.record(token))


def test_a_dataroot_of_another_layout(synthetic_waymo: SyntheticWaymo, tmp_path: Path) -> None:
    with pytest.raises(MissingTableError, match=rf"{tmp_path} is not a Waymo Open Dataset v2 folder: expected the "
                                                r"component folders .*vehicle_pose/<segment>\.parquet.*/training/vehicle_pose/"):
        WaymoAdapter(tmp_path)
    for root in (synthetic_waymo.root, synthetic_waymo.root / "validation"):
        with pytest.raises(DatasetError, match=r"looks like another dataset instead: waymo .*--dataset waymo"):
            open_adapter(adapter_entry("semantickitti"), str(root), "v1.0-trainval", adapters=ADAPTERS)


def test_repository_testdata_types_are_cast(tmp_path: Path, synthetic_waymo: SyntheticWaymo) -> None:
    """float32 vehicle poses and string camera names (the repository's own test files) read as declared."""
    plain = write_synthetic_waymo(tmp_path / "plain", splits=(("training", 1),), frames=2, projection=False)
    quirky = write_synthetic_waymo(tmp_path / "quirky", splits=(("training", 1),), frames=2, projection=False, quirks=True)
    segment = plain.segments["training"][0]
    schema = pq.read_schema(quirky.root / "training" / "vehicle_pose" / f"{segment}.parquet")
    assert schema.field("[VehiclePoseComponent].world_from_vehicle.transform").type.value_type == pa.float32()
    a, b = WaymoAdapter(plain.root), WaymoAdapter(quirky.root)
    token = a.scenes()[0].sample_tokens[1]
    ra, rb = a.record(token), b.record(token)
    np.testing.assert_allclose(rb.global_from_lidar, ra.global_from_lidar, atol=1e-4)
    assert [c.channel for c in rb.cameras] == [c.channel for c in ra.cameras]
    np.testing.assert_array_equal(b.image(rb.cameras[2]), a.image(ra.cameras[2]))
    np.testing.assert_allclose(b.scan(rb).xyz, a.scan(ra).xyz, atol=1e-3)
