"""One array as one member of a work-store archive (`codec.py`), stored raw or compressed.

Two encodings, told apart by the member's name:

    <n>.npy      the array as numpy writes it (`np.lib.format`): what every archive held before, and
                 what `compress=False` and arrays Blosc cannot take (empty ones, or over 2 GiB) still
                 get. A large one is memory-mapped copy-on-write when read.
    <n>.blosc    the same .npy header, then one Blosc frame of the array's bytes in C order (LZ4 with
                 byte shuffle: ~1-2 GB/s a core either way; superpixel label maps shrink 35-60x, float
                 maps ~1.2x). Read whole and decompressed into a fresh array.

Either way the member's zip CRC-32 covers its stored bytes and is checked before a value is returned,
and the header's shape and dtype must match what the frame decompresses to, so a damaged member is
an error (BadZipFile or ValueError, which `read_tree` turns into one DataFileError), never wrong values.
An archive written before `.blosc` members existed holds only `.npy` ones and reads as it always did:
the stored values are the same either way, so no fingerprint changes and a resumed run stays exact.
"""

from __future__ import annotations

import io
import re
import zipfile
import zlib
from typing import IO, Any

import numpy as np
from numcodecs import blosc
from numcodecs.blosc import Blosc

RAW_SUFFIX = ".npy"
BLOSC_SUFFIX = ".blosc"
MAP_MIN_BYTES = 1 << 20  # raw members at least this large are memory-mapped when read
_BLOSC = Blosc(cname="lz4", clevel=5, shuffle=Blosc.SHUFFLE)  # measured in benchmarks/README.md (issue 22.5)
_BLOSC_HEADER = 16  # version, versionlz, flags, typesize, then nbytes, blocksize, cbytes (uint32 LE)
_FIXED_TIME = (1980, 1, 1, 0, 0, 0)  # the earliest time a zip can hold; any constant would do
# The header numpy writes for a plain array, e.g. {'descr': '|u1', 'fortran_order': False, 'shape': (900, 1600), }.
# numpy parses every header with `ast.literal_eval` (~0.25 ms, as long as decompressing a label map);
# this exact form is read by the pattern, anything else by numpy.
_PLAIN_HEADER = re.compile(r"\{'descr': '([<>|=][A-Za-z][0-9]*)', 'fortran_order': (True|False), "
                           r"'shape': \(((?:[0-9]+, )*(?:[0-9]+,?)?)\), \} *\n")


def member_name(index: int, array: np.ndarray, compress: bool) -> str:
    """The name array number `index` is stored under: `.blosc` when compressing and Blosc takes it."""
    blosc_fits = 0 < array.nbytes <= blosc.MAX_BUFFERSIZE
    return f"{index}{BLOSC_SUFFIX if compress and blosc_fits else RAW_SUFFIX}"


def write_member(archive: zipfile.ZipFile, name: str, array: np.ndarray) -> None:
    """Add `array` to `archive` as the member `name` (a name `member_name` gave), with a fixed timestamp."""
    info = zipfile.ZipInfo(name, date_time=_FIXED_TIME)
    info.compress_type = zipfile.ZIP_STORED
    with archive.open(info, mode="w", force_zip64=True) as member:
        if name.endswith(BLOSC_SUFFIX):
            _write_blosc(member, array)
        else:
            np.lib.format.write_array(member, array, allow_pickle=False)


def _write_blosc(member: IO[bytes], array: np.ndarray) -> None:
    header = np.lib.format.header_data_from_array_1_0(array)
    np.lib.format.write_array_header_2_0(member, header)
    data = np.ascontiguousarray(array.T if header["fortran_order"] else array)
    member.write(_BLOSC.encode(_shuffle_view(data)))


def _shuffle_view(array: np.ndarray) -> np.ndarray:
    """The array's bytes as unsigned integers of its item size (what Blosc shuffles by), or as bytes."""
    size, flat = array.dtype.itemsize, array.reshape(-1)
    return flat.view(f"u{size}") if size in (2, 4, 8) else flat.view(np.uint8)


def stored_name(archive: zipfile.ZipFile, index: int) -> str:
    """The stored name of array number `index` (KeyError when the archive has neither encoding)."""
    for suffix in (BLOSC_SUFFIX, RAW_SUFFIX):
        name = f"{index}{suffix}"
        if name in archive.NameToInfo:
            return name
    raise KeyError(f"array member {index} not in the archive")


def read_member(archive: zipfile.ZipFile, raw: IO[bytes], path: Any, name: str) -> np.ndarray:
    """The array stored as member `name` of `archive` (`raw`: the same file opened for reading)."""
    info = archive.getinfo(name)
    if name.endswith(BLOSC_SUFFIX):
        return _read_blosc(archive.read(info), name)  # ZipFile.read checks the CRC-32
    if info.compress_type != zipfile.ZIP_STORED or info.file_size < MAP_MIN_BYTES:
        return _read_raw(archive.read(info), name)  # ZipFile.read checks the CRC-32
    return _map_member(archive, info, raw, path)


def _read_raw(data: bytes, name: str) -> np.ndarray:
    """A .npy member's array from its bytes (a copy: the bytes go)."""
    stream = io.BytesIO(data)
    shape, fortran, dtype = read_header(stream, name)
    body = memoryview(data)[stream.tell():]
    count = int(np.prod(shape, dtype=np.int64))
    if dtype.itemsize == 0:  # nothing to count bytes by: numpy's reader
        return np.lib.format.read_array(io.BytesIO(data), allow_pickle=False)
    if len(body) != dtype.itemsize * count:
        raise ValueError(f"member {name}: {len(body)} bytes of data, its header says {count} x {dtype}")
    return np.frombuffer(body, dtype=dtype, count=count).reshape(shape, order="F" if fortran else "C").copy(
        order="F" if fortran else "C")


def _read_blosc(data: bytes, name: str) -> np.ndarray:
    stream = io.BytesIO(data)
    shape, fortran, dtype = read_header(stream, name)
    frame = memoryview(data)[stream.tell():]
    out = np.empty(shape[::-1] if fortran else shape, dtype=dtype)
    if len(frame) < _BLOSC_HEADER:
        raise ValueError(f"member {name}: its Blosc frame is truncated")
    nbytes, cbytes = int.from_bytes(frame[4:8], "little"), int.from_bytes(frame[12:16], "little")
    if nbytes != out.nbytes or cbytes != len(frame):
        raise ValueError(f"member {name}: its Blosc frame holds {nbytes} bytes in {cbytes}, its header says "
                         f"{out.nbytes} bytes in {len(frame)}")
    try:
        _BLOSC.decode(frame, out=_shuffle_view(out))
    except (RuntimeError, SystemError, ValueError) as exc:
        raise ValueError(f"member {name}: its Blosc frame does not decompress ({exc})") from None
    return out.T if fortran else out


def read_header(stream: IO[bytes], name: str) -> tuple[tuple[int, ...], bool, np.dtype]:
    """(shape, fortran_order, dtype) of the .npy header at the stream's position, which is left just
    past it; ValueError for a header version other than 1.0 / 2.0 or an object dtype."""
    start = stream.tell()
    version = np.lib.format.read_magic(stream)
    if version not in ((1, 0), (2, 0)):
        raise ValueError(f"member {name}: .npy header version {version}, not 1.0 or 2.0")
    width = 2 if version == (1, 0) else 4
    length = int.from_bytes(stream.read(width), "little")
    match = _PLAIN_HEADER.fullmatch(stream.read(length).decode("latin1"))
    if match is None:  # another form numpy may write: numpy's own parser
        stream.seek(start + np.lib.format.MAGIC_LEN)
        reader = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, fortran, dtype = reader(stream)
    else:
        dtype = np.dtype(match.group(1))
        fortran = match.group(2) == "True"
        shape = tuple(int(v) for v in match.group(3).split(",") if v.strip())
    if dtype.hasobject:
        raise ValueError(f"member {name} is an object array")
    return shape, fortran, dtype


def _map_member(archive: zipfile.ZipFile, info: zipfile.ZipInfo, raw: IO[bytes], path: Any) -> np.ndarray:
    """A large raw member mapped copy-on-write, its CRC-32 checked over the mapping."""
    name = info.filename
    raw.seek(info.header_offset)
    local = raw.read(30)
    if len(local) != 30 or local[:4] != b"PK\x03\x04":
        raise zipfile.BadZipFile(f"member {name}: bad local header")
    start = info.header_offset + 30 + int.from_bytes(local[26:28], "little") + int.from_bytes(local[28:30], "little")
    raw.seek(start)
    shape, fortran, dtype = read_header(raw, name)
    offset = raw.tell()
    raw.seek(start)
    crc = zlib.crc32(raw.read(offset - start))
    if offset - start + dtype.itemsize * int(np.prod(shape, dtype=np.int64)) != info.file_size:
        raise zipfile.BadZipFile(f"member {name}: its size does not match its header")
    array = np.memmap(path, dtype=dtype, mode="c", offset=offset, shape=shape, order="F" if fortran else "C")
    if zlib.crc32(array, crc) != info.CRC:
        raise zipfile.BadZipFile(f"member {name}: CRC-32 mismatch (the file is damaged)")
    return array
