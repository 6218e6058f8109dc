"""The MDF reader against asammdf's own ``MDF.get``: real files, bus logging, written files, damage."""

from __future__ import annotations

import random
from collections import Counter
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from asammdf import MDF, Signal
from asammdf.blocks import v4_constants as v4c

from ingest.errors import IngestError
from ingest.model import CAN_RAW_SCHEMA, SOURCE_CHANNEL_KEY, TIME_REFERENCE_KEY, UNIT_KEY, ReadContext
from ingest.readers.mdf import READER, group_name, unique

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real"
MDF_FILES = sorted(p for p in (REAL / "mdf4").rglob("*") if p.is_file()) if REAL.is_dir() else []
BUS_FILES = sorted(p for p in (REAL / "mf4_bus").rglob("*") if p.is_file()) if REAL.is_dir() else []
J1939_DBC = REAL / "dbc" / "css-api-examples" / "CSS-Electronics-SAE-J1939-DEMO.dbc"
needs_real = pytest.mark.skipif(not MDF_FILES, reason=f"real data folder {REAL} is absent")
START_NS = 1_497_450_600_123_456_789


def read_all(path: Path, **ctx_args: object) -> tuple[dict[str, pa.Table], ReadContext]:
    """All chunks of a file, concatenated per stream (checking one schema per stream)."""
    ctx = ReadContext(**ctx_args)
    streams: dict[str, list[pa.Table]] = {}
    for chunk in READER.read(path, ctx):
        assert chunk.table.schema.names[0] == "time_ns"
        streams.setdefault(chunk.stream, []).append(chunk.table)
    for tables in streams.values():
        assert all(t.schema.equals(tables[0].schema, check_metadata=True) for t in tables)
    return {name: pa.concat_tables(tables) for name, tables in streams.items()}, ctx


def _equal(actual: pa.ChunkedArray, expected: np.ndarray) -> None:
    values = actual.to_numpy(zero_copy_only=False)
    if expected.dtype.kind == "f":
        np.testing.assert_array_equal(values, expected.astype(values.dtype))
    else:
        assert values.tolist() == expected.tolist()


def _expected_columns(mdf: MDF, index: int) -> list[tuple[str, object]]:
    """Column name -> what asammdf's ``get`` says, channel by channel, by the reader's documented rules."""
    group = mdf.groups[index]
    names = {ch.name for ch in group.channels}
    out: list[tuple[str, object]] = []
    for j, ch in enumerate(group.channels):
        if ch.channel_type in (v4c.CHANNEL_TYPE_MASTER, v4c.CHANNEL_TYPE_VIRTUAL_MASTER):
            continue
        signal = mdf.get(group=index, index=j)
        samples = signal.samples
        if samples.dtype.names:
            for field in samples.dtype.names:
                if field in names and field != ch.name:
                    continue
                base = ch.name if field == ch.name else f"{ch.name}.{field}"
                flat = samples[field].reshape(len(samples), -1)
                out += (
                    [(base, flat[:, 0])]
                    if samples[field].ndim == 1
                    else [(f"{base}.{k}", flat[:, k]) for k in range(flat.shape[1])]
                )
        elif ch.data_type == v4c.DATA_TYPE_STRING_UTF_16_BE:
            # asammdf hands UTF-16 BE strings back undecoded: decode them here
            out.append((ch.name, [bytes(v).decode("utf-16-be").split("\x00")[0] for v in samples]))
        elif ch.data_type in (v4c.DATA_TYPE_STRING_UTF_8, v4c.DATA_TYPE_STRING_LATIN_1):
            out.append((ch.name, [bytes(v).decode("latin-1").split("\x00")[0] for v in samples]))
        elif samples.dtype.kind == "S":
            raw = mdf.get(group=index, index=j, raw=True).samples
            out += [(ch.name, raw), (f"{ch.name}.text", [bytes(v).decode() for v in samples])]
        elif samples.ndim > 1:
            flat = samples.reshape(len(samples), -1)
            out += [(f"{ch.name}.{k}", flat[:, k]) for k in range(flat.shape[1])]
        else:
            out.append((ch.name, samples))
    used = {"time_ns"}
    return [(unique(name, used), values) for name, values in out]


@needs_real
@pytest.mark.parametrize("path", MDF_FILES, ids=lambda p: p.name)
def test_real_file_matches_asammdf(path: Path) -> None:
    streams, ctx = read_all(path, chunk_rows=500)
    mdf = MDF(path)
    try:
        used: set[str] = {"can_raw"}
        expected_streams = []
        start = int(mdf.header.abs_time)
        for index, group in enumerate(mdf.groups):
            if group.channel_group.cycles_nr == 0:
                continue
            name = unique(group_name(group, index), used)
            expected_streams.append(name)
            table = streams[name]
            master = mdf.get_master(index)
            assert table.num_rows == group.channel_group.cycles_nr == len(master)
            expected_ns = start + np.rint(master * 1e9).astype(np.int64)
            assert table.column("time_ns").to_numpy().tolist() == expected_ns.tolist()
            expected = _expected_columns(mdf, index)
            assert table.schema.names[1:] == [name for name, _ in expected]
            for column, values in expected:
                if isinstance(values, list):
                    assert table.column(column).to_pylist() == values, column
                else:
                    _equal(table.column(column), values)
                assert SOURCE_CHANNEL_KEY in table.schema.field(column).metadata
        assert sorted(streams) == sorted(expected_streams)
    finally:
        mdf.close()
    assert all("local time" in n.message for n in ctx.notices)


@needs_real
def test_real_names_units_and_conversions() -> None:
    demo, _ = read_all(REAL / "mdf4" / "asammdf" / "ASAP2_Demo_V171.mf4")
    engine = demo["Engine_1"]
    assert engine.schema.field("ASAM.M.SCALAR.UBYTE.HYPERBOLIC").metadata[UNIT_KEY] == b"km/h"
    text = engine.column("ASAM.M.SCALAR.UBYTE.VTAB_RANGE_DEFAULT_VALUE.text").to_pylist()
    assert "out of range value" in text
    assert engine.schema.metadata[TIME_REFERENCE_KEY] == b"unix"
    arrays, _ = read_all(
        REAL / "mdf4" / "openatfx-asam-examples" / "arrays" / "simple" / "Vector_MeasurementArrays.mf4"
    )
    assert "5000 ms" in arrays and "5000 ms_2" in arrays and "MeasurementStart" in arrays
    kf2 = arrays["5000 ms"]
    assert kf2.column("KF2.9").to_pylist() == kf2.column("KF2[1][1]").to_pylist()
    strings = REAL / "mdf4" / "openatfx-asam-examples" / "datatypes" / "string_types"
    be, _ = read_all(strings / "Vector_FixedLengthStringUTF16_BE.mf4")
    utf8, _ = read_all(strings / "Vector_FixedLengthStringUTF8.mf4")
    assert be["group_0"].column("Data channel").to_pylist()[:3] == ["zero", "one", "two"]
    assert (
        be["group_0"].column("Data channel").to_pylist() == utf8["group_0"].column("Data channel").to_pylist()
    )
    _, ctx = read_all(REAL / "mdf4" / "asammdf" / "test_metadata.mf4")
    assert any("local time" in n.message for n in ctx.notices)


def _bus_reference(path: Path) -> tuple[int, list[int], list[bytes]]:
    """Frame count, and IDs and payloads of the first CAN data-frame group, straight from asammdf."""
    mdf = MDF(path)
    try:
        total, ids, payloads = 0, [], []
        for index, group in enumerate(mdf.groups):
            names = [ch.name for ch in group.channels]
            if group.channel_group.cycles_nr and any(n.startswith("CAN_") and "." in n for n in names):
                total += group.channel_group.cycles_nr
                if not ids and "CAN_DataFrame.ID" in names:
                    ident = mdf.get("CAN_DataFrame.ID", group=index).samples
                    data = mdf.get("CAN_DataFrame.DataBytes", group=index).samples
                    length = mdf.get("CAN_DataFrame.DataLength", group=index).samples.astype(int)
                    ids = (ident.astype(np.int64) & 0x1FFFFFFF).tolist()
                    payloads = [bytes(row[:n]) for row, n in zip(data, length, strict=True)]
        return total, ids, payloads
    finally:
        mdf.close()


@pytest.mark.skipif(not BUS_FILES, reason=f"real data folder {REAL} is absent")
@pytest.mark.parametrize("path", BUS_FILES, ids=lambda p: p.name)
def test_bus_logging_gives_can_raw(path: Path) -> None:
    streams, ctx = read_all(path, chunk_rows=50_000)
    assert list(streams) == ["can_raw"]
    frames = streams["can_raw"]
    assert frames.schema.equals(CAN_RAW_SCHEMA, check_metadata=True)
    total, ids, payloads = _bus_reference(path)
    assert frames.num_rows == total
    times = frames.column("time_ns").to_numpy()
    assert np.all(np.diff(times) >= 0)
    got = Counter(
        zip(frames.column("arbitration_id").to_pylist(), frames.column("data").to_pylist(), strict=True)
    )
    expected = Counter(zip(ids, payloads, strict=True))
    assert ids and not expected - got
    ext = frames.column("is_extended").to_numpy(zero_copy_only=False)
    arb = frames.column("arbitration_id").to_numpy()
    assert np.all(arb[~ext] <= 0x7FF) and np.all(arb <= 0x1FFFFFFF)
    lengths = np.array([len(d) for d in frames.column("data").to_pylist()])
    assert np.all(lengths <= 64)
    assert not ctx.notices


@pytest.mark.skipif(not J1939_DBC.is_file(), reason=f"real data folder {REAL} is absent")
def test_bus_logging_decoded_with_dbc() -> None:
    path = REAL / "mf4_bus" / "css-api-examples" / "FCBF0606" / "00003482" / "00000001-60B621D9.MF4"
    streams, _ = read_all(path, dbc_paths=(J1939_DBC,))
    assert "can_raw" in streams
    decoded = [name for name in streams if name != "can_raw"]
    assert decoded
    for name in decoded:
        table = streams[name]
        assert table.num_rows > 0 and table.schema.names[0] == "time_ns"
        assert set(table.column("time_ns").to_pylist()) <= set(
            streams["can_raw"].column("time_ns").to_pylist()
        )


def _write(path: Path, local_time: bool = False) -> Path:
    t = np.arange(50) * 0.01
    pair = np.zeros(50, dtype=[("pair", "<f8", (2,))])
    pair["pair"] = np.arange(100.0).reshape(50, 2)
    mdf = MDF(version="4.10")
    mdf.header.abs_time = START_NS
    mdf.header.time_flags = 1 if local_time else 2
    mdf.append(
        [
            Signal(np.sin(t), t, name="speed", unit="km/h"),
            Signal(np.arange(50, dtype=np.int16), t, name="speed"),
            Signal(pair, t, name="pair"),
            Signal(np.arange(100, dtype=np.uint8).reshape(50, 2), t, name="bytes"),
        ],
        acq_name="DAQ",
    )
    mdf.append([Signal(np.cos(t[:10]), t[:10], name="other")], acq_name="DAQ")
    mdf.save(path, overwrite=True)
    mdf.close()
    return path


def test_written_file_names_and_time(tmp_path: Path) -> None:
    path = _write(tmp_path / "w.mf4")
    streams, ctx = read_all(path, chunk_rows=7)
    assert sorted(streams) == ["DAQ", "DAQ_2"]
    daq = streams["DAQ"]
    assert daq.schema.names == [
        "time_ns",
        "speed",
        "speed_2",
        "pair.0",
        "pair.1",
        "pair[0]",
        "pair[1]",
        "bytes",
    ]
    assert daq.column("pair.1").to_pylist() == daq.column("pair[1]").to_pylist()
    assert daq.column("bytes").type == pa.binary()
    assert daq.column("bytes").to_pylist()[:2] == [b"\x00\x01", b"\x02\x03"]
    assert daq.schema.field("speed_2").metadata[SOURCE_CHANNEL_KEY] == b"speed"
    assert daq.schema.field("speed").metadata[UNIT_KEY] == b"km/h"
    assert daq.column("time_ns").to_numpy()[:3].tolist() == [
        START_NS,
        START_NS + 10_000_000,
        START_NS + 20_000_000,
    ]
    assert daq.column("pair.1").to_pylist()[:2] == [1.0, 3.0]
    assert streams["DAQ_2"].num_rows == 10
    assert not ctx.notices
    _, local_ctx = read_all(_write(tmp_path / "local.mf4", local_time=True))
    assert any("local time" in n.message for n in local_ctx.notices)


@pytest.fixture(scope="module")
def generated_mf4(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from pipeline.cli import main

    logdir = tmp_path_factory.mktemp("smoke")
    assert main(["generate", "--campaign", "smoke", str(logdir)]) == 0
    return next(logdir.glob("*/daq.mf4"))


def test_generated_campaign_mf4(generated_mf4: Path) -> None:
    streams, ctx = read_all(generated_mf4)
    mdf = MDF(generated_mf4)
    try:
        start = int(mdf.header.abs_time)
        assert list(streams) == ["DAQ"]
        table = streams["DAQ"]
        assert table.column("time_ns")[0].as_py() == start
        for name in table.schema.names[1:]:
            _equal(table.column(name), mdf.get(name).samples)
    finally:
        mdf.close()
    assert not ctx.notices


def test_truncated_and_flipped_files(generated_mf4: Path, tmp_path: Path) -> None:
    sources = [generated_mf4, *BUS_FILES[:1]]
    rng = random.Random(3)
    for source in sources:
        data = source.read_bytes()
        whole, _ = read_all(source)
        damaged = [data[: int(len(data) * f)] for f in (0.01, 0.2, 0.5, 0.7, 0.95)]
        for _ in range(6):
            copy = bytearray(data)
            for _ in range(10):
                copy[rng.randrange(len(copy))] ^= 0xFF
            damaged.append(bytes(copy))
        for k, blob in enumerate(damaged):
            path = tmp_path / f"{source.stem}_{k}{source.suffix}"
            path.write_bytes(blob)
            try:
                streams, _ = read_all(path)
            except IngestError as exc:
                assert exc.path == path and exc.reader == "mdf"
                continue
            for name, table in streams.items():
                assert name in whole
                assert table.num_rows <= whole[name].num_rows


def test_truncated_bus_log_keeps_a_prefix(tmp_path: Path) -> None:
    if not BUS_FILES:
        pytest.skip(f"real data folder {REAL} is absent")
    source = REAL / "mf4_bus" / "css-api-examples" / "17BD1DB7" / "00000006" / "00000170.MF4"
    whole, _ = read_all(source)
    data = source.read_bytes()
    for cut in (8_000, 40_000, 55_888, 79_041):
        path = tmp_path / f"cut{cut}.MF4"
        path.write_bytes(data[:cut])
        streams, ctx = read_all(path)
        frames = streams["can_raw"]
        assert 0 < frames.num_rows < whole["can_raw"].num_rows
        assert (
            frames.column("time_ns").to_pylist()
            == whole["can_raw"].column("time_ns").to_pylist()[: frames.num_rows]
        )
        if cut in (55_888, 79_041):
            assert any("kept" in n.message for n in ctx.notices)


def test_can_read_by_content(tmp_path: Path, generated_mf4: Path) -> None:
    assert READER.can_read(generated_mf4)
    unfinished = tmp_path / "x.MF4"
    unfinished.write_bytes(b"UnFinMF 4.11    " + bytes(48))
    assert READER.can_read(unfinished)
    other = tmp_path / "y.mf4"
    other.write_bytes(b"TDSm....")
    assert not READER.can_read(other)
