"""CAN decoding per bus and its accounting, against python-can, cantools and asammdf on real logs.

- decoded message streams carry the frame's ``bus``: on the two-bus recordings of CSS Electronics'
  converters (candump and ASC) and a two-bus CANedge MF4 log, each bus's rows equal a cantools decode
  of that bus's frames as python-can (candump) or asammdf (MF4) read them;
- ``can_decoding.dbc`` / ``can_decoding.unmatched``: frames per bus, frames and messages per DBC
  (the first DBC that defines an id decodes it) and the ids no DBC decodes, against a count done with
  python-can over the same real files (a Kia/Hyundai candump with two opendbc DBCs, the two-bus log);
- ``ReadContext.report_progress``: increasing fractions ending at 1.0 from the text and MF4 readers.
"""

from __future__ import annotations

import math
import shutil
from collections import Counter, defaultdict
from pathlib import Path

import can
import cantools
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from asammdf import MDF
from cantools.database.can import Database, Message, Signal
from cantools.database.conversion import BaseConversion
from cantools.j1939 import pgn_from_frame_id

from ingest.calibration import ChannelIndex
from ingest.can.accounting import DBC_SCHEMA, UNMATCHED_SCHEMA, summary_lines
from ingest.can.asc import read_asc
from ingest.model import CanDecoding, ReadContext
from ingest.readers import mdf
from ingest.readers.can_logs import ASC_READER, CANDUMP_READER
from ingest.run import ingest_run_files

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real"
needs_real = pytest.mark.skipif(not REAL.is_dir(), reason=f"real log folder {REAL} is absent")
TWO_BUS_CANDUMP = REAL / "candump" / "css-mdf4-converters" / "multiple_CAN.log"
TWO_BUS_ASC = REAL / "asc" / "css-mdf4-converters" / "multiple_CAN.asc"
KONA_CANDUMP = REAL / "candump" / "eldominio" / "kona" / "turnonlog.log"
KONA_DBCS = (
    REAL / "dbc" / "opendbc" / "hyundai_kia_generic.dbc",
    REAL / "dbc" / "opendbc" / "toyota_iQ_2009_can.dbc",
)
TWO_BUS_MF4 = REAL / "mf4_bus" / "css-api-examples" / "FCBF0606" / "00003482" / "00000001-60B621D9.MF4"
J1939_DBC = REAL / "dbc" / "css-api-examples" / "CSS-Electronics-SAE-J1939-DEMO.dbc"


def _converter_dbc(path: Path, with_extended: bool = True) -> Path:
    """A DBC written with cantools for the two ids of the converters' recordings (0x123 standard,
    0x12345678 extended): little- and big-endian, signed and scaled signals over 8 bytes."""
    std = Message(
        0x123,
        "Std",
        8,
        [
            Signal("A", 0, 8),
            Signal("B", 15, 16, byte_order="big_endian", is_signed=True),
            Signal("C", 24, 32, conversion=BaseConversion.factory(scale=0.5, offset=-10.0)),
        ],
    )
    ext = Message(
        0x12345678,
        "Ext",
        8,
        [Signal("X", 4, 12), Signal("Y", 39, 24, byte_order="big_endian")],
        is_extended_frame=True,
    )
    cantools.database.dump_file(Database([std, ext] if with_extended else [std]), path, database_format="dbc")
    return path


def _read(reader, path: Path, ctx: ReadContext) -> dict[str, pa.Table]:
    streams: dict[str, list[pa.Table]] = defaultdict(list)
    for chunk in reader.read(path, ctx):
        streams[chunk.stream].append(chunk.table)
    return {name: pa.concat_tables(tables) for name, tables in streams.items()}


def _reference_rows(
    db: Database, frames: list[tuple[int, int, bool, float, bytes]]
) -> dict[tuple[str, int], list]:
    """cantools' decode of (bus, id, extended, time s, data) frames: (message, bus) -> [(time, values)]."""
    by_key = {(m.frame_id, m.is_extended_frame): m for m in db.messages}
    rows: dict[tuple[str, int], list] = defaultdict(list)
    for bus, frame_id, extended, stamp, data in frames:
        message = by_key.get((frame_id, extended))
        if message is None:
            continue
        values = message.decode(
            data, decode_choices=False, scaling=True, allow_truncated=True, allow_excess=True
        )
        rows[(message.name, bus)].append((stamp, {k: float(v) for k, v in values.items()}))
    return rows


def _assert_rows_equal(
    table: pa.Table, bus: int, expected: list, message: Message, time_tolerance_ns: int
) -> None:
    """The rows of ``table`` on ``bus`` equal cantools' values frame for frame (null = not in the frame)."""
    mine = table.filter(pc.equal(table.column("bus"), bus)).to_pylist()
    assert len(mine) == len(expected) > 0
    for row, (stamp, values) in zip(mine, expected, strict=True):
        assert abs(row["time_ns"] - round(stamp * 1e9)) <= time_tolerance_ns
        for signal in message.signals:
            theirs = values.get(signal.name)
            assert (row[signal.name] is None) == (theirs is None), (signal.name, row, values)
            if theirs is not None:
                assert math.isclose(row[signal.name], theirs, rel_tol=1e-12, abs_tol=1e-12)


@needs_real
def test_two_bus_candump_decoded_per_bus_equals_python_can_and_cantools(tmp_path: Path) -> None:
    dbc = _converter_dbc(tmp_path / "converter.dbc")
    db = cantools.database.load_file(dbc)
    streams = _read(CANDUMP_READER, TWO_BUS_CANDUMP, ReadContext(dbc_paths=(dbc,)))
    frames = [
        (int(m.channel.removeprefix("can")), m.arbitration_id, m.is_extended_id, m.timestamp, bytes(m.data))
        for m in can.CanutilsLogReader(TWO_BUS_CANDUMP)
    ]
    expected = _reference_rows(db, frames)
    assert {bus for _, bus in expected} == {0, 1}
    for name in ("Std", "Ext"):
        table = streams[name]
        assert table.schema.names[:2] == ["time_ns", "bus"] and table.schema.field("bus").type == pa.int32()
        assert table.schema.field("bus").metadata[b"unit"] == b""
        assert set(table.column("bus").to_pylist()) == {0, 1}
        for bus in (0, 1):
            _assert_rows_equal(table, bus, expected[(name, bus)], db.get_message_by_name(name), 1_000)


@needs_real
def test_two_bus_asc_decodes_as_the_same_recording_in_candump(tmp_path: Path) -> None:
    """python-can's ASC reader drops this file's first frame and cuts its FD frames to 8 bytes, so the
    ASC is checked against the candump of the same recording (its channels are 1-based)."""
    dbc = _converter_dbc(tmp_path / "converter.dbc")
    asc = _read(ASC_READER, TWO_BUS_ASC, ReadContext(dbc_paths=(dbc,)))
    dump = _read(CANDUMP_READER, TWO_BUS_CANDUMP, ReadContext(dbc_paths=(dbc,)))
    for name in ("Std", "Ext"):
        assert set(asc[name].column("bus").to_pylist()) == {1, 2}
        assert asc[name].column("bus").to_pylist() == [b + 1 for b in dump[name].column("bus").to_pylist()]
        assert asc[name].drop_columns(["time_ns", "bus"]).equals(dump[name].drop_columns(["time_ns", "bus"]))


def _mf4_frames(path: Path) -> list[tuple[int, int, bool, float, bytes]]:
    """(bus, id, extended, time s, data) of every CAN data frame, read with asammdf's ``MDF.get``."""
    with MDF(path) as source:
        start = source.header.start_time.timestamp()
        bus = source.get("CAN_DataFrame.BusChannel")
        columns = [
            source.get(f"CAN_DataFrame.{name}").samples for name in ("ID", "IDE", "DataLength", "DataBytes")
        ]
    ids, ide, length, data = columns
    return [
        (int(b), int(i) & 0x1FFFFFFF, bool(e), start + float(t), bytes(d[:n]))
        for b, i, e, n, d, t in zip(bus.samples, ids, ide, length, data, bus.timestamps, strict=True)
    ]


@needs_real
def test_two_bus_mf4_decoded_per_bus_equals_asammdf_and_cantools() -> None:
    db = cantools.database.load_file(J1939_DBC, strict=False)
    streams = _read(mdf.READER, TWO_BUS_MF4, ReadContext(dbc_paths=(J1939_DBC,)))
    frames = _mf4_frames(TWO_BUS_MF4)
    assert {f[0] for f in frames} == {1, 2}
    by_pgn = {pgn_from_frame_id(m.frame_id): m for m in db.messages}  # J1939: matched by PGN
    expected: dict[tuple[str, int], list] = defaultdict(list)
    for bus, frame_id, extended, stamp, data in frames:
        message = by_pgn.get(pgn_from_frame_id(frame_id)) if extended else None
        if message is not None:
            values = message.decode(data, decode_choices=False, scaling=True, allow_truncated=True)
            expected[(message.name, bus)].append((stamp, {k: float(v) for k, v in values.items()}))
    assert {name for name, _ in expected} == {"EEC1", "CCVS1"} == set(streams) - {"can_raw"}
    for (name, bus), rows in expected.items():
        _assert_rows_equal(streams[name], bus, rows, db.get_message_by_name(name), 1_000)
    for name in ("EEC1", "CCVS1"):  # and nothing on a bus where no frame of the message is
        buses = Counter(streams[name].column("bus").to_pylist())
        assert buses == Counter({bus: len(rows) for (n, bus), rows in expected.items() if n == name})


def _python_can_accounting(path: Path, dbcs: tuple[Path, ...]) -> tuple[dict, dict, dict]:
    """Counted with python-can and cantools: per bus the data frames, per (bus, DBC) the frames decoded
    and the message names, per (bus, id, extended) the frames no DBC defines (first DBC wins)."""
    databases = [cantools.database.load_file(p, strict=False) for p in dbcs]
    frames: Counter = Counter()
    decoded: dict[tuple[int, str], list] = defaultdict(list)
    unmatched: Counter = Counter()
    for msg in can.CanutilsLogReader(path):
        if msg.is_error_frame or msg.is_remote_frame:
            continue
        bus = int(msg.channel.removeprefix("can"))
        frames[bus] += 1
        for dbc, db in zip(dbcs, databases, strict=True):
            message = next(
                (
                    m
                    for m in db.messages
                    if (m.frame_id, m.is_extended_frame) == (msg.arbitration_id, msg.is_extended_id)
                ),
                None,
            )
            if message is not None:
                decoded[(bus, dbc.name)].append(message.name)
                break
        else:
            unmatched[(bus, msg.arbitration_id, msg.is_extended_id)] += 1
    return frames, decoded, unmatched


def _check_accounting(decoding: CanDecoding, path: Path, dbcs: tuple[Path, ...]) -> None:
    frames, decoded, unmatched = _python_can_accounting(path, dbcs)
    assert [(row.bus, row.dbc) for row in decoding.dbc] == [
        (bus, d.name) for bus in sorted(frames) for d in dbcs
    ]
    for row in decoding.dbc:
        names = decoded.get((row.bus, row.dbc), [])
        assert (row.frames, row.frames_decoded, row.messages) == (
            frames[row.bus],
            len(names),
            len(set(names)),
        )
        assert row.message_names == tuple(sorted(set(names)))
    assert {(u.bus, u.arbitration_id, u.is_extended): u.frames for u in decoding.unmatched} == dict(unmatched)
    assert sum(row.frames_decoded for row in decoding.dbc) + sum(unmatched.values()) == sum(frames.values())


@needs_real
def test_accounting_of_a_real_car_log_with_two_dbcs_equals_python_can() -> None:
    ctx = ReadContext(dbc_paths=KONA_DBCS)
    streams = _read(CANDUMP_READER, KONA_CANDUMP, ctx)
    (decoding,) = ctx.can_decoding
    _check_accounting(decoding, KONA_CANDUMP, KONA_DBCS)
    first = decoding.dbc[0]
    assert first.dbc == "hyundai_kia_generic.dbc" and first.frames_decoded > 0 and decoding.unmatched
    assert first.messages == len(set(streams) - {"can_raw"})
    times = [m.timestamp for m in can.CanutilsLogReader(KONA_CANDUMP)]
    assert abs(first.t_first_ns - round(min(times) * 1e9)) <= 1_000
    assert abs(first.t_last_ns - round(max(times) * 1e9)) <= 1_000


@needs_real
def test_accounting_per_bus_of_the_two_bus_log_equals_python_can(tmp_path: Path) -> None:
    dbc = _converter_dbc(tmp_path / "std_only.dbc", with_extended=False)
    ctx = ReadContext(dbc_paths=(dbc,))
    _read(CANDUMP_READER, TWO_BUS_CANDUMP, ctx)
    (decoding,) = ctx.can_decoding
    _check_accounting(decoding, TWO_BUS_CANDUMP, (dbc,))
    assert [(u.bus, u.arbitration_id, u.is_extended) for u in decoding.unmatched] == [
        (0, 0x12345678, True),
        (1, 0x12345678, True),
    ]
    no_dbc = ReadContext()
    _read(CANDUMP_READER, TWO_BUS_CANDUMP, no_dbc)
    (bare,) = no_dbc.can_decoding
    assert [(r.bus, r.dbc, r.frames, r.frames_decoded, r.messages) for r in bare.dbc] == [
        (0, "", 82, 0, 0),
        (1, "", 82, 0, 0),
    ]
    assert sum(u.frames for u in bare.unmatched) == 164 and len(bare.unmatched) == 4


@needs_real
def test_accounting_streams_written_with_exact_schemas(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(TWO_BUS_CANDUMP, run / "two_bus.log")
    shutil.copy(TWO_BUS_MF4, run / "bus.mf4")
    _converter_dbc(run / "converter.dbc")
    staging = tmp_path / "staging"
    staging.mkdir()
    result = ingest_run_files(run, "run", staging, (J1939_DBC,))
    assert result.dbc_files == (run / "converter.dbc", J1939_DBC)
    assert [d.source_file for d in result.can_decoding] == ["bus.mf4", "two_bus.log"]
    for decoding in result.can_decoding:
        dbc = pq.read_table(staging / "stream=can_decoding.dbc" / f"{decoding.source_file}.parquet")
        unmatched = pq.read_table(
            staging / "stream=can_decoding.unmatched" / f"{decoding.source_file}.parquet"
        )
        for table, schema in ((dbc, DBC_SCHEMA), (unmatched, UNMATCHED_SCHEMA)):
            assert table.schema.names == schema.names and table.schema.types == schema.types
            assert [f.metadata[b"unit"] for f in table.schema] == [f.metadata[b"unit"] for f in schema]
            assert table.schema.metadata[b"time_reference"] == b"unix"
        assert set(dbc.column("source_file").to_pylist()) == {decoding.source_file}
        assert set(unmatched.column("source_file").to_pylist()) <= {decoding.source_file}
        assert dbc.drop_columns(["source_file"]).to_pylist() == [
            {
                "t_first_ns": r.t_first_ns,
                "t_last_ns": r.t_last_ns,
                "bus": r.bus,
                "dbc": r.dbc,
                "frames": r.frames,
                "frames_decoded": r.frames_decoded,
                "messages": r.messages,
            }
            for r in decoding.dbc
        ]
        assert unmatched.column("frames").to_pylist() == [u.frames for u in decoding.unmatched]
    mf4 = result.can_decoding[0]
    assert [(r.bus, r.dbc, r.frames, r.frames_decoded) for r in mf4.dbc] == [
        (1, "converter.dbc", 1403, 0),
        (1, J1939_DBC.name, 1403, 761),
        (2, "converter.dbc", 412, 0),
        (2, J1939_DBC.name, 412, 0),
    ]
    index = ChannelIndex.of_run(staging)  # the accounting is not a channel a role could map
    assert not [ref for ref in index.qualified.values() if ref.stream.startswith("can_decoding")]
    lines = summary_lines(result.can_decoding)
    buses = "(bus 0: 82 of 82, bus 1: 82 of 1485, bus 2: 0 of 412)"
    assert lines[0] == f"converter.dbc: 164 of 1979 frames decoded {buses}, 2 messages"
    assert lines[2].startswith("ids no DBC decodes (14 ids, ") and lines[2].endswith(", ... and 9 more")


@needs_real
def test_progress_of_asc_blocks_increases_to_one() -> None:
    seen: list[tuple[float, float]] = []
    tables = list(
        read_asc(TWO_BUS_ASC, lambda _: None, block_bytes=1024, progress=lambda d, t: seen.append((d, t)))
    )
    assert sum(t.num_rows for t in tables) == 164
    size = TWO_BUS_ASC.stat().st_size
    done = [d for d, _ in seen]
    assert len(done) >= 10 and all(t == size for _, t in seen)
    assert done == sorted(done) and done[-1] == size


def _long_candump(path: Path, copies: int) -> int:
    """``copies`` of the two-bus candump one after the other (times shifted); returns the frames."""
    lines = TWO_BUS_CANDUMP.read_text().splitlines()
    stamps = [float(line[1 : line.index(")")]) for line in lines]
    rests = [line[line.index(")") :] for line in lines]
    with path.open("w") as out:
        for k in range(copies):
            out.writelines(f"({s + 10.0 * k:.6f}{r}\n" for s, r in zip(stamps, rests, strict=True))
    return copies * len(lines)


@needs_real
def test_progress_through_ingest_is_increasing_and_ends_at_one(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    frames = _long_candump(run / "long.log", 1800)  # ~18 MB: three blocks of 8 MiB
    shutil.copy(TWO_BUS_MF4, run / "bus.mf4")
    staging = tmp_path / "staging"
    staging.mkdir()
    seen: dict[str, list[float]] = defaultdict(list)
    result = ingest_run_files(run, "run", staging, progress=lambda name, f: seen[name].append(f))
    assert dict(result.sources[1].rows)["can_raw"] == frames
    assert list(seen) == ["bus.mf4", "long.log"]
    for name, fractions in seen.items():
        assert fractions == sorted(set(fractions)) and fractions[-1] == 1.0, name
        assert all(0.0 <= f <= 1.0 for f in fractions)
    assert len(seen["long.log"]) == 3 and seen["long.log"][0] == pytest.approx(
        8 * 2**20 / (run / "long.log").stat().st_size, rel=1e-3
    )
    assert len(seen["bus.mf4"]) >= 2
    (decoding,) = [d for d in result.can_decoding if d.source_file == "long.log"]
    assert [(r.bus, r.frames) for r in decoding.dbc] == [(0, frames // 2), (1, frames // 2)]
