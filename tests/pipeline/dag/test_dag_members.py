"""Blosc-compressed work-store members (issue 22.5): every dtype the stages store round-trips, equal
trees give equal bytes, a damaged or tampered member is one DataFileError and never wrong values, and
an archive the earlier codec wrote (raw or deflated `.npy` members) still reads."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.base.errors import DataFileError
from superflow.pipeline.dag import ArtifactStore
from superflow.pipeline.dag.codec import TREE_MEMBER, encode_tree, read_tree, write_tree

RNG = np.random.default_rng(7)
LABELS = np.repeat(np.repeat(RNG.integers(0, 200, (9, 16)), 40, axis=0), 40, axis=1)  # 360 x 640 blocks
ARRAYS = {
    "bool": RNG.random(50) > 0.5,
    "u1": LABELS.astype(np.uint8),
    "u2": LABELS.astype(np.uint16) * 300,
    "i2": LABELS.astype(np.int16) - 100,
    "i4": RNG.integers(-(2**31), 2**31 - 1, 1000, dtype=np.int32),
    "i8": RNG.integers(-(2**62), 2**62, 100, dtype=np.int64),
    "f2": RNG.standard_normal((40, 64)).astype(np.float16),
    "f4": RNG.standard_normal((6, 8, 16, 32)).astype(np.float32),
    "f8": RNG.standard_normal((3, 4)),
    "nan_inf": np.array([np.nan, np.inf, -np.inf, -0.0, 1e-310], dtype=np.float64),
    "strings": np.array(["CAM_FRONT", "CAM_BACK_LEFT", ""]),
    "string_scalar": np.array("a token"),
    "scalar_f8": np.array(2.5),
    "fortran": np.asfortranarray(RNG.standard_normal((5, 7)).astype(np.float32)),
    "strided": np.arange(100, dtype=np.int32)[::3],
    "empty": np.zeros((0, 3), np.float32),
}


def write_bytes(tree: object, compress: bool = True) -> bytes:
    buffer = io.BytesIO()
    write_tree(buffer, tree, compress=compress)
    return buffer.getvalue()


def member_names(data: bytes) -> list[str]:
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        return archive.namelist()


@pytest.mark.parametrize("name", list(ARRAYS))
def test_every_dtype_round_trips_compressed(tmp_path: Path, name: str) -> None:
    array = ARRAYS[name]
    path = tmp_path / "u.npz"
    path.write_bytes(write_bytes({"a": array, "np_scalar": np.float32(1.5)}))
    back = read_tree(path)
    assert back["a"].dtype == array.dtype and back["a"].shape == array.shape
    np.testing.assert_array_equal(back["a"], array)
    assert back["np_scalar"] == np.float32(1.5) and type(back["np_scalar"]) is np.float32
    assert back["a"].flags.f_contiguous if name == "fortran" else back["a"].flags.c_contiguous  # numpy's own layout
    expected = "0.npy" if array.size == 0 else "0.blosc"  # Blosc cannot take an empty buffer
    assert member_names(path.read_bytes())[1] == expected


def test_label_maps_shrink_and_equal_trees_give_identical_bytes() -> None:
    tree = {"segments": ARRAYS["u1"], "classes": ARRAYS["i2"]}
    compressed, raw = write_bytes(tree), write_bytes(tree, compress=False)
    assert len(compressed) * 20 < len(raw)  # 16 x 9 constant blocks: Blosc's LZ4 finds the runs
    assert write_bytes(tree) == compressed
    assert member_names(raw) == [TREE_MEMBER, "0.npy", "1.npy"]


def blosc_frame_offset(data: bytes, name: str) -> int:
    """Where member `name`'s Blosc frame starts in the archive's bytes (after its .npy header)."""
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        info = archive.getinfo(name)
        member = archive.read(name)
    local = info.header_offset + 30 + int.from_bytes(data[info.header_offset + 26:info.header_offset + 28], "little")
    local += int.from_bytes(data[info.header_offset + 28:info.header_offset + 30], "little")
    stream = io.BytesIO(member)
    np.lib.format.read_magic(stream)
    np.lib.format.read_array_header_2_0(stream)
    return local + stream.tell()


def test_a_flipped_bit_in_a_compressed_member_is_a_crc_error_and_other_members_still_read(tmp_path: Path) -> None:
    data = bytearray(write_bytes({"maps": ARRAYS["f4"], "small": np.arange(3)}))
    data[blosc_frame_offset(bytes(data), "0.blosc") + 200] ^= 0x10
    path = tmp_path / "u.npz"
    path.write_bytes(bytes(data))
    with pytest.raises(DataFileError, match="CRC-32") as caught:
        read_tree(path)
    assert "\n" not in str(caught.value)
    assert read_tree(path, ["small"])["small"].tolist() == [0, 1, 2]  # the damaged member is not read


def rewrite_member(data: bytes, name: str, payload: bytes) -> bytes:
    """The archive with member `name` replaced by `payload`, its CRC-32 recomputed (a consistent tamper)."""
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(data)) as old, zipfile.ZipFile(out, "w") as new:
        for info in old.infolist():
            new.writestr(info, payload if info.filename == name else old.read(info))
    return out.getvalue()


def blosc_member(array: np.ndarray, header_shape: tuple[int, ...], frame_edit: slice | None = None,
                 garbage: bool = False) -> bytes:
    """A `.blosc` member of `array` whose .npy header claims `header_shape`, its frame cut to `frame_edit`
    (or, with `garbage`, its compressed blocks overwritten after Blosc's 16-byte header)."""
    with zipfile.ZipFile(io.BytesIO(write_bytes({"a": array}))) as archive:
        member = archive.read("0.blosc")
    stream = io.BytesIO(member)
    np.lib.format.read_magic(stream)
    np.lib.format.read_array_header_2_0(stream)
    frame = member[stream.tell():]
    header = io.BytesIO()
    np.lib.format.write_array_header_2_0(header, {"descr": np.lib.format.dtype_to_descr(array.dtype),
                                                  "fortran_order": False, "shape": header_shape})
    frame = frame[frame_edit] if frame_edit is not None else frame
    return header.getvalue() + (frame[:16] + b"\xff" * (len(frame) - 16) if garbage else frame)


@pytest.mark.parametrize(
    ("case", "payload", "message"),
    [
        ("shape the frame does not hold", blosc_member(ARRAYS["i4"], (999,)), "Blosc frame holds 4000 bytes"),
        ("truncated frame", blosc_member(ARRAYS["i4"], (1000,), slice(0, 300)), "Blosc frame holds"),
        ("frame shorter than its header", blosc_member(ARRAYS["i4"], (1000,), slice(0, 8)), "truncated"),
        ("garbage frame", blosc_member(ARRAYS["u1"], ARRAYS["u1"].shape, garbage=True), "does not decompress"),
        ("object dtype", b"\x93NUMPY\x02\x00" + (b"{'descr': '|O', 'fortran_order': False, 'shape': (1,), }"
                                                  + b" " * 6 + b"\n")[:64].ljust(63) + b"\n", "object array|unreadable"),
    ],
)
def test_a_consistently_tampered_compressed_member_is_one_data_file_error(tmp_path: Path, case: str, payload: bytes,
                                                                         message: str) -> None:
    good = write_bytes({"a": ARRAYS["i4"]})
    path = tmp_path / "u.npz"
    path.write_bytes(rewrite_member(good, "0.blosc", payload))
    with pytest.raises(DataFileError, match=message) as caught:
        read_tree(path)
    assert "\n" not in str(caught.value)


def old_codec_archive(tree: object, method: int) -> bytes:
    """An archive as the codec wrote it before Blosc members (`<n>.npy` members, stored or deflated)."""
    skeleton, arrays = encode_tree(tree)
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", compression=method) as archive:
        for name, array in [(TREE_MEMBER, np.frombuffer(skeleton, dtype=np.uint8)),
                            *((f"{i}.npy", a) for i, a in enumerate(arrays))]:
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = method
            with archive.open(info, mode="w", force_zip64=True) as member:
                np.lib.format.write_array(member, array, allow_pickle=False)
    return out.getvalue()


@pytest.mark.parametrize("method", [zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED])
def test_an_archive_of_the_earlier_codec_still_reads(tmp_path: Path, method: int) -> None:
    tree = {"big": np.arange(400_000, dtype=np.float32), **{k: v for k, v in ARRAYS.items() if k != "fortran"}}
    path = tmp_path / "u.npz"
    path.write_bytes(old_codec_archive(tree, method))
    back = read_tree(path)
    for key, value in tree.items():
        assert back[key].dtype == value.dtype
        np.testing.assert_array_equal(back[key], value)
    assert isinstance(back["big"], np.memmap) == (method == zipfile.ZIP_STORED)  # raw and large: mapped as before
    if method == zipfile.ZIP_STORED:  # what the earlier codec wrote without compress, byte for byte
        assert write_bytes(tree, compress=False) == path.read_bytes()


def test_the_store_compresses_by_default_and_reads_a_unit_of_the_earlier_codec(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    outputs = {"superpixels": ARRAYS["u1"], "maps": ARRAYS["f4"]}
    assert member_names(store.write_outputs("st", "new-000", outputs).read_bytes())[1:] == ["0.blosc", "1.blosc"]
    old = store.data_path("st", "old-000")
    old.write_bytes(old_codec_archive(outputs, zipfile.ZIP_STORED))
    for unit in ("new-000", "old-000"):
        back = store.read_outputs("st", unit, ["maps"])
        assert list(back) == ["maps"]
        np.testing.assert_array_equal(back["maps"], ARRAYS["f4"])
    data = bytearray(old.read_bytes())
    data[data.index(ARRAYS["f4"][0, 0, 0].tobytes())] ^= 0x01
    old.write_bytes(bytes(data))
    with pytest.raises(DataFileError, match=r"CRC-32.*recompute it: run the same command with --stage st --force"):
        store.read_outputs("st", "old-000")


@pytest.mark.parametrize("name", sorted(ARRAYS))
def test_the_fast_header_reader_agrees_with_numpys(name: str) -> None:
    from superflow.pipeline.dag.members import read_header

    stream = io.BytesIO()
    np.lib.format.write_array(stream, ARRAYS[name], allow_pickle=False)
    for at in (0, 5):  # at the start of a stream and after other bytes
        data = b"x" * at + stream.getvalue()
        ours, theirs = io.BytesIO(data), io.BytesIO(data)
        ours.seek(at)
        theirs.seek(at)
        version = np.lib.format.read_magic(theirs)
        numpy_reader = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        assert read_header(ours, name) == numpy_reader(theirs)
        assert ours.tell() == theirs.tell()


def test_a_header_in_another_form_goes_to_numpys_parser_and_an_object_dtype_is_refused() -> None:
    from superflow.pipeline.dag.members import read_header

    structured = np.zeros(3, dtype=[("a", "<i4"), ("b", "<f8")])
    stream = io.BytesIO()
    np.lib.format.write_array(stream, structured, allow_pickle=False)
    stream.seek(0)
    assert read_header(stream, "s") == ((3,), False, structured.dtype)
    stream = io.BytesIO()
    np.lib.format.write_array_header_1_0(stream, {"descr": "|O", "fortran_order": False, "shape": (2,)})
    stream.seek(0)
    with pytest.raises(ValueError, match="object array"):
        read_header(stream, "o")
