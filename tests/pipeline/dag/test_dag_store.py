"""Write-then-read of stage outputs and sidecars, byte determinism, atomicity, fingerprints."""

from __future__ import annotations

import io
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.dag import ArtifactStore, SampleState, Sidecar, WorkUnit
from superflow.pipeline.dag.codec import TreeError, decode_tree, encode_tree, read_tree, write_tree
from superflow.pipeline.dag.fingerprint import canonical, config_slice, digest, stage_fingerprint
from superflow.pipeline.base.errors import DataFileError, StageError
from superflow.pipeline.base.records import SceneRecord
from superflow.schemas.errors import ConfigError

TREE = {
    "points": np.arange(12, dtype=np.float32).reshape(4, 3),
    "labels": np.array([1, 2, 3], dtype=np.uint8),
    "fortran": np.asfortranarray(np.arange(6, dtype=np.int64).reshape(2, 3)),
    "names": np.array(["CAM_FRONT", "CAM_BACK"]),
    "scalar": np.float64(2.5),
    "per_sample": {"s1": {"mask": np.array([True, False]), "n": 2}, "s2": {"mask": np.zeros(0, bool), "n": 0}},
    "pair": (1, "two", np.int32(3)),
    "list": [1.5, None, True, "x"],
    "empty": {},
}


def write_bytes(tree: object, compress: bool = False) -> bytes:
    buffer = io.BytesIO()
    write_tree(buffer, tree, compress=compress)
    return buffer.getvalue()


def assert_same_tree(a: object, b: object) -> None:
    assert type(a) is type(b), (a, b)
    if isinstance(a, dict):
        assert list(a) == list(b)  # type: ignore[arg-type]
        for key in a:
            assert_same_tree(a[key], b[key])  # type: ignore[index]
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b)  # type: ignore[arg-type]
        for x, y in zip(a, b):  # type: ignore[call-overload]
            assert_same_tree(x, y)
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape  # type: ignore[union-attr]
        np.testing.assert_array_equal(a, b)  # type: ignore[arg-type]
    else:
        assert a == b


@pytest.mark.parametrize("compress", [False, True])
def test_tree_round_trips_with_types(tmp_path: Path, compress: bool) -> None:
    path = tmp_path / "u.npz"
    path.write_bytes(write_bytes(TREE, compress))
    assert_same_tree(read_tree(path), TREE)


def test_equal_trees_give_identical_bytes_and_numpy_can_open_them(tmp_path: Path) -> None:
    first = write_bytes(TREE)
    assert write_bytes(TREE) == first
    path = tmp_path / "u.npz"
    path.write_bytes(first)
    with np.load(path, allow_pickle=False) as archive:
        np.testing.assert_array_equal(archive["0"], TREE["points"])
        assert b"per_sample" in archive["__tree__"].tobytes()


@pytest.mark.parametrize(
    ("tree", "message"),
    [
        ({"o": np.array([object()], dtype=object)}, "object array"),
        ({1: np.zeros(1)}, "keys must be str"),
        ({"__ndarray__": 0}, "keys must be str"),
        ({"p": Path("x")}, "PosixPath"),
    ],
)
def test_unstorable_values_are_refused(tree: object, message: str) -> None:
    with pytest.raises(StageError, match=message):
        write_bytes(tree)


def test_a_stored_type_whose_module_moved_is_refused() -> None:
    skeleton, arrays = encode_tree({"scene": SceneRecord("scene-0001", ("t1", "t2"))}, (SceneRecord,))
    moved = skeleton.replace(b"superflow.pipeline.base.records:", b"superflow.pipeline.gone.records:")
    with pytest.raises(TreeError, match=r"superflow.pipeline.gone.records:SceneRecord.*not one of the 1 stage-output types"):
        decode_tree(moved, arrays, (SceneRecord,))


def test_corrupt_or_truncated_file_is_a_data_file_error(tmp_path: Path) -> None:
    path = tmp_path / "u.npz"
    path.write_bytes(write_bytes(TREE)[:100])
    with pytest.raises(DataFileError, match="is unreadable"):
        read_tree(path)
    with pytest.raises(DataFileError):
        read_tree(tmp_path / "absent.npz")


def sidecar(fingerprint: str = "f" * 32, has_data: bool = True) -> Sidecar:
    return Sidecar(
        stage="st",
        unit="sc-000",
        version=3,
        fingerprint=fingerprint,
        samples={"a": SampleState("ok"), "b": SampleState("quarantined", "bad lidar"), "c": SampleState("skipped", "quarantined by x: y")},
        has_data=has_data,
        inputs={"dataset": "1" * 32},
        config={"k": [1, 2]},
        started_at=10.0,
        finished_at=12.5,
        worker="host:1",
    )


def test_store_round_trip_atomic_and_done(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    store.write_outputs("st", "sc-000", {"x": np.ones(3)})
    store.write_sidecar(sidecar())
    assert store.read_sidecar("st", "sc-000") == sidecar()
    assert store.read_sidecar("st", "sc-000").duration_s == 2.5  # type: ignore[union-attr]
    np.testing.assert_array_equal(store.read_outputs("st", "sc-000")["x"], np.ones(3))
    assert sorted(p.name for p in store.stage_dir("st").iterdir()) == ["sc-000.json", "sc-000.npz"]
    assert store.done("st", "sc-000", "f" * 32) == sidecar()
    assert store.done("st", "sc-000", "e" * 32) is None  # another fingerprint: stale
    store.data_path("st", "sc-000").unlink()
    assert store.done("st", "sc-000", "f" * 32) is None  # sidecar without its data: not done


def test_failed_write_leaves_no_temporary_and_keeps_the_old_file(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    store.write_outputs("st", "u", {"x": np.ones(2)})
    with pytest.raises(StageError):
        store.write_outputs("st", "u", {"x": np.array([object()], dtype=object)})
    assert [p.name for p in store.stage_dir("st").iterdir()] == ["u.npz"]
    np.testing.assert_array_equal(store.read_outputs("st", "u")["x"], np.ones(2))


def test_unusable_sidecars_read_as_missing(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    path = store.sidecar_path("st", "sc-000")
    path.parent.mkdir(parents=True)
    path.write_text("{not json")
    assert store.read_sidecar("st", "sc-000") is None
    path.write_text(sidecar().to_json().replace('"format_version": 1', '"format_version": 99'))
    assert store.read_sidecar("st", "sc-000") is None
    store.write_sidecar(sidecar())
    store.sidecar_path("st", "sc-000").rename(store.sidecar_path("st", "other"))
    assert store.read_sidecar("st", "other") is None  # describes another unit


def test_remove_temporaries(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    store.write_outputs("st", "u", {})
    (store.stage_dir("st") / ".u.npz.tmp-123-abc").write_bytes(b"partial")
    assert store.remove_temporaries("st") == 1
    assert [p.name for p in store.stage_dir("st").iterdir()] == ["u.npz"]
    assert store.remove_temporaries("never-ran") == 0


@dataclass(frozen=True)
class Section:
    size: tuple[int, int] = (2, 3)
    path: Path = Path("a/b")


def test_canonical_spells_equal_meanings_once() -> None:
    assert canonical(Section()) == {"size": [2, 3], "path": "a/b"}
    assert digest({"a": 1, "b": 2}) == digest({"b": 2, "a": 1})
    assert digest({"a": np.int64(1)}) == digest({"a": 1})
    assert digest({"a": 1.0}) != digest({"a": float("nan")})
    with pytest.raises(ConfigError, match="cannot fingerprint"):
        canonical({"f": object()})


def test_stage_fingerprint_covers_each_ingredient() -> None:
    unit = WorkUnit("sc-000", "sc", ("a", "b"))
    base = dict(name="st", version=1, config_slice={"k": 1}, input_fingerprints={"dataset": "x"}, unit=unit)
    fp = stage_fingerprint(**base)  # type: ignore[arg-type]
    assert stage_fingerprint(**base) == fp  # type: ignore[arg-type]
    changes = [
        {"name": "st2"},
        {"version": 2},
        {"config_slice": {"k": 2}},
        {"input_fingerprints": {"dataset": "y"}},
        {"unit": WorkUnit("sc-000", "sc", ("a",))},
    ]
    for change in changes:
        assert stage_fingerprint(**{**base, **change}) != fp, change  # type: ignore[arg-type]


def test_config_slice_reads_dotted_keys_of_dataclasses_and_mappings() -> None:
    config = {"outer": Section(), "plain": {"n": 3}}
    assert config_slice(config, ("outer.size", "plain.n", "outer"), stage="s") == {"outer.size": (2, 3), "plain.n": 3, "outer": Section()}
    with pytest.raises(ConfigError, match=r"stage 's' asks for config key 'outer.sise'.*size, path"):
        config_slice(config, ("outer.sise",), stage="s")
    with pytest.raises(ConfigError, match="is a value, not a section"):
        config_slice(config, ("plain.n.deeper",), stage="s")


def test_zip_members_carry_a_fixed_time() -> None:
    with zipfile.ZipFile(io.BytesIO(write_bytes(TREE))) as archive:
        assert {info.date_time for info in archive.infolist()} == {(1980, 1, 1, 0, 0, 0)}


def test_large_members_are_mapped_checked_and_read_selectively(tmp_path: Path) -> None:
    big = np.arange(600_000, dtype=np.float32).reshape(200_000, 3)  # 2.4 MB: memory-mapped when read
    path = tmp_path / "u.npz"
    path.write_bytes(write_bytes({"points": {"a": big}, "small": np.arange(3), "other": [big[:10]]}))
    tree = read_tree(path)
    np.testing.assert_array_equal(tree["points"]["a"], big)
    assert isinstance(tree["points"]["a"], np.memmap)
    tree["points"]["a"][0, 0] = -1.0  # copy-on-write: the process's copy changes, the file does not
    assert read_tree(path)["points"]["a"][0, 0] == 0.0
    only = read_tree(path, ["small"])
    assert list(only) == ["small"] and only["small"].tolist() == [0, 1, 2]
    with pytest.raises(DataFileError, match="not in the archive"):
        read_tree(path, ["nope"])
    data = bytearray(path.read_bytes())
    data[data.index(big[1000].tobytes())] ^= 0x01  # one flipped bit inside the big member's data
    path.write_bytes(bytes(data))
    with pytest.raises(DataFileError, match="CRC-32 mismatch"):
        read_tree(path)
    assert read_tree(path, ["small"])["small"].tolist() == [0, 1, 2]  # the damaged member is not read
