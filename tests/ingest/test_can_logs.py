"""CAN log readers: frame-for-frame against python-can on real and written files, cross-format
agreement of the same recordings, chunking, DBC decoding, and damaged input."""

from __future__ import annotations

import zlib
from pathlib import Path

import can
import cantools
import numpy as np
import pyarrow as pa
import pytest
from can.util import dlc2len

from datasets.writers.can_bus import VEHICLE_DBC
from ingest.errors import CorruptRecord, IngestError, TruncatedFile
from ingest.model import CAN_RAW_SCHEMA, ReadContext
from ingest.readers.can_logs import (
    ASC_READER,
    BLF_READER,
    CAN_CSV_READER,
    CANDUMP_READER,
    READERS,
    TRC_READER,
)

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real"
needs_real = pytest.mark.skipif(not REAL.is_dir(), reason=f"real log folder {REAL} is absent")


def read(reader, path: Path, **ctx_args) -> tuple[pa.Table, ReadContext]:
    """All ``can_raw`` chunks of a file concatenated, and the context (for its notices)."""
    ctx = ReadContext(**ctx_args)
    chunks = [c for c in reader.read(path, ctx) if c.stream == "can_raw"]
    table = pa.concat_tables([c.table for c in chunks]) if chunks else CAN_RAW_SCHEMA.empty_table()
    return table, ctx


def reference_time_ns(messages: list[can.Message]) -> np.ndarray:
    return np.array([round(m.timestamp * 1e9) for m in messages], dtype=np.int64)


def assert_matches(
    table: pa.Table, messages: list[can.Message], bus_offset: int = 1, fd_dlc_code: bool = True
):
    """Frame-for-frame equality with python-can messages (times within 1 µs)."""
    rows = table.to_pylist()
    assert len(rows) == len(messages)
    for row, msg in zip(rows, messages, strict=True):
        assert row["arbitration_id"] == msg.arbitration_id
        assert row["is_remote"] == msg.is_remote_frame
        assert row["is_error"] == msg.is_error_frame
        if not msg.is_error_frame:  # python-can's Message defaults is_extended_id=True for error frames
            assert row["is_extended"] == msg.is_extended_id
        assert row["data"] == bytes(msg.data)
        if bus_offset is not None:
            assert row["bus"] == msg.channel + bus_offset
        if msg.is_fd and fd_dlc_code:  # python-can keeps the FD payload length, we keep the DLC code
            assert dlc2len(row["dlc"]) == msg.dlc
        else:
            assert row["dlc"] == msg.dlc
    times = table.column("time_ns").to_numpy()
    ref = reference_time_ns(messages)
    if table.schema.metadata[b"time_reference"] == b"relative":
        ref = ref - ref.min()
    assert np.abs(times - ref).max(initial=0) <= 1000


def test_schema_and_metadata(tmp_path: Path) -> None:
    path = tmp_path / "one.blf"
    with can.BLFWriter(path) as w:
        w.on_message_received(can.Message(timestamp=1.7e9, arbitration_id=5, data=b"\x01", channel=0))
    table, _ = read(BLF_READER, path)
    assert table.schema.names == CAN_RAW_SCHEMA.names
    assert table.schema.types == CAN_RAW_SCHEMA.types
    assert table.schema.metadata[b"time_reference"] == b"unix"
    for f in table.schema:
        assert f.metadata[b"source_channel"] == f.name.encode()
        assert b"unit" in f.metadata
    assert table.schema.field("time_ns").metadata[b"unit"] == b"ns"


# --- BLF ---------------------------------------------------------------------------------------


@needs_real
@pytest.mark.parametrize("path", sorted((REAL / "blf").rglob("*.blf")), ids=lambda p: p.name)
def test_real_blf_against_python_can(path: Path) -> None:
    assert BLF_READER.can_read(path)
    table, ctx = read(BLF_READER, path)
    messages = list(can.BLFReader(path))
    if path.name == "test_CanErrorFrame.blf":
        # One CAN_ERROR (type 2) object, which python-can skips; the converter's ASC source holds the
        # same frame: "2.501000 1 ErrorFrame".
        assert messages == []
        rows = table.to_pylist()
        assert len(rows) == 1 and rows[0]["is_error"] and rows[0]["bus"] == 1 and rows[0]["data"] == b""
        return
    if path.name == "issue_1905.blf":
        # 22 CAN_FD_MESSAGE_64 objects of 120 bytes: 32 header + 40 fixed + 48 data bytes, but
        # validDataBytes = 64; python-can pads with zeros, we keep the 48 bytes in the file.
        assert all(len(d) == 48 for d in table.column("data").to_pylist())
        assert all(bytes(m.data)[48:] == bytes(16) for m in messages)
        assert any(
            "22 CAN frames of 22 have payloads cut short" in n.message
            and "end after 48 of their 64 payload bytes" in n.message
            for n in ctx.notices
        )
        for m in messages:
            m.data = m.data[:48]
    if path.name == "test_CanFdMessage64.blf":
        # Flags 0x77777777 set both "remote (only CAN)" and EDL: an FD frame, which has no remote form.
        # python-can calls it remote and drops the 64 data bytes (and would keep 8 of them and pad
        # zeros because of extDataOffset 0x50); vector_blf's test of this file expects data[i] == i.
        assert table.column("data").to_pylist() == [bytes(range(64))] * 2
        assert table.column("is_remote").to_pylist() == [False, False]
        assert all(m.is_remote_frame and not m.data for m in messages)
        for m in messages:
            m.is_remote_frame, m.data = False, bytearray(range(64))
    assert_matches(table, messages)


@needs_real
def test_real_blf_converter_matches_its_asc_source() -> None:
    blf, _ = read(BLF_READER, REAL / "blf/vector_blf/events_from_converter/test_CanMessage.blf")
    asc, _ = read(ASC_READER, REAL / "asc/vector_blf/events_from_converter_sources/test_CanMessage.asc")
    assert blf.to_pylist() == asc.to_pylist()
    assert blf.num_rows == 2  # python-can's ASCReader returns 1: it takes the first frame line for header


def _variety(start: float = 1_700_000_000.0) -> list[can.Message]:
    """Classic, extended, remote, error, FD (several lengths, BRS) frames on three channels."""
    msgs = []
    for k in range(300):
        kind = k % 6
        t = start + k * 0.0013
        ch = k % 3
        if kind == 0:
            msgs.append(
                can.Message(
                    timestamp=t,
                    arbitration_id=0x123,
                    is_extended_id=False,
                    data=bytes([k % 256] * (k % 9)),
                    channel=ch,
                )
            )
        elif kind == 1:
            msgs.append(
                can.Message(
                    timestamp=t, arbitration_id=0x18FEF121, is_extended_id=True, data=b"\x01\x02", channel=ch
                )
            )
        elif kind == 2:
            msgs.append(
                can.Message(
                    timestamp=t,
                    arbitration_id=0x7DF,
                    is_extended_id=False,
                    is_remote_frame=True,
                    dlc=3,
                    channel=ch,
                )
            )
        elif kind == 3:
            msgs.append(can.Message(timestamp=t, is_error_frame=True, channel=ch))
        else:
            size = (12, 20, 48, 64)[k % 4]
            msgs.append(
                can.Message(
                    timestamp=t,
                    arbitration_id=0x1ABCDE0 + k,
                    is_extended_id=kind == 5,
                    is_fd=True,
                    bitrate_switch=True,
                    data=bytes(range(size)),
                    channel=ch,
                )
            )
    return msgs


@pytest.mark.parametrize("compression", [-1, 0])
def test_written_blf_against_python_can(tmp_path: Path, compression: int) -> None:
    path = tmp_path / "variety.blf"
    with can.BLFWriter(path, compression_level=compression, max_container_size=4096) as w:
        for m in _variety():
            w.on_message_received(m)
    table, ctx = read(BLF_READER, path)
    messages = list(can.BLFReader(path))
    assert len(messages) == 300
    assert sum(m.is_error_frame for m in messages) == 50
    assert_matches(table, messages)
    assert table.column("is_fd").to_numpy().sum() == 100
    assert set(table.column("bus").to_pylist()) == {1, 2, 3}
    assert ctx.notices == []


def test_blf_many_frames_cross_containers_and_chunks(tmp_path: Path) -> None:
    path = tmp_path / "many.blf"
    rng = np.random.default_rng(1)
    payloads = rng.integers(0, 256, size=(20_000, 8), dtype=np.uint8)
    payloads[::97, :4] = np.frombuffer(b"LOBJ", dtype=np.uint8)  # signatures inside payloads
    with can.BLFWriter(path) as w:
        for k in range(20_000):
            w.on_message_received(
                can.Message(
                    timestamp=1.7e9 + k * 1e-4, arbitration_id=k % 2048, data=payloads[k].tobytes(), channel=0
                )
            )
    ctx = ReadContext(chunk_rows=7_000)
    chunks = [c for c in BLF_READER.read(path, ctx)]
    assert [c.table.num_rows for c in chunks] == [7_000, 7_000, 6_000]
    assert len({c.table.schema for c in chunks}) == 1
    table = pa.concat_tables([c.table for c in chunks])
    assert_matches(table, list(can.BLFReader(path)))


def _blf_bytes(tmp_path: Path, compression: int = -1) -> bytes:
    path = tmp_path / "src.blf"
    with can.BLFWriter(path, compression_level=compression, max_container_size=2048) as w:
        for m in _variety():
            w.on_message_received(m)
    return path.read_bytes()


@pytest.mark.parametrize("compression", [-1, 0])
def test_truncated_blf_recovers_prefix_or_raises(tmp_path: Path, compression: int) -> None:
    data = _blf_bytes(tmp_path, compression)
    full, _ = read(BLF_READER, tmp_path / "src.blf")
    for cut in (10, 143, 150, 200, len(data) // 3, len(data) // 2, len(data) - 5):
        path = tmp_path / f"cut{cut}.blf"
        path.write_bytes(data[:cut])
        try:
            table, ctx = read(BLF_READER, path)
        except TruncatedFile as exc:
            assert exc.path == path and exc.reader == "blf"
            continue
        assert 0 < table.num_rows <= full.num_rows, cut
        assert table.to_pylist() == full.slice(0, table.num_rows).to_pylist()
        assert any("rest of the file is lost" in n.message for n in ctx.notices)


def test_blf_broken_zlib_and_flipped_bytes(tmp_path: Path) -> None:
    data = bytearray(_blf_bytes(tmp_path))
    containers = [i for i in range(144, len(data) - 4) if data[i : i + 4] == b"LOBJ"]
    second = containers[1]
    broken = bytearray(data)
    broken[second + 40 : second + 60] = b"\xff" * 20  # inside the second container's zlib stream
    path = tmp_path / "zlib.blf"
    path.write_bytes(bytes(broken))
    table, ctx = read(BLF_READER, path)
    assert table.num_rows > 0
    assert any("zlib" in n.message for n in ctx.notices)
    first = bytearray(data)
    first[containers[0] + 40 : containers[0] + 60] = b"\xff" * 20
    path.write_bytes(bytes(first))
    with pytest.raises(CorruptRecord, match="zlib"):
        read(BLF_READER, path)
    rng = np.random.default_rng(3)
    for trial in range(20):
        flipped = bytearray(data)
        for pos in rng.integers(0, len(data), size=4):
            flipped[pos] ^= 0xFF
        path = tmp_path / f"flip{trial}.blf"
        path.write_bytes(bytes(flipped))
        try:
            read(BLF_READER, path)
        except IngestError as exc:
            assert exc.path == path


def test_blf_uncompressed_object_stream_damage(tmp_path: Path) -> None:
    data = bytearray(_blf_bytes(tmp_path, compression=0))
    inner = [i for i in range(144, len(data) - 4) if data[i : i + 4] == b"LOBJ"]
    objects = inner[1:]  # inner[0] is the first container
    data[objects[40] : objects[40] + 4] = b"XXXX"
    path = tmp_path / "obj.blf"
    path.write_bytes(bytes(data))
    table, ctx = read(BLF_READER, path)
    assert table.num_rows == 39
    assert any("broken" in n.message for n in ctx.notices)


# --- ASC ---------------------------------------------------------------------------------------


@needs_real
@pytest.mark.parametrize("path", sorted((REAL / "asc").rglob("*.asc")), ids=lambda p: p.name)
def test_real_asc_against_python_can(path: Path) -> None:
    assert ASC_READER.can_read(path)
    table, ctx = read(ASC_READER, path)
    assert ctx.notices == []
    messages = list(can.ASCReader(path, relative_timestamp=True))
    frame_lines = [
        ln
        for ln in path.read_text(encoding="latin-1").splitlines()
        if ln.strip()[:1].isdigit()
        and (" Rx " in ln or " Tx " in ln or "ErrorFrame" in ln)
        and "J1939TP" not in ln
    ]
    assert table.num_rows == len(frame_lines)
    rows = table.to_pylist()
    if path.parent.name in ("css-mdf4-converters", "events_from_converter_sources"):
        # No "internal events logged" line: python-can's header scan swallows the first frame line.
        assert len(messages) == len(frame_lines) - 1
        rows = rows[1:]
    if path.name == "multiple_CAN.asc":
        # CAN FD frames written as classic lines ("d 9" + 12 bytes ... "d 15" + 64 bytes, DLCs
        # 10..15 in decimal): python-can keeps 8 bytes, we keep every byte on the line.
        for row, line in zip(table.to_pylist(), frame_lines, strict=True):
            words = line.split()
            assert row["dlc"] == int(words[5])
            assert row["data"] == bytes.fromhex("".join(words[6:]))
            assert row["is_fd"] == (row["dlc"] > 8)
        return
    for row, msg in zip(rows, messages, strict=True):
        assert row["arbitration_id"] == msg.arbitration_id
        assert row["is_error"] == msg.is_error_frame
        assert row["is_remote"] == msg.is_remote_frame
        assert row["bus"] == msg.channel + 1
        if not msg.is_error_frame:
            assert row["is_extended"] == msg.is_extended_id
            assert row["data"] == bytes(msg.data)
        if msg.is_fd and not msg.is_error_frame and not msg.is_remote_frame:
            assert dlc2len(row["dlc"]) == msg.dlc
        elif not msg.is_fd and path.name != "issue_1299.asc":
            assert row["dlc"] == msg.dlc
    if path.name == "issue_1299.asc":
        # "d D" = DLC 13 on a classic frame, 8 bytes: python-can turns it into 32, we keep 13.
        assert [r["dlc"] for r in rows] == [8, 8, 13, 8]
    if path.name == "test_CanFdRemoteMessage.asc":
        # flags 0x200050: remote (bit 4) without EDL (bit 12), a classic remote frame on a CAN FD channel
        assert rows[0]["is_remote"] and not rows[0]["is_fd"] and rows[0]["dlc"] == 5


@needs_real
def test_real_asc_absolute_time() -> None:
    table, _ = read(ASC_READER, REAL / "asc/python-can/logfile.asc")
    messages = list(can.ASCReader(REAL / "asc/python-can/logfile.asc", relative_timestamp=False))
    # logfile.asc's date line equals its trigger block date, so python-can's absolute times apply
    assert np.abs(table.column("time_ns").to_numpy() - reference_time_ns(messages)).max() <= 1000
    assert table.schema.metadata[b"time_reference"] == b"unix"


def test_written_asc_against_python_can(tmp_path: Path) -> None:
    path = tmp_path / "variety.asc"
    messages = _variety()
    with can.ASCWriter(path) as w:
        for m in messages:
            w.on_message_received(m)
    table, ctx = read(ASC_READER, path)
    assert ctx.notices == []
    ref = list(can.ASCReader(path, relative_timestamp=False))
    assert len(ref) == 300
    assert_matches(table, ref, bus_offset=1)


def test_asc_fast_and_token_paths_agree(tmp_path: Path) -> None:
    """Lines in CANoe's fixed layout and the same frames with other spacing give the same table."""
    fixed = tmp_path / "fixed.asc"
    loose = tmp_path / "loose.asc"
    with can.ASCWriter(fixed) as w:
        for k in range(500):
            w.on_message_received(
                can.Message(
                    timestamp=1.7e9 + k * 0.37,
                    arbitration_id=(k * 37) % 0x800,
                    is_extended_id=k % 2 == 0,
                    data=bytes([k % 256] * (k % 9)),
                    channel=k % 12,
                )
            )
    text = fixed.read_text(encoding="latin-1").splitlines()
    loose.write_text("\n".join(" ".join(ln.split()) if ln[:1] == " " else ln for ln in text) + "\n")
    a, _ = read(ASC_READER, fixed)
    b, _ = read(ASC_READER, loose)
    assert a.num_rows == 500
    assert a.to_pylist() == b.to_pylist()
    assert_matches(a, list(can.ASCReader(fixed, relative_timestamp=False)))


def test_asc_relative_timestamps_and_decimal_base(tmp_path: Path) -> None:
    path = tmp_path / "rel.asc"
    path.write_text(
        "date Mon Jan 08 10:00:00.000 2024\nbase dec  timestamps relative\ninternal events logged\n"
        "   0.500000 1  291             Rx   d 2 10 255\n"
        "   0.250000 1  Statistic: D 0 R 0 XD 0 XR 0 E 0 O 0 B 0.00%\n"
        "   0.250000 2  1000x           Tx   d 1 7\n"
    )
    table, _ = read(ASC_READER, path)
    rows = table.to_pylist()
    assert [r["arbitration_id"] for r in rows] == [291, 1000]
    assert rows[0]["data"] == bytes([10, 255]) and rows[1]["is_extended"]
    times = table.column("time_ns").to_numpy()
    assert times[1] - times[0] == 500_000_000  # 0.25 s statistic line + 0.25 s


def test_asc_garbled_lines_listed(tmp_path: Path) -> None:
    path = tmp_path / "garbled.asc"
    path.write_text(
        "date Mon Jan 08 10:00:00.000 2024\nbase hex  timestamps absolute\ninternal events logged\n"
        "   0.100000 1  123             Rx   d 2 01 02\n"
        "   0.2000#0 1  123             Rx   d 2 01 02\n"
        "   0.300000 1  12G             Rx   d 2 01 02\n"
        "   0.400000 1  123             Rx   d 4 01 02\n"
        "   0.500000 1  124             Rx   d 1 FF\n"
        "   0.600000 1  125             Rx   d 8 01 02 03"
    )
    table, ctx = read(ASC_READER, path)
    assert table.column("arbitration_id").to_pylist() == [0x123, 0x124]
    (notice,) = ctx.notices
    assert "5, 6, 7, 9" in notice.message and "cut short" in notice.message
    path.write_text("base hex\n\x00\x01 garbage\n%%%%\n")
    with pytest.raises(CorruptRecord, match="no line parses"):
        read(ASC_READER, path)


def test_truncated_asc_keeps_whole_lines(tmp_path: Path) -> None:
    path = tmp_path / "src.asc"
    with can.ASCWriter(path) as w:
        for m in _variety():
            w.on_message_received(m)
    data = path.read_bytes()
    full, _ = read(ASC_READER, path)
    for cut in (len(data) // 4, len(data) // 2 + 7, len(data) - 30):
        cut_path = tmp_path / f"cut{cut}.asc"
        cut_path.write_bytes(data[:cut])
        table, _ = read(ASC_READER, cut_path)
        assert 0 < table.num_rows <= full.num_rows
        assert table.to_pylist() == full.slice(0, table.num_rows).to_pylist()


# --- TRC, candump, CSV -------------------------------------------------------------------------


@needs_real
@pytest.mark.parametrize(
    "path", sorted((REAL / "trc").rglob("*.trc")), ids=lambda p: f"{p.parent.name}-{p.name}"
)
def test_real_trc_against_python_can(path: Path) -> None:
    assert TRC_READER.can_read(path)
    table, ctx = read(TRC_READER, path)
    assert ctx.notices == []
    assert_matches(table, list(can.TRCReader(path)), bus_offset=0, fd_dlc_code=False)


def test_written_trc_against_python_can(tmp_path: Path) -> None:
    path = tmp_path / "w.trc"
    with can.TRCWriter(path) as w:
        for k in range(200):
            w.on_message_received(
                can.Message(
                    timestamp=1.7e9 + k * 0.01,
                    arbitration_id=0x100 + k,
                    is_extended_id=k % 2 == 0,
                    data=bytes([k % 256] * (k % 9)),
                    channel=1,
                )
            )
    table, _ = read(TRC_READER, path)
    assert_matches(table, list(can.TRCReader(path)), bus_offset=0)


@needs_real
@pytest.mark.parametrize(
    "path", sorted((REAL / "candump").rglob("*.log")), ids=lambda p: f"{p.parent.name}-{p.name}"
)
def test_real_candump_against_python_can(path: Path) -> None:
    assert CANDUMP_READER.can_read(path)
    table, ctx = read(CANDUMP_READER, path)
    assert ctx.notices == []
    messages = list(can.CanutilsLogReader(path))
    assert_matches(table, messages, bus_offset=None)
    names = [ln.split()[1] for ln in path.read_text().splitlines() if ln.strip()]
    assert table.column("bus").to_pylist() == [int(n.removeprefix("can")) for n in names]


def test_written_candump_against_python_can(tmp_path: Path) -> None:
    path = tmp_path / "w.log"
    with can.CanutilsLogWriter(path) as w:
        for m in _variety():
            m.channel = f"vcan{m.channel}"
            w.on_message_received(m)
    table, _ = read(CANDUMP_READER, path)
    messages = list(can.CanutilsLogReader(path))
    errors = table.column("is_error").to_numpy(zero_copy_only=False)
    # candump writes an error frame as id 20000080 (error flag + bus-error class): we keep the class
    # bits as its id, python-can drops them
    assert set(table.filter(pa.array(errors)).column("arbitration_id").to_pylist()) == {0x80}
    assert_matches(
        table.filter(pa.array(~errors)), [m for m in messages if not m.is_error_frame], bus_offset=None
    )
    assert errors.sum() == sum(m.is_error_frame for m in messages) == 50
    buses = table.filter(pa.array(~errors)).column("bus").to_pylist()
    assert buses == [int(m.channel.removeprefix("vcan")) for m in messages if not m.is_error_frame]


@pytest.mark.parametrize("last", ["123#R", "123#12", "18FEF100#0102"])
def test_candump_long_fd_frame_then_short_last_line(tmp_path: Path, last: str) -> None:
    """A 64-byte FD frame's token is longer than the block's padding: a short token after it, at the
    end of the block, was read past the end of the buffer (IndexError: the file failed)."""
    path = tmp_path / "fd.log"
    path.write_text(f"(1700000000.000100) can1 123##1{'AB' * 64}\n(1700000000.000200) can0 {last}\n")
    table, _ = read(CANDUMP_READER, path)
    assert_matches(table, list(can.CanutilsLogReader(path)), bus_offset=None)
    assert table.column("bus").to_pylist() == [1, 0]


@needs_real
def test_real_csv_css_matches_its_candump_asc_and_trc_twins() -> None:
    """The CSS converter wrote one recording as CSV, candump, ASC and TRC: same frames in each."""
    base = REAL / "csv/css-mdf4-converters/multiple_CAN.csv"
    assert CAN_CSV_READER.can_read(base)
    csv, _ = read(CAN_CSV_READER, base)
    dump, _ = read(CANDUMP_READER, REAL / "candump/css-mdf4-converters/multiple_CAN.log")
    asc, _ = read(ASC_READER, REAL / "asc/css-mdf4-converters/multiple_CAN.asc")
    trc, _ = read(TRC_READER, REAL / "trc/css-mdf4-converters/multiple_CAN.trc")
    assert csv.num_rows == dump.num_rows == asc.num_rows == trc.num_rows == 164
    for other in (dump, asc, trc):
        for col in ("arbitration_id", "is_extended", "dlc", "data"):
            assert csv.column(col).to_pylist() == other.column(col).to_pylist(), col
    assert (
        csv.column("is_fd").to_pylist() == dump.column("is_fd").to_pylist() == trc.column("is_fd").to_pylist()
    )
    # the ASC writes the CAN FD frames as classic lines: only those with more than 8 bytes are
    # recognisably FD there
    assert asc.column("is_fd").to_pylist() == [len(d) > 8 for d in csv.column("data").to_pylist()]
    assert sum(csv.column("is_fd").to_pylist()) > sum(asc.column("is_fd").to_pylist())
    assert csv.column("bus").to_pylist() == [b + 1 for b in dump.column("bus").to_pylist()]
    assert csv.column("bus").to_pylist() == asc.column("bus").to_pylist() == trc.column("bus").to_pylist()
    assert csv.column("time_ns").to_pylist() == dump.column("time_ns").to_pylist()


@needs_real
def test_real_csv_peak_matches_its_trc() -> None:
    csv, _ = read(CAN_CSV_READER, REAL / "csv/eldominio/kona/turnonlog.csv")
    trc, _ = read(TRC_READER, REAL / "trc/eldominio/kona/turnonlog.trc")
    assert csv.num_rows == trc.num_rows == 22498
    assert csv.select(["bus", "arbitration_id", "dlc", "data"]).equals(
        trc.select(["bus", "arbitration_id", "dlc", "data"])
    )
    # the CSV's $STARTTIME equals the TRC's; times in the CSV have 0.1 ms digits, as the TRC's
    assert np.array_equal(csv.column("time_ns").to_numpy(), trc.column("time_ns").to_numpy())


@needs_real
def test_real_csv_savvycan_against_its_text() -> None:
    path = REAL / "csv/eldominio/subaru08/sidrive514.csv"
    assert CAN_CSV_READER.can_read(path)
    table, ctx = read(CAN_CSV_READER, path)
    assert ctx.notices == []
    lines = path.read_text().splitlines()[1:]
    assert table.num_rows == len(lines)
    for row, line in zip(table.to_pylist(), lines, strict=True):
        f = line.split(",")
        assert row["arbitration_id"] == int(f[1], 16) and row["is_extended"] == (f[2] == "true")
        assert row["bus"] == int(f[4]) and row["dlc"] == int(f[5])
        assert row["data"] == bytes.fromhex("".join(f[6 : 6 + int(f[5])]))
    assert table.schema.metadata[b"time_reference"] == b"relative"
    t = table.column("time_ns").to_numpy()
    assert t[0] == 0 and t[1] == (27700 - 7700) * 1000


def test_written_python_can_csv(tmp_path: Path) -> None:
    path = tmp_path / "w.csv"
    with can.CSVWriter(path) as w:
        for k in range(100):
            w.on_message_received(
                can.Message(
                    timestamp=1.7e9 + k * 0.125,
                    arbitration_id=0x10 + k,
                    is_extended_id=k % 3 == 0,
                    data=bytes(range(k % 9)),
                )
            )
    assert CAN_CSV_READER.can_read(path)
    table, _ = read(CAN_CSV_READER, path)
    assert_matches(table, list(can.CSVReader(path)), bus_offset=None)


def test_can_csv_rejects_daq_csv(tmp_path: Path) -> None:
    daq = tmp_path / "daq.csv"
    daq.write_text("time_s,FR_Acc_Z,FR_Acc_X\n0.0,0.1,0.2\n0.001,0.11,0.19\n")
    assert not CAN_CSV_READER.can_read(daq)
    assert not any(r.can_read(daq) for r in READERS)


@needs_real
def test_can_read_picks_exactly_one_reader() -> None:
    folders = {
        "blf": BLF_READER,
        "asc": ASC_READER,
        "trc": TRC_READER,
        "candump": CANDUMP_READER,
        "csv": CAN_CSV_READER,
    }
    for folder, reader in folders.items():
        for path in (REAL / folder).rglob("*.*"):
            assert [r.name for r in READERS if r.can_read(path)] == [reader.name], path


def test_truncated_and_garbled_text_logs(tmp_path: Path) -> None:
    dump = tmp_path / "d.log"
    dump.write_text("(1.000000) can0 123#1122\n(1.100000) can0 12#ZZ\n(1.200000) can1 456##3AABB\n(1.3000")
    table, ctx = read(CANDUMP_READER, dump)
    assert table.column("arbitration_id").to_pylist() == [0x123, 0x456]
    assert table.column("is_fd").to_pylist() == [False, True]
    assert "2, 4" in ctx.notices[0].message
    trc = tmp_path / "t.trc"
    trc.write_text(
        ";$FILEVERSION=1.1\n;$STARTTIME=45000.5\n     1)  1.5  Rx  0100  2  01 02\n     2)  2.5  Rx  01"
    )
    table, ctx = read(TRC_READER, trc)
    assert table.num_rows == 1 and ctx.notices[0].message.endswith("lines: 4")
    trc.write_text(";$FILEVERSION=1.1\n;$STARTTIME=45000.5\n#### ####\n")
    with pytest.raises(CorruptRecord):
        read(TRC_READER, trc)


# --- decoding ----------------------------------------------------------------------------------


def test_decoded_streams_follow_each_raw_chunk(tmp_path: Path) -> None:
    pytest.importorskip("ingest.can.dbc", reason="the DBC decoder module has not landed yet")
    dbc = tmp_path / "vehicle.dbc"
    dbc.write_text(VEHICLE_DBC, encoding="utf-8")
    db = cantools.database.load_file(dbc)
    message = db.get_message_by_name("WheelSpeeds")
    path = tmp_path / "bus.blf"
    speeds = np.arange(50) * 1.25
    with can.BLFWriter(path) as w:
        for k, v in enumerate(speeds):
            data = message.encode({"WS_FL": v, "WS_FR": v, "WS_RL": v, "WS_RR": v})
            for dt, ident, payload in ((0.0, message.frame_id, data), (0.001, 0x7FF, b"\x00")):
                w.on_message_received(
                    can.Message(
                        timestamp=1.7e9 + k * 0.01 + dt,
                        arbitration_id=ident,
                        is_extended_id=False,
                        data=payload,
                    )
                )
    ctx = ReadContext(dbc_paths=(dbc,), chunk_rows=40)
    chunks = list(BLF_READER.read(path, ctx))
    assert [c.stream for c in chunks if c.stream == "can_raw"] == ["can_raw"] * 3
    decoded = [c.table for c in chunks if c.stream == "WheelSpeeds"]
    assert decoded
    table = pa.concat_tables(decoded)
    assert np.allclose(table.column("WS_FL").to_numpy(), speeds)
    assert chunks[0].stream == "can_raw" and chunks[1].stream != "can_raw"


def test_reader_errors_name_the_file(tmp_path: Path) -> None:
    path = tmp_path / "bad.blf"
    path.write_bytes(b"LOGG" + b"\0" * 20)
    with pytest.raises(TruncatedFile) as exc:
        read(BLF_READER, path)
    assert exc.value.path == path and exc.value.offset == 0
    path.write_bytes(b"LOGG" + bytes(140) + zlib.compress(b"x"))
    with pytest.raises(IngestError):
        read(BLF_READER, path)
