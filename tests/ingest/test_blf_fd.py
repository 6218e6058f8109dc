"""BLF frame objects read whole: CAN_FD_MESSAGE_64 (type 101), CAN_FD_MESSAGE (type 100) and classic
CAN_MESSAGE / CAN_MESSAGE2 objects of every payload length, built byte by byte from the documented
layouts (Vector's binlog_objects.h ``VBLCANFDMessage64`` / ``VBLCANFDMessage`` / ``VBLCANMessage2``,
as implemented by Technica-Engineering/vector_blf ``CanFdMessage64.cpp``, ``CanFdMessage.cpp``,
``CanMessage2.cpp``), since python-can's BLFWriter writes FD frames as type 100 only. They are checked
against python-can's BLFReader where it reads them right and against the objects' own structure where
it does not (said at each place); payloads an object cannot hold whole are kept and counted."""

from __future__ import annotations

import struct
import time
import zlib
from collections import Counter
from pathlib import Path

import can
import numpy as np
import pytest
from can.util import len2dlc
from test_can_logs import REAL, assert_matches, needs_real, read

from ingest.can import blf
from ingest.readers.can_logs import ASC_READER, BLF_READER

FD_LENGTHS = (0, 8, 12, 16, 20, 24, 32, 48, 64)
START_S = 1_700_000_000  # measurement start written in the file header, Unix s

OBJECT_BASE = struct.Struct("<4sHHLL")  # signature, header size, header version, object size, type
HEADER_V1 = struct.Struct("<LHHQ")  # flags, client index, object version, timestamp (32-byte header)
HEADER_V2 = struct.Struct("<LBxHQQ")  # flags, time status, object version, timestamp, original (40 bytes)
FD64_FIXED = struct.Struct("<BBBBLLLLLLLHBBL")  # channel, dlc, validDataBytes, txCount, id, frameLength,
# flags, btrCfgArb, btrCfgData, timeOffsetBrsNs, timeOffsetCrcDelNs, bitCount, dir, extDataOffset, crc
FD_FIXED = struct.Struct("<HBBLLBBB5x")  # channel, flags, dlc, id, frameLength, arbBitCount, canFdFlags,
# validDataBytes, 5 reserved; then data, then 4 reserved
CAN_FIXED = struct.Struct("<HBBL")  # channel, flags, dlc, id; then data[8] (type 86: + frameLength u32,
# bitCount u8, 3 reserved)
EXT_FRAME_DATA = struct.pack("<LL", 0x11111111, 0x22222222)  # CanFdExtFrameData: btrExtArb, btrExtData

EDL, BRS, FD64_REMOTE = 0x1000, 0x2000, 0x0010
FD_EDL, FD_BRS, CAN_REMOTE = 0x1, 0x2, 0x80
EXTENDED = 0x80000000


def frame_object(kind: int, body: bytes, time_ns: int, version: int = 1) -> bytes:
    """One ``LOBJ`` object: a version-1 (32-byte) or version-2 (40-byte) header, time in 1 ns ticks."""
    header_size = 32 if version == 1 else 40
    rest = HEADER_V1.pack(2, 0, 0, time_ns) if version == 1 else HEADER_V2.pack(2, 0, 0, time_ns, 0)
    return OBJECT_BASE.pack(b"LOBJ", header_size, version, header_size + len(body), kind) + rest + body


def fd64_body(
    can_id: int,
    data: bytes,
    *,
    dlc: int | None = None,
    valid: int | None = None,
    flags: int = EDL | BRS,
    channel: int = 1,
    ext: bool = False,
    header_size: int = 32,
) -> bytes:
    """A CAN_FD_MESSAGE_64 body: the 40 fixed bytes, ``data`` as stored, then CanFdExtFrameData when
    ``ext`` (extDataOffset, counted from the object's start, pointing at it)."""
    dlc = int(len2dlc(len(data))) if dlc is None else dlc
    valid = len(data) if valid is None else valid
    ext_offset = header_size + FD64_FIXED.size + len(data) if ext else 0
    fixed = FD64_FIXED.pack(channel, dlc, valid, 0, can_id, 0, flags, 0, 0, 0, 0, 0, 0, ext_offset, 0)
    return fixed + data + (EXT_FRAME_DATA if ext else b"")


def fd_body(
    can_id: int, data: bytes, *, valid: int | None = None, compact: bool = False, channel: int = 1
) -> bytes:
    """A CAN_FD_MESSAGE body: Vector's fixed 64-byte data array, or (``compact``) only the
    validDataBytes as vector_blf writes it; ``data`` is what the object stores."""
    valid = len(data) if valid is None else valid
    fixed = FD_FIXED.pack(channel, 0, int(len2dlc(valid)), can_id, 0, 0, FD_EDL | FD_BRS, valid)
    return fixed + (data if compact else data.ljust(64, b"\0")) + bytes(4)


def blf_file(
    path: Path, objects: list[bytes], *, pad: bool, container_bytes: int = 300, start_s: int | None = START_S
) -> Path:
    """A BLF file of ``objects`` in zlib LOG_CONTAINERs of ``container_bytes`` uncompressed bytes (so
    objects straddle containers). ``pad``: each object followed by ``size % 4`` zero bytes, as
    python-can writes every object; without, as Vector's binlog writes types 100 and 101.
    ``start_s=None`` writes no start time (relative times)."""
    stream = b"".join(o + bytes(len(o) % 4 if pad else 0) for o in objects)
    containers = []
    for k in range(0, len(stream), container_bytes):
        chunk = stream[k : k + container_bytes]
        body = struct.pack("<H6xL4x", 2, len(chunk)) + zlib.compress(chunk)
        container = OBJECT_BASE.pack(b"LOBJ", 16, 1, 16 + len(body), 10) + body
        containers.append(container + bytes(len(container) % 4))
    if start_s is None:
        start = (0,) * 8
    else:
        t = time.gmtime(start_s)
        start = (t.tm_year, t.tm_mon, (t.tm_wday + 1) % 7, t.tm_mday, t.tm_hour, t.tm_min, t.tm_sec, 0)
    content = b"".join(containers)
    header = struct.pack(
        "<4sLBBBBBBBBQQLL8H8H",
        b"LOGG",
        144,
        *(0,) * 8,
        144 + len(content),
        len(stream),
        len(objects),
        0,
        *start,
        *start,
    )
    path.write_bytes(header.ljust(144, b"\0") + content)
    return path


def payload(length: int, seed: int) -> bytes:
    return bytes((seed * 31 + 7 * i) % 256 for i in range(length))


def fd64_variety() -> tuple[list[bytes], list[dict]]:
    """Type 101 objects of every FD length (with and without extended frame data, 32- and 40-byte
    headers), classic frames of every length 0..8 on an FD channel (odd object sizes) and a classic
    remote frame, with the ``can_raw`` row each must give."""
    objects, rows = [], []
    t = 0
    for k, length in enumerate(FD_LENGTHS * 2):
        version = 2 if k % 3 == 0 else 1
        data = payload(length, k)
        can_id = (0x18DA0000 + k) | EXTENDED if k % 2 else 0x100 + k
        body = fd64_body(
            can_id, data, ext=k % 2 == 1, header_size=32 if version == 1 else 40, channel=1 + k % 2
        )
        objects.append(frame_object(blf.CAN_FD_MESSAGE_64, body, t, version))
        rows.append(
            {
                "arbitration_id": can_id & 0x1FFFFFFF,
                "is_fd": True,
                "is_remote": False,
                "dlc": len2dlc(length),
                "data": data,
            }
        )
        t += 100_000
    for length in range(9):
        data = payload(length, 50 + length)
        objects.append(frame_object(blf.CAN_FD_MESSAGE_64, fd64_body(0x7E0, data, flags=0), t))
        rows.append(
            {"arbitration_id": 0x7E0, "is_fd": False, "is_remote": False, "dlc": length, "data": data}
        )
        t += 100_000
    remote = fd64_body(0x7DF, b"", dlc=3, flags=FD64_REMOTE)
    objects.append(frame_object(blf.CAN_FD_MESSAGE_64, remote, t))
    rows.append({"arbitration_id": 0x7DF, "is_fd": False, "is_remote": True, "dlc": 3, "data": b""})
    return objects, rows


def assert_rows(table, rows: list[dict]) -> None:
    got = table.select(list(rows[0])).to_pylist()
    assert len(got) == len(rows)
    for k, (row, want) in enumerate(zip(got, rows, strict=True)):
        assert row == want, k


@pytest.mark.parametrize("pad", [False, True], ids=["binlog-unpadded", "padded"])
def test_fd64_every_length_read_whole(tmp_path: Path, pad: bool) -> None:
    objects, rows = fd64_variety()
    path = blf_file(tmp_path / "fd64.blf", objects, pad=pad)
    table, ctx = read(BLF_READER, path)
    assert_rows(table, rows)
    assert sorted({len(d) for d in table.column("data").to_pylist()}) == sorted(
        set(FD_LENGTHS) | set(range(9))
    )
    assert ctx.notices == []
    # python-can is right on these objects (it finds the next object with or without padding, and
    # its extDataOffset reading agrees when the offset points right after the data).
    assert_matches(table, list(can.BLFReader(path)))


def test_unpadded_objects_link_without_walking() -> None:
    objects, _ = fd64_variety()
    sizes = np.array([len(o) for o in objects], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    assert (sizes % 4 != 0).sum() == 6  # the classic frames of 1-3 and 5-7 bytes
    assert np.array_equal(blf._successors(offsets, sizes)[:-1], offsets[1:])


def test_fd64_objects_at_every_batch_boundary(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    objects, rows = fd64_variety()
    spelled = [  # payloads that spell an object signature make the parser walk the object headers
        frame_object(blf.CAN_FD_MESSAGE_64, fd64_body(0x5, b"LOBJ\x01", flags=0), 0),
        frame_object(blf.CAN_FD_MESSAGE_64, fd64_body(0x6, b"LOBJ" * 3), 0),
    ]
    spelled_rows = [
        {"arbitration_id": 0x5, "is_fd": False, "is_remote": False, "dlc": 5, "data": b"LOBJ\x01"},
        {"arbitration_id": 0x6, "is_fd": True, "is_remote": False, "dlc": 9, "data": b"LOBJ" * 3},
    ]
    path = blf_file(
        tmp_path / "many.blf", objects * 20 + spelled + objects * 20, pad=False, container_bytes=97
    )
    whole, _ = read(BLF_READER, path)
    monkeypatch.setattr(blf, "_BATCH_BYTES", 211)  # an odd-sized object ends many a batch
    table, ctx = read(BLF_READER, path)
    assert table.equals(whole)
    assert_rows(table, rows * 20 + spelled_rows + rows * 20)
    assert ctx.notices == []


def test_fd64_cut_short_kept_and_counted(tmp_path: Path) -> None:
    full = payload(64, 9)
    cases = [
        # (object, data the object holds of the frame)
        (frame_object(101, fd64_body(0x10, payload(12, 1)), 0), payload(12, 1)),
        (frame_object(101, fd64_body(0x11, full[:48], dlc=15, valid=64), 10), full[:48]),
        (frame_object(101, fd64_body(0x12, full), 20), full),
        (frame_object(101, fd64_body(0x13, full[:48], dlc=15, valid=64), 30), full[:48]),
        # extended data right after 48 of 64 bytes, extDataOffset pointing at it: not payload
        (frame_object(101, fd64_body(0x14, full[:48], dlc=15, valid=64, ext=True), 40), full[:48]),
        # validDataBytes 48 under a DLC of 64 bytes
        (frame_object(101, fd64_body(0x15, full[:48], dlc=15), 50), full[:48]),
        # a type 100 object that ends after 30 of its 64 data bytes
        (frame_object(100, fd_body(0x16, full[:30], valid=64, compact=True)[:-4], 60), full[:30]),
        (frame_object(101, fd64_body(0x17, b""), 70), b""),
    ]
    too_short = frame_object(101, fd64_body(0x18, b"")[:30], 65)  # not even the fixed fields
    objects = [o for o, _ in cases]
    objects.insert(7, too_short)
    path = blf_file(tmp_path / "cut.blf", objects, pad=False)
    table, ctx = read(BLF_READER, path)
    assert table.column("arbitration_id").to_pylist() == [0x10, 0x11, 0x12, 0x13, 0x14, 0x15, 0x16, 0x17]
    assert table.column("data").to_pylist() == [d for _, d in cases]
    assert table.column("dlc").to_pylist() == [9, 15, 15, 15, 15, 15, 15, 0]
    notes = [n.message for n in ctx.notices]
    cut = [m for m in notes if "cut short" in m]
    assert len(cut) == 1
    assert cut[0].startswith("5 CAN frames of 8 have payloads cut short (kept the bytes present): ")
    assert "3 x CAN_FD_MESSAGE_64 (type 101) objects end after 48 of their 64 payload bytes" in cut[0]
    assert "1 x CAN_FD_MESSAGE (type 100) objects end after 30 of their 64 payload bytes" in cut[0]
    assert (
        "1 x CAN_FD_MESSAGE_64 (type 101) with a valid-length field of 48 below their 64-byte DLC" in cut[0]
    )
    assert any("skipped 1 CAN objects too short" in m and "type 101 x1" in m for m in notes)
    # python-can pads the short frames with zeros to 64 bytes (its fix for python-can issue 1905, a
    # TSMaster file: the zeros are not in the file) and reads the type 100 object's 64-byte data
    # field past the object's end, into the next object: the objects' own sizes are the reference.
    messages = list(can.BLFReader(path))
    assert bytes(messages[1].data) == full[:48] + bytes(16)
    assert bytes(messages[6].data) != full[:30]


def test_fd100_every_length_against_python_can(tmp_path: Path) -> None:
    path = tmp_path / "fd100.blf"
    with can.BLFWriter(path, max_container_size=1000) as w:
        for k, length in enumerate(FD_LENGTHS * 3):
            w.on_message_received(
                can.Message(
                    timestamp=START_S + k * 1e-3,
                    arbitration_id=0x200 + k,
                    is_extended_id=False,
                    is_fd=True,
                    bitrate_switch=k % 2 == 0,
                    data=payload(length, k),
                    channel=k % 2,
                )
            )
    table, ctx = read(BLF_READER, path)
    assert table.column("data").to_pylist() == [payload(n, k) for k, n in enumerate(FD_LENGTHS * 3)]
    assert table.column("is_fd").to_pylist() == [True] * 27
    assert ctx.notices == []
    assert_matches(table, list(can.BLFReader(path)))


def test_fd100_compact_objects_read_whole(tmp_path: Path) -> None:
    """vector_blf writes a CAN_FD_MESSAGE with only its validDataBytes (and no padding): python-can
    reads a fixed 64-byte field there and runs into the next object, so the reference is the layout."""
    objects, rows = [], []
    for k, length in enumerate(FD_LENGTHS):
        data = payload(length, k)
        objects.append(frame_object(blf.CAN_FD_MESSAGE, fd_body(0x300 + k, data, compact=True), k * 1000))
        rows.append({"arbitration_id": 0x300 + k, "is_fd": True, "dlc": len2dlc(length), "data": data})
    remote = FD_FIXED.pack(1, CAN_REMOTE, 2, 0x3FF, 0, 0, 0, 0) + bytes(4)  # classic remote on an FD channel
    objects.append(frame_object(blf.CAN_FD_MESSAGE, remote, 10_000))
    rows.append({"arbitration_id": 0x3FF, "is_fd": False, "dlc": 2, "data": b""})
    path = blf_file(tmp_path / "compact.blf", objects, pad=False, container_bytes=150)
    table, ctx = read(BLF_READER, path)
    assert_rows(table, rows)
    assert table.column("is_remote").to_pylist() == [False] * 9 + [True]
    assert ctx.notices == []


def test_classic_objects_every_length_against_python_can(tmp_path: Path) -> None:
    objects = []
    for k, dlc in enumerate([*range(9), 12, 15]):
        body = CAN_FIXED.pack(1, 0, dlc, 0x400 + k) + payload(8, k)
        kind = blf.CAN_MESSAGE if k % 2 else blf.CAN_MESSAGE2
        objects.append(frame_object(kind, body + (bytes(8) if kind == blf.CAN_MESSAGE2 else b""), k * 1000))
    path = blf_file(tmp_path / "classic.blf", objects, pad=True, container_bytes=128)
    table, ctx = read(BLF_READER, path)
    assert table.column("data").to_pylist() == [
        payload(8, k)[: min(d, 8)] for k, d in enumerate([*range(9), 12, 15])
    ]
    assert ctx.notices == []
    assert_matches(table, list(can.BLFReader(path)))  # python-can is right: classic DLC 9-15 = 8 bytes
    short = frame_object(blf.CAN_MESSAGE, CAN_FIXED.pack(1, 0, 8, 0x4FF) + payload(4, 0), 99_000)
    path = blf_file(tmp_path / "short.blf", [*objects, short], pad=True)
    table, ctx = read(BLF_READER, path)
    assert table.num_rows == len(objects)
    assert [n.message for n in ctx.notices] == [
        "skipped 1 CAN objects too short for their type or with an unknown header version (type 1 x1)"
    ]


@needs_real
def test_real_fd64_blf_against_its_own_bytes() -> None:
    """vector_blf's test_CanFdMessage64.blf (written by Vector's binlog, stored uncompressed): each
    type 101 object's payload is validDataBytes bytes after its 40 fixed bytes, equal to can_raw."""
    path = REAL / "blf/vector_blf/events_from_binlog/test_CanFdMessage64.blf"
    raw = path.read_bytes()
    expected = []
    pos = raw.find(b"LOBJ", 144 + 16)
    while pos >= 0:
        _, header_size, _, size, kind = OBJECT_BASE.unpack_from(raw, pos)
        if kind == blf.CAN_FD_MESSAGE_64:
            body = raw[pos + header_size : pos + size]
            channel, dlc, valid, *_ = FD64_FIXED.unpack_from(body)
            expected.append({"bus": channel, "dlc": dlc, "data": body[40 : 40 + valid]})
        pos = raw.find(b"LOBJ", pos + 16)
    table, _ = read(BLF_READER, path)
    assert expected and table.select(["bus", "dlc", "data"]).to_pylist() == expected
    assert [r["data"] for r in expected] == [bytes(range(64))] * 2  # vector_blf: data[i] == i
    assert table.column("is_fd").to_pylist() == [True, True]


@needs_real
def test_asc_fd64_frames_encoded_as_type_101_read_back_equal(tmp_path: Path) -> None:
    """python-can's test_CanFdMessage64.asc is not an export of the BLF above (other frames), so its
    frames are written here as CAN_FD_MESSAGE_64 objects; the BLF reader must give the ASC reader's rows."""
    asc, _ = read(ASC_READER, REAL / "asc/python-can/test_CanFdMessage64.asc")
    rows = asc.to_pylist()
    assert [len(r["data"]) for r in rows] == [64, 64]
    objects = []
    for row in rows:
        can_id = row["arbitration_id"] | (EXTENDED if row["is_extended"] else 0)
        body = fd64_body(can_id, row["data"], dlc=row["dlc"], channel=row["bus"], ext=True)
        objects.append(frame_object(blf.CAN_FD_MESSAGE_64, body, row["time_ns"] - rows[0]["time_ns"]))
    table, ctx = read(BLF_READER, blf_file(tmp_path / "from_asc.blf", objects, pad=False, start_s=None))
    assert table.drop_columns(["time_ns"]).to_pylist() == asc.drop_columns(["time_ns"]).to_pylist()
    times = table.column("time_ns").to_numpy()
    assert list(times - times[0]) == [r["time_ns"] - rows[0]["time_ns"] for r in rows]
    assert ctx.notices == []


def test_cut_notice_names_the_largest_groups() -> None:
    cut = Counter({(101, 48, 64, True): 7, (101, 48, 64, False): 3})
    cut.update({(100, kept, 64, True): 1 for kept in range(20, 24)})
    message = blf._describe_cut(cut, 1_204)
    assert message.startswith("14 CAN frames of 1,204 have payloads cut short (kept the bytes present): ")
    assert "7 x CAN_FD_MESSAGE_64 (type 101) objects end after 48 of their 64 payload bytes; " in message
    assert (
        "3 x CAN_FD_MESSAGE_64 (type 101) with a valid-length field of 48 below their 64-byte DLC" in message
    )
    assert message.endswith("; 2 more in 2 other groups")
