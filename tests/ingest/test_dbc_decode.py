"""DbcDecoder against cantools, frame by frame: every sample log, and synthetic frames of every DBC.

The reference for each frame is ``Message.decode(data, decode_choices=False, scaling=True,
allow_truncated=True, allow_excess=True)`` of the message the frame belongs to (cantools 45's
``Database.decode_message`` has no ``allow_excess`` argument and looks J1939 ids up exactly, so the
tests match the frame to its message themselves and call ``Message.decode``).

Where cantools cannot answer, the test decides from the DBC's own definition with a scalar
big-integer decoder written here (:func:`_by_definition`): cantools raises ``DecodeError`` for a frame
whose multiplexer holds a value no signal is defined for, and then gives no value at all, not even
for the multiplexer and the signals outside the multiplexing. By the DBC those signals are in the
frame; the decoder returns them and nulls the multiplexed ones. The scalar decoder is itself checked
against cantools on every synthetic frame cantools decodes. Everywhere else the decoder must equal
cantools exactly. One more case where cantools departs from the DBC (not present in the samples, tested
with a DBC written here): with ``scaling=True`` it selects multiplexed signals by the multiplexer's
scaled value, while ``mNN`` in a DBC are raw values.
"""

from __future__ import annotations

import functools
import struct
import warnings
import zlib
from collections import Counter
from collections.abc import Iterable
from pathlib import Path

import asammdf
import can
import cantools
import numpy as np
import pyarrow as pa
import pytest
from cantools.database.can import Database, Message, Signal
from cantools.database.errors import DecodeError
from cantools.j1939 import frame_id_pack, frame_id_unpack, pgn_from_frame_id

from ingest.can import bits
from ingest.can.dbc import DbcDecoder
from ingest.errors import DbcError
from ingest.model import CAN_RAW_SCHEMA, Chunk

PROJECT = Path(__file__).resolve().parents[2]
REAL = PROJECT.parent / "shared" / "data" / "real"
needs_real = pytest.mark.skipif(not REAL.is_dir(), reason=f"sample files folder {REAL} is absent")


def _glob(*patterns: str) -> list[Path]:
    if not REAL.is_dir():
        return []
    return sorted(path for pattern in patterns for path in REAL.glob(pattern))


DBC_FILES = _glob("dbc/**/*.dbc")
PYTHON_CAN_LOGS = _glob("asc/**/*.asc", "blf/**/*.blf", "candump/**/*.log", "trc/**/*.trc")
MF4_LOGS = _glob("mf4_bus/**/*.MF4")
CSV_LOGS = _glob("csv/eldominio/**/*.csv")


def _rel(path: Path) -> str:
    return str(path.relative_to(REAL))


# ---------------------------------------------------------------------------------------------------
# Frames tables


def _frames(
    ids: Iterable[int],
    extended: Iterable[bool],
    payloads: Iterable[bytes],
    time_ns: Iterable[int] | None = None,
    remote: Iterable[bool] | None = None,
    error: Iterable[bool] | None = None,
    bus: Iterable[int] | None = None,
    time_reference: bytes | None = b"unix",
) -> pa.Table:
    """A table in CAN_RAW_SCHEMA built from plain columns."""
    ids, extended, payloads = list(ids), list(extended), [bytes(p) for p in payloads]
    n = len(ids)
    schema = CAN_RAW_SCHEMA
    if time_reference is None:
        schema = schema.remove_metadata()
    elif time_reference != b"unix":
        schema = schema.with_metadata({b"time_reference": time_reference})
    return pa.table(
        {
            "time_ns": pa.array(list(range(n)) if time_ns is None else list(time_ns), pa.int64()),
            "bus": pa.array([0] * n if bus is None else list(bus), pa.int32()),
            "arbitration_id": pa.array(ids, pa.uint32()),
            "is_extended": pa.array(extended, pa.bool_()),
            "is_remote": pa.array([False] * n if remote is None else list(remote), pa.bool_()),
            "is_error": pa.array([False] * n if error is None else list(error), pa.bool_()),
            "is_fd": pa.array([len(p) > 8 for p in payloads], pa.bool_()),
            "dlc": pa.array([min(len(p), 255) for p in payloads], pa.uint8()),
            "data": pa.array(payloads, pa.binary()),
        },
        schema=schema,
    )


def _python_can_frames(path: Path) -> pa.Table:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        messages = list(can.LogReader(path))
    return _frames(
        [m.arbitration_id for m in messages],
        [m.is_extended_id for m in messages],
        [bytes(m.data) for m in messages],
        time_ns=[round(m.timestamp * 1e9) for m in messages],
        remote=[m.is_remote_frame for m in messages],
        error=[m.is_error_frame for m in messages],
        bus=[m.channel if isinstance(m.channel, int) else 0 for m in messages],
    )


def _csv_frames(path: Path) -> pa.Table:
    """PEAK-Converter CSV (space separated, after a glossary) or a comma CSV with D1..D8 columns."""
    ids, extended, payloads, times, remote, error = [], [], [], [], [], []
    lines = path.read_text(encoding="latin-1").splitlines()
    if lines[0].startswith("Time Stamp,"):
        for line in lines[1:]:
            cells = line.split(",")
            if len(cells) < 6 or not cells[0].strip():
                continue
            length = int(cells[5])
            ids.append(int(cells[1], 16))
            extended.append(cells[2].strip().lower() == "true")
            payloads.append(bytes(int(c, 16) for c in cells[6 : 6 + length]))
            times.append(int(cells[0]) * 1000)
            remote.append(False)
            error.append(False)
    else:
        header = next(i for i, line in enumerate(lines) if line.startswith("Number Time"))
        for line in lines[header + 1 :]:
            cells = line.split()
            if len(cells) < 8 or cells[4] not in ("DT", "FD", "FB", "FE", "BI", "RR", "ER"):
                continue
            length = int(cells[7])
            ids.append(int(cells[5], 16))
            extended.append(len(cells[5]) > 4)
            data = [] if cells[4] in ("RR", "ER") else cells[8 : 8 + length]
            payloads.append(bytes(int(c, 16) for c in data))
            times.append(round(float(cells[1]) * 1e6))
            remote.append(cells[4] == "RR")
            error.append(cells[4] == "ER")
    return _frames(
        ids, extended, payloads, time_ns=times, remote=remote, error=error, time_reference=b"relative"
    )


def _mf4_frames(path: Path) -> pa.Table:
    """Every CAN_DataFrame channel group of a CANedge MF4 log, read with asammdf."""
    mdf = asammdf.MDF(path)
    start_ns = int(mdf.header.start_time.timestamp() * 1e9)
    ids, extended, payloads, times = [], [], [], []
    for index, group in enumerate(mdf.groups):
        names = [channel.name for channel in group.channels]
        if group.channel_group.cycles_nr == 0 or "CAN_DataFrame.ID" not in names:
            continue
        column = {name: mdf.get(name, group=index, index=names.index(name)) for name in names if "." in name}
        data = column["CAN_DataFrame.DataBytes"].samples
        lengths = column["CAN_DataFrame.DataLength"].samples.astype(int)
        ids += (column["CAN_DataFrame.ID"].samples.astype(np.int64) & 0x1FFFFFFF).tolist()
        extended += column["CAN_DataFrame.IDE"].samples.astype(bool).tolist()
        payloads += [bytes(row[:length]) for row, length in zip(data, lengths, strict=True)]
        times += (start_ns + np.round(column["CAN_DataFrame.ID"].timestamps * 1e9).astype(np.int64)).tolist()
    mdf.close()
    return _frames(ids, extended, payloads, time_ns=times)


# ---------------------------------------------------------------------------------------------------
# References


@functools.cache
def _cantools_db(path: Path) -> Database:
    return cantools.database.load_file(path, strict=False)


@functools.cache
def _decoder(path: Path) -> DbcDecoder:
    return DbcDecoder.from_files([path])


def _cantools(message: Message, data: bytes) -> dict[str, float] | None:
    """cantools' decoding of one frame (None when it raises DecodeError)."""
    try:
        decoded = message.decode(
            data, decode_choices=False, scaling=True, allow_truncated=True, allow_excess=True
        )
    except DecodeError:
        return None
    return {name: float(value) for name, value in decoded.items()}


def _field(data: bytes, signal: Signal) -> int | None:
    """Raw unsigned bits of a signal by the DBC bit numbering, or None if the frame is too short."""
    total = len(data) * 8
    mask = (1 << signal.length) - 1
    if signal.byte_order == "little_endian":
        if signal.start + signal.length > total:
            return None
        return (int.from_bytes(data, "little") >> signal.start) & mask
    msb = 8 * (signal.start // 8) + 7 - signal.start % 8
    if msb + signal.length > total:
        return None
    return (int.from_bytes(data, "big") >> (total - msb - signal.length)) & mask


def _raw_number(signal: Signal, raw: int) -> int | float:
    if signal.conversion.is_float:
        code = {16: "<e", 32: "<f", 64: "<d"}[signal.length]
        return struct.unpack(code, raw.to_bytes(signal.length // 8, "little"))[0]
    if signal.is_signed and raw >> (signal.length - 1):
        return raw - (1 << signal.length)
    return raw


def _by_definition(message: Message, data: bytes) -> dict[str, float]:
    """A scalar decode from the DBC definition: the physical value of every signal the frame carries."""
    raws: dict[str, int | float] = {}

    def present(signal: Signal) -> bool:
        if signal.name in raws:
            return True
        field = _field(data, signal)
        if field is None:
            return False
        if signal.multiplexer_signal is not None:
            parent = next((s for s in message.signals if s.name == signal.multiplexer_signal), None)
            if parent is None or not parent.is_multiplexer or signal.multiplexer_ids is None:
                return False
            if not present(parent) or raws[parent.name] not in signal.multiplexer_ids:
                return False
        raws[signal.name] = _raw_number(signal, field)
        return True

    out = {}
    for signal in message.signals:
        if present(signal):
            raw, conversion = raws[signal.name], signal.conversion
            out[signal.name] = float(raw * conversion.scale + conversion.offset)
    return out


def _matcher(db: Database):
    """The test's own frame -> message rule: exact (id, extended), else the J1939 PGN, first wins."""
    exact: dict[tuple[int, bool], Message] = {}
    by_pgn: dict[int, Message] = {}
    for message in db.messages:
        exact.setdefault((message.frame_id, message.is_extended_frame), message)
        if message.protocol == "j1939":
            by_pgn.setdefault(pgn_from_frame_id(message.frame_id), message)

    @functools.cache
    def match(frame_id: int, is_extended: bool) -> Message | None:
        found = exact.get((frame_id, is_extended))
        if found is None and is_extended and by_pgn:
            found = by_pgn.get(pgn_from_frame_id(frame_id))
        return found

    return match


def _same(ours: float | None, reference: float | None) -> bool:
    if ours is None or reference is None:
        return ours is reference
    return ours == reference or (ours != ours and reference != reference)


def _compare(chunks: list[Chunk], frames: pa.Table, db: Database, check_reference: bool = False) -> Counter:
    """Assert the chunks equal the reference decoding of every frame; returns what was compared.

    With ``check_reference`` the scalar decoder :func:`_by_definition` is also checked against cantools
    on every frame cantools decodes, so that it can be trusted where cantools raises.
    """
    match = _matcher(db)
    expected: dict[str, list[int]] = {}
    message_of: dict[str, Message] = {}
    ids = frames.column("arbitration_id").to_pylist()
    extended = frames.column("is_extended").to_pylist()
    remote = frames.column("is_remote").to_pylist()
    error = frames.column("is_error").to_pylist()
    for row, (frame_id, ext, rem, err) in enumerate(zip(ids, extended, remote, error, strict=True)):
        message = None if rem or err else match(frame_id, ext)
        if message is not None:
            expected.setdefault(message.name, []).append(row)
            message_of[message.name] = message
    assert sorted(chunk.stream for chunk in chunks) == sorted(expected)
    payloads = frames.column("data").to_pylist()
    times = frames.column("time_ns").to_pylist()
    buses = frames.column("bus").to_pylist()
    stats: Counter = Counter()
    for chunk in chunks:
        message = message_of[chunk.stream]
        rows = expected[chunk.stream]
        table = chunk.table
        assert table.column_names == ["time_ns", "bus", *(s.name for s in message.signals)]
        assert table.column("time_ns").to_pylist() == [times[row] for row in rows]
        assert table.column("bus").to_pylist() == [buses[row] for row in rows]
        columns = {name: table.column(name).to_pylist() for name in table.column_names[2:]}
        for position, row in enumerate(rows):
            data = payloads[row]
            reference = _cantools(message, data)
            if reference is None:
                reference = _by_definition(message, data)
                stats["cantools raised"] += 1
            elif check_reference:
                by_definition = _by_definition(message, data)
                assert by_definition.keys() == reference.keys()
                assert all(_same(by_definition[name], reference[name]) for name in reference)
            for signal in message.signals:
                ours, theirs = columns[signal.name][position], reference.get(signal.name)
                where = f"{message.name}.{signal.name} frame {row} data {data.hex()}"
                assert _same(ours, theirs), f"{where}: ours {ours}, reference {theirs}"
                stats["values" if theirs is not None else "nulls"] += 1
        stats["frames"] += len(rows)
    return stats


# ---------------------------------------------------------------------------------------------------
# Real logs


def _check_log(frames: pa.Table) -> Counter:
    total: Counter = Counter()
    for dbc in DBC_FILES:
        chunks = _decoder(dbc).decode(frames)
        total += _compare(chunks, frames, _cantools_db(dbc))
    return total


@needs_real
@pytest.mark.parametrize("path", PYTHON_CAN_LOGS, ids=_rel)
def test_python_can_logs_equal_cantools(path: Path) -> None:
    stats = _check_log(_python_can_frames(path))
    assert stats["cantools raised"] == 0


@needs_real
@pytest.mark.parametrize("path", CSV_LOGS, ids=_rel)
def test_csv_logs_equal_cantools(path: Path) -> None:
    stats = _check_log(_csv_frames(path))
    assert stats["cantools raised"] == 0


@needs_real
@pytest.mark.parametrize("path", MF4_LOGS, ids=_rel)
def test_mf4_bus_logs_equal_cantools(path: Path) -> None:
    stats = _check_log(_mf4_frames(path))
    assert stats["frames"] > 0


CAR_DBC = {
    "kona": "hyundai_kia_generic.dbc",
    "forte": "hyundai_kia_generic.dbc",
    "yaris09": "toyota_iQ_2009_can.dbc",
    "audia2mk": "vw_golf_mk4.dbc",
}


@needs_real
@pytest.mark.parametrize(
    "path", [p for p in PYTHON_CAN_LOGS + CSV_LOGS if p.parent.name in CAR_DBC], ids=_rel
)
def test_car_recordings_decode_with_their_dbc(path: Path) -> None:
    frames = _csv_frames(path) if path.suffix == ".csv" else _python_can_frames(path)
    decoder = DbcDecoder.from_files([REAL / "dbc" / "opendbc" / CAR_DBC[path.parent.name]])
    chunks = decoder.decode(frames)
    decoded = sum(chunk.table.num_rows for chunk in chunks)
    assert len(chunks) >= 3
    assert decoded > frames.num_rows // 10
    assert all(
        chunk.table.schema.metadata[b"time_reference"] == frames.schema.metadata[b"time_reference"]
        for chunk in chunks
    )


@needs_real
def test_j1939_truck_log_matches_by_pgn() -> None:
    """The CANedge J1939 log's EEC1 / CCVS1 frames come from source address 0, the DBC's from 0xFE."""
    frames = _mf4_frames(REAL / "mf4_bus" / "css-api-examples" / "90B52C1C_asammdf-basics" / "00000001.MF4")
    decoder = DbcDecoder.from_files(
        [REAL / "dbc" / "css-api-examples" / "CSS-Electronics-SAE-J1939-DEMO.dbc"]
    )
    chunks = {chunk.stream: chunk.table for chunk in decoder.decode(frames)}
    assert set(chunks) == {"EEC1", "CCVS1"}
    ids = np.asarray(frames.column("arbitration_id"))
    assert chunks["EEC1"].num_rows == np.count_nonzero((ids >> 8 & 0x3FFFF) == 0xF004)
    assert not np.isin(ids, [0xCF004FE, 0x18FEF1FE]).any()
    speed = np.asarray(chunks["EEC1"].column("EngineSpeed"))
    assert 0 <= speed.min() and speed.max() < 8031.875
    assert chunks["EEC1"].schema.field("EngineSpeed").metadata == {
        b"unit": b"rpm",
        b"source_channel": b"EEC1.EngineSpeed",
    }


# ---------------------------------------------------------------------------------------------------
# Synthetic frames of every DBC


def _put(payload: bytearray, signal: Signal, raw: int) -> None:
    """Write a raw value (two's complement if negative) into a signal's bits."""
    total = len(payload) * 8
    mask = (1 << signal.length) - 1
    raw &= mask
    if signal.byte_order == "little_endian":
        shift, order = signal.start, "little"
    else:
        shift, order = total - (8 * (signal.start // 8) + 7 - signal.start % 8) - signal.length, "big"
    value = int.from_bytes(payload, order) & ~(mask << shift) | (raw << shift)
    payload[:] = value.to_bytes(len(payload), order)


def _children_ids(message: Message, multiplexer: Signal) -> list[int]:
    ids: set[int] = set()
    for signal in message.signals:
        if signal.multiplexer_signal == multiplexer.name and signal.multiplexer_ids:
            ids.update(signal.multiplexer_ids)
    return sorted(ids)


def _selecting(message: Message, signal: Signal) -> list[tuple[Signal, int]]:
    """Multiplexer values (outermost first) that select ``signal``."""
    path = []
    while signal.multiplexer_signal is not None and signal.multiplexer_ids:
        parent = message.get_signal_by_name(signal.multiplexer_signal)
        path.append((parent, min(signal.multiplexer_ids)))
        signal = parent
    return path[::-1]


def _fits(signal: Signal, length: int) -> bool:
    return bits.bits_needed(signal.start, signal.length, signal.byte_order == "big_endian") <= 8 * length


def _synthetic_payloads(message: Message, rng: np.random.Generator) -> list[bytes]:
    """Random payloads of the DBC length, shorter and longer ones, extremes, every multiplexer value."""
    length = message.length

    def random(n: int) -> bytes:
        return rng.integers(0, 256, n, dtype=np.uint8).tobytes()

    payloads = [random(length) for _ in range(64)]
    payloads += [bytes(length), b"\xff" * length]
    payloads += [random(short) for short in range(length) for _ in range(2)]
    payloads += [random(long) for long in range(length + 1, min(64, length + 4) + 1)]
    for multiplexer in (s for s in message.signals if s.is_multiplexer):
        ids = _children_ids(message, multiplexer)
        top = (1 << (multiplexer.length - (1 if multiplexer.is_signed else 0))) - 1
        unknown = next((v for v in range(top + 1) if v not in ids), None)
        for value in [*ids, *([] if unknown is None else [unknown])]:
            for _ in range(3):
                payload = bytearray(random(length))
                for parent, parent_value in [*_selecting(message, multiplexer), (multiplexer, value)]:
                    if _fits(parent, length):
                        _put(payload, parent, parent_value)
                payloads.append(bytes(payload))
    return payloads


def _j1939_variants(frame_id: int, rng: np.random.Generator, count: int) -> list[int]:
    """The same parameter group sent with other priorities, source (and PDU1 destination) addresses."""
    unpacked = frame_id_unpack(frame_id)
    variants = []
    for _ in range(count):
        pdu_specific = unpacked.pdu_specific if unpacked.pdu_format >= 240 else int(rng.integers(0, 256))
        variants.append(
            frame_id_pack(
                int(rng.integers(0, 8)),
                unpacked.reserved,
                unpacked.data_page,
                unpacked.pdu_format,
                pdu_specific,
                int(rng.integers(0, 256)),
            )
        )
    return variants


def _synthetic_frames(db: Database, seed: int) -> pa.Table:
    rng = np.random.default_rng(seed)
    ids, extended, payloads = [], [], []
    for message in db.messages:
        message_payloads = _synthetic_payloads(message, rng)
        frame_ids = [message.frame_id] * len(message_payloads)
        if message.protocol == "j1939":
            frame_ids = [message.frame_id, *_j1939_variants(message.frame_id, rng, len(message_payloads) - 1)]
        ids += frame_ids
        extended += [message.is_extended_frame] * len(message_payloads)
        payloads += message_payloads
    order = rng.permutation(len(ids))
    return _frames([ids[i] for i in order], [extended[i] for i in order], [payloads[i] for i in order])


MUX_DBCS = {"multiplex.dbc", "issue_184_extended_mux_cascaded.dbc", "tp_uds.dbc"}


@needs_real
@pytest.mark.parametrize("path", DBC_FILES, ids=_rel)
def test_synthetic_frames_equal_cantools(path: Path) -> None:
    db = _cantools_db(path)
    frames = _synthetic_frames(db, zlib.crc32(path.name.encode()))
    stats = _compare(DbcDecoder.from_files([path]).decode(frames), frames, db, check_reference=True)
    assert stats["frames"] == frames.num_rows
    if db.messages:
        assert stats["values"] > 0 and stats["nulls"] > 0
    if path.name in MUX_DBCS:
        # frames with a multiplexer value no signal is defined for were built, and decided by the DBC
        assert stats["cantools raised"] > 0


def _write_dbc(tmp_path: Path, name: str, body: str, encoding: str = "utf-8") -> Path:
    path = tmp_path / name
    path.write_bytes(('VERSION ""\n\nNS_ :\n\nBS_:\n\nBU_: Node\n\n' + body).encode(encoding))
    return path


WIDE_DBC = """
BO_ 1536 Wide: 64 Node
 SG_ LeU64 : 3|64@1+ (1,0) [0|0] "" Node
 SG_ BeS64 : 101|64@0- (1,0) [0|0] "" Node
 SG_ BeS33 : 183|33@0- (0.5,-3) [0|0] "bar" Node
 SG_ LeS40 : 230|40@1- (0.001,0) [0|0] "m" Node
 SG_ BeF32 : 295|32@0- (1,0) [0|0] "" Node
 SG_ LeF64 : 320|64@1- (2,1) [0|0] "" Node
 SG_ BeU13 : 391|13@0+ (3,7) [0|0] "" Node
 SG_ Last : 511|1@1+ (1,0) [0|0] "" Node

BO_ 2566844926 Pdu2: 8 Node
 SG_ Speed : 8|16@1+ (0.00390625,0) [0|250.996] "km/h" Node

BA_DEF_ "ProtocolType" STRING ;
BA_DEF_DEF_ "ProtocolType" "";
BA_ "ProtocolType" "J1939";
SIG_VALTYPE_ 1536 BeF32 : 1;
SIG_VALTYPE_ 1536 LeF64 : 2;
"""


def test_wide_fd_message_with_long_signed_and_float_fields(tmp_path: Path) -> None:
    """64-byte frames, 64-bit fields straddling 9 bytes, 33/40-bit signed, float32 BE, float64 LE."""
    path = _write_dbc(tmp_path, "wide.dbc", WIDE_DBC)
    db = _cantools_db(path)
    frames = _synthetic_frames(db, 7)
    stats = _compare(DbcDecoder.from_files([path]).decode(frames), frames, db, check_reference=True)
    assert stats["frames"] == frames.num_rows and stats["cantools raised"] == 0


SIGNED_MUX_DBC = """
BO_ 300 SignedMux: 4 Node
 SG_ Mux M : 0|8@1- (1,0) [0|0] "" Node
 SG_ Small m3 : 8|8@1+ (1,0) [0|0] "" Node
 SG_ Large m200 : 23|16@0- (0.5,0) [0|0] "" Node
"""


def test_signed_multiplexer_compares_its_signed_value(tmp_path: Path) -> None:
    """An 8-bit signed multiplexer reads 0xC8 as -56, so ``m200`` never selects (as cantools reads it)."""
    path = _write_dbc(tmp_path, "signed_mux.dbc", SIGNED_MUX_DBC)
    db = _cantools_db(path)
    frames = _synthetic_frames(db, 11)
    stats = _compare(DbcDecoder.from_files([path]).decode(frames), frames, db, check_reference=True)
    assert stats["cantools raised"] > 0
    (chunk,) = DbcDecoder.from_files([path]).decode(
        _frames([300, 300], [False] * 2, [b"\xc8\x01\x00\x04", b"\x03\x09"])
    )
    assert chunk.table.to_pydict() == {
        "time_ns": [0, 1],
        "bus": [0, 0],
        "Mux": [-56.0, 3.0],
        "Small": [None, 9.0],
        "Large": [None, None],
    }


SCALED_MUX_DBC = """
BO_ 301 ScaledMux: 2 Node
 SG_ Page M : 0|4@1+ (2,0) [0|30] "" Node
 SG_ One m1 : 8|8@1+ (1,0) [0|0] "" Node
 SG_ Two m2 : 8|8@1+ (1,0) [0|0] "" Node
"""


def test_scaled_multiplexer_selects_by_raw_value(tmp_path: Path) -> None:
    """cantools (scaling=True) selects by the scaled multiplexer value; the DBC's mNN are raw values.

    Raw Page 1 (physical 2.0) selects ``One`` by the DBC; cantools returns ``Two`` instead. The decoder
    follows the DBC.
    """
    path = _write_dbc(tmp_path, "scaled_mux.dbc", SCALED_MUX_DBC)
    payload = b"\x01\x2a"
    cantools_says = _cantools(_cantools_db(path).get_message_by_name("ScaledMux"), payload)
    assert cantools_says == {"Page": 2.0, "Two": 42.0}
    (chunk,) = DbcDecoder.from_files([path]).decode(_frames([301], [False], [payload]))
    assert chunk.table.to_pydict() == {
        "time_ns": [0],
        "bus": [0],
        "Page": [2.0],
        "One": [42.0],
        "Two": [None],
    }


def test_protocol_type_j1939_without_frame_format(tmp_path: Path) -> None:
    """A DBC whose only J1939 mark is the database ProtocolType still matches by PGN."""
    path = _write_dbc(tmp_path, "wide.dbc", WIDE_DBC)
    decoder = DbcDecoder.from_files([path])
    frame_ids = [0x18FEF1FE, 0x18FEF100, 0x0CFEF117, 0x18FEF2FE]
    chunks = decoder.decode(_frames(frame_ids, [True] * 4, [bytes([0, 0, 2, 0, 0, 0, 0, 0])] * 4))
    assert [chunk.stream for chunk in chunks] == ["Pdu2"]
    assert chunks[0].table.column("Speed").to_pylist() == [2.0, 2.0, 2.0]
    assert chunks[0].table.column("time_ns").to_pylist() == [0, 1, 2]


@needs_real
def test_j1939_priority_source_and_destination_are_ignored() -> None:
    demo = DbcDecoder.from_files([REAL / "dbc" / "css-api-examples" / "CSS-Electronics-SAE-J1939-DEMO.dbc"])
    payload = bytes([0, 0, 0, 0x40, 0x1F, 0, 0, 0])
    ids = [0x0CF004FE, 0x18F00400, 0x0CF00417, 0x1CF004A0, 0x0CF104FE]
    chunks = demo.decode(_frames(ids, [True, True, True, True, True], [payload] * 5))
    assert [chunk.stream for chunk in chunks] == ["EEC1"]
    assert chunks[0].table.column("EngineSpeed").to_pylist() == [1000.0] * 4
    # a standard frame with the same low bits is not a J1939 frame
    assert demo.decode(_frames([0x7FE], [False], [payload])) == []
    # PDU1 (PF 0x12 < 240): the destination address byte is not part of the parameter group
    mux = DbcDecoder.from_files([REAL / "dbc" / "cantools" / "multiplex.dbc"])
    chunks = mux.decode(_frames([0x00123456, 0x18129956, 0x00123401], [True] * 3, [bytes(8)] * 3))
    assert [(chunk.stream, chunk.table.num_rows) for chunk in chunks] == [("Message1", 3)]


# ---------------------------------------------------------------------------------------------------
# Behaviour


@needs_real
def test_standard_and_extended_ids_are_distinct_and_remote_error_frames_skipped() -> None:
    decoder = DbcDecoder.from_files([REAL / "dbc" / "cantools" / "fd_test.dbc"])
    payload = bytes([0x85]) + bytes(63)
    frames = _frames(
        [1, 1, 0, 2, 3, 3, 2, 2],
        [False, True, True, True, False, True, False, False],
        [payload] * 8,
        remote=[False] * 6 + [True, False],
        error=[False] * 7 + [True],
    )
    chunks = {chunk.stream: chunk.table for chunk in decoder.decode(frames)}
    assert {name: table.column("time_ns").to_pylist() for name, table in chunks.items()} == {
        "TestMsg_FDStd": [0],
        "TestMsg_FDEx": [2],
        "TestMsg_Ex": [5],
    }
    assert chunks["TestMsg_FDEx"].column("TestSig").to_pylist() == [-123.0]


@needs_real
def test_schema_is_the_same_whichever_signals_are_present() -> None:
    path = REAL / "dbc" / "cantools" / "multiplex.dbc"
    decoder = DbcDecoder.from_files([path])
    selected_8 = bytes([8 << 2, 0, 0xFF, 0xFF, 0, 0, 0, 0])
    selected_24 = bytes([24 << 2, 0, 0, 0xFF, 0xFF, 0, 0, 0])
    first = decoder.decode(_frames([0x123456], [True], [selected_8]))[0].table
    second = decoder.decode(_frames([0x123456, 0x123456], [True, True], [selected_24, b"\x20"]))[0].table
    assert first.schema == second.schema
    assert first.schema.metadata == {
        b"dbc": b"multiplex.dbc",
        b"frame_id": b"0x123456",
        b"time_reference": b"unix",
    }
    assert [f.type for f in first.schema] == [pa.int64(), pa.int32()] + [pa.float64()] * 12
    assert first.schema.field("bus").metadata[b"unit"] == b""
    assert first.column("BIT_L").to_pylist() == [1.0] and first.column("BIT_K").to_pylist() == [None]
    assert second.column("BIT_L").to_pylist() == [1.0, None]
    assert second.column("BIT_K").to_pylist() == [1.0, None]
    assert second.column("Multiplexor").to_pylist() == [24.0, 8.0]  # bits 2..7 fit a 1-byte frame


@needs_real
def test_time_reference_copied_and_bus_kept_per_row() -> None:
    decoder = DbcDecoder.from_files([REAL / "dbc" / "cantools" / "motohawk.dbc"])
    frames = _frames([496, 496], [False, False], [bytes(8)] * 2, bus=[0, 3], time_reference=b"relative")
    (chunk,) = decoder.decode(frames)
    assert chunk.table.schema.metadata[b"time_reference"] == b"relative"
    assert chunk.table.column("bus").to_pylist() == [0, 3]  # one stream, the rows of both buses
    (chunk,) = decoder.decode(_frames([496], [False], [bytes(8)], time_reference=None))
    assert chunk.table.schema.metadata[b"time_reference"] == b"unix"


@needs_real
def test_chunked_sliced_and_empty_inputs() -> None:
    path = REAL / "dbc" / "cantools" / "signed.dbc"
    db = _cantools_db(path)
    frames = _synthetic_frames(db, 3)
    decoder = DbcDecoder.from_files([path])
    chunked = pa.concat_tables([frames.slice(0, 100), frames.slice(100, 50), frames.slice(150)])
    assert chunked.column("data").num_chunks == 3
    _compare(decoder.decode(chunked), chunked, db)
    sliced = frames.slice(37, 200)
    _compare(decoder.decode(sliced), sliced, db)
    assert decoder.decode(frames.slice(0, 0)) == []
    with_nulls = frames.set_column(8, "data", pa.array([None] * frames.num_rows, pa.binary()))
    chunks = decoder.decode(with_nulls)
    assert chunks and all(chunk.table.column(2).null_count == chunk.table.num_rows for chunk in chunks)


def test_first_dbc_wins_and_duplicate_names_get_the_id(tmp_path: Path) -> None:
    first = _write_dbc(tmp_path, "first.dbc", 'BO_ 100 Alpha: 1 Node\n SG_ A : 0|8@1+ (1,0) [0|0] "" Node\n')
    second = _write_dbc(
        tmp_path,
        "second.dbc",
        'BO_ 100 Beta: 1 Node\n SG_ B : 0|8@1+ (2,0) [0|0] "" Node\n\n'
        'BO_ 200 Alpha: 2 Node\n SG_ C : 0|16@1+ (1,0) [0|0] "" Node\n',
    )
    frames = _frames([100, 200], [False, False], [b"\x05", b"\x01\x02"])
    chunks = DbcDecoder.from_files([first, second]).decode(frames)
    assert [(c.stream, c.table.column_names, c.table.column(2).to_pylist()) for c in chunks] == [
        ("Alpha", ["time_ns", "bus", "A"], [5.0]),
        ("Alpha_0xc8", ["time_ns", "bus", "C"], [513.0]),
    ]
    assert DbcDecoder.from_files([second, first]).message_names == ("Beta", "Alpha", "Alpha_0x64")
    chunks = DbcDecoder.from_files([second, first]).decode(frames)
    assert [(c.stream, c.table.column(2).to_pylist()) for c in chunks] == [
        ("Beta", [10.0]),
        ("Alpha", [513.0]),
    ]


def test_cp1252_and_utf8_units(tmp_path: Path) -> None:
    body = 'BO_ 16 Temp: 2 Node\n SG_ T : 0|16@1- (0.1,-40) [0|0] "°C" Node\n'
    for encoding in ("cp1252", "utf-8"):
        path = _write_dbc(tmp_path, f"{encoding}.dbc", body, encoding)
        (chunk,) = DbcDecoder.from_files([path]).decode(_frames([16], [False], [b"\x10\x27"]))
        assert chunk.table.schema.field("T").metadata[b"unit"] == "°C".encode()
        assert chunk.table.column("T").to_pylist() == [pytest.approx(960.0)]


@needs_real
def test_cp1252_sample_loads() -> None:
    decoder = DbcDecoder.from_files([REAL / "dbc" / "cantools" / "cp1252.dbc"])
    assert decoder.message_names == tuple(
        m.name for m in _cantools_db(REAL / "dbc" / "cantools" / "cp1252.dbc").messages
    )


# ---------------------------------------------------------------------------------------------------
# Bad DBC files


def test_missing_and_garbage_dbc_raise_dbc_error(tmp_path: Path) -> None:
    with pytest.raises(DbcError, match="cannot read"):
        DbcDecoder.from_files([tmp_path / "absent.dbc"])
    garbage = tmp_path / "garbage.dbc"
    garbage.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    with pytest.raises(DbcError, match="not a valid DBC") as caught:
        DbcDecoder.from_files([garbage])
    assert caught.value.path == garbage and caught.value.reader == "dbc"


def test_float_signal_of_odd_length_is_rejected(tmp_path: Path) -> None:
    path = _write_dbc(
        tmp_path,
        "odd.dbc",
        'BO_ 1 M: 8 Node\n SG_ F : 0|24@1- (1,0) [0|0] "" Node\n\nSIG_VALTYPE_ 1 F : 1;\n',
    )
    with pytest.raises(DbcError, match="float of 24 bits"):
        DbcDecoder.from_files([path])


@needs_real
@pytest.mark.parametrize("name", ["cantools/multiplex.dbc", "opendbc/toyota_iQ_2009_can.dbc"])
def test_truncated_and_flipped_dbc_raise_dbc_error_or_load(tmp_path: Path, name: str) -> None:
    source = (REAL / "dbc" / name).read_bytes()
    rng = np.random.default_rng(1)
    cuts = [1, 10, len(source) // 3, len(source) // 2, len(source) - 7]
    variants = [source[:cut] for cut in cuts]
    for _ in range(6):
        damaged = bytearray(source)
        for position in rng.integers(0, len(source), 8):
            damaged[position] ^= 0xFF
        variants.append(bytes(damaged))
    raised = 0
    for number, content in enumerate(variants):
        path = tmp_path / f"damaged_{number}.dbc"
        path.write_bytes(content)
        try:
            decoder = DbcDecoder.from_files([path])
        except DbcError as error:
            assert error.path == path
            raised += 1
            continue
        frames = _frames([1, 0x123456], [False, True], [bytes(8), bytes(8)])
        assert isinstance(decoder.decode(frames), list)
    assert raised >= 2
