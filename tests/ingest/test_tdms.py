"""The TDMS reader against npTDMS ``TdmsFile.read``: real files, generated campaign, written files, damage."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from nptdms import ChannelObject, GroupObject, RootObject, TdmsFile, TdmsWriter
from nptdms.timestamp import TdmsTimestamp

from datasets.writers.daq import tdms_timestamp
from ingest.errors import CorruptRecord, IngestError, TruncatedFile
from ingest.model import SOURCE_CHANNEL_KEY, TIME_REFERENCE_KEY, UNIT_KEY, Chunk, ReadContext
from ingest.readers.tdms import READER, scan_segments, tdms_timestamp_ns, tdms_timestamps_ns

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real" / "tdms" / "npTDMS"
REAL_FILES = sorted(REAL.glob("*.tdms")) if REAL.is_dir() else []
needs_real = pytest.mark.skipif(not REAL_FILES, reason=f"real data folder {REAL} is absent")
T0_NS = 1_497_448_800_123_456_789


def read_all(path: Path, **ctx_args: object) -> tuple[dict[str, pa.Table], ReadContext]:
    """All chunks of a file, concatenated per stream (checking one schema per stream)."""
    ctx = ReadContext(**ctx_args)
    streams: dict[str, list[pa.Table]] = {}
    for chunk in READER.read(path, ctx):
        assert isinstance(chunk, Chunk)
        assert chunk.table.schema.names[0] == "time_ns"
        assert chunk.table.schema.field("time_ns").type == pa.int64()
        streams.setdefault(chunk.stream, []).append(chunk.table)
    for tables in streams.values():
        assert all(t.schema.equals(tables[0].schema, check_metadata=True) for t in tables)
    return {name: pa.concat_tables(tables) for name, tables in streams.items()}, ctx


@needs_real
@pytest.mark.parametrize("path", REAL_FILES, ids=lambda p: p.name)
def test_real_file_matches_nptdms(path: Path) -> None:
    reference = TdmsFile.read(path)
    streams, ctx = read_all(path, chunk_rows=700)
    assert sorted(streams) == sorted(g.name for g in reference.groups())
    for group in reference.groups():
        table = streams[group.name]
        assert table.schema.names[1:] == [ch.name for ch in group.channels()]
        for ch in group.channels():
            assert table.num_rows == len(ch)
            np.testing.assert_array_equal(table.column(ch.name).to_numpy(), ch[:])
            field = table.schema.field(ch.name)
            assert field.metadata[SOURCE_CHANNEL_KEY] == ch.name.encode()
            expected_unit = ch.properties.get("unit_string") or ch.properties.get("NI_UnitDescription") or ""
            assert field.metadata[UNIT_KEY] == expected_unit.encode()
    assert not ctx.notices


@needs_real
def test_real_waveform_times() -> None:
    raw = TdmsFile.read(REAL / "raw_timestamps.tdms", raw_timestamps=True)
    channel = raw["Untitled"]["Untitled"]
    start = channel.properties["wf_start_time"]
    streams, _ = read_all(REAL / "raw_timestamps.tdms")
    times = streams["Untitled"].column("time_ns").to_numpy()
    assert times[0] == int(start.as_datetime64("ns").astype(np.int64))
    assert np.all(np.diff(times) == 1_000_000)
    assert streams["Untitled"].schema.metadata[TIME_REFERENCE_KEY] == b"unix"
    big, _ = read_all(REAL / "big_endian.tdms")
    assert big["Measured Data"].schema.metadata[TIME_REFERENCE_KEY] == b"relative"
    assert big["Measured Data"].column("time_ns").to_numpy()[:3].tolist() == [0, 1_000_000, 2_000_000]


@needs_real
def test_daqmx_raw_data_is_scaled() -> None:
    reference = TdmsFile.read(REAL / "raw1.tdms")
    streams, _ = read_all(REAL / "raw1.tdms")
    first = reference["Layer Data"].channels()[0]
    raw = first.read_data(scaled=False)
    values = streams["Layer Data"].column(first.name).to_numpy()
    slope = first.properties["NI_Scale[1]_Linear_Slope"]
    np.testing.assert_allclose(values, next(iter(raw.values())) * slope)
    assert streams["Layer Data"].schema.field(first.name).metadata[UNIT_KEY] == b"Volts"


def test_timestamp_conversion_is_exact() -> None:
    for ns in (0, 1, T0_NS, 1_706_060_923_068_614_482, -5):
        stamp = tdms_timestamp(ns)
        assert tdms_timestamp_ns(stamp.seconds, stamp.second_fractions) == ns
        assert tdms_timestamp_ns(stamp.seconds, stamp.second_fractions) == int(
            stamp.as_datetime64("ns").astype(np.int64)
        )
    seconds = np.array([3_580_293_600, 3_788_905_723], dtype=np.int64)
    fractions = np.array([9_223_372_036, 1_265_713_805_430_620_160], dtype=np.uint64)
    expected = [tdms_timestamp_ns(s, f) for s, f in zip(seconds, fractions, strict=True)]
    assert tdms_timestamps_ns(seconds, fractions).tolist() == expected


@pytest.fixture(scope="module")
def smoke_campaign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from pipeline.cli import main

    logdir = tmp_path_factory.mktemp("smoke")
    assert main(["generate", "--campaign", "smoke", str(logdir)]) == 0
    return logdir


def test_generated_campaign_tdms(smoke_campaign: Path) -> None:
    files = sorted(smoke_campaign.glob("*/daq.tdms"))
    assert files
    for path in files:
        raw = TdmsFile.read(path, raw_timestamps=True)
        channel = raw["DAQ"].channels()[0]
        start, increment = channel.properties["wf_start_time"], channel.properties["wf_increment"]
        streams, ctx = read_all(path, chunk_rows=3000)
        assert list(streams) == ["DAQ"]
        table = streams["DAQ"]
        times = table.column("time_ns").to_numpy()
        assert times[0] == tdms_timestamp_ns(start.seconds, start.second_fractions)
        assert times[0] == int(start.as_datetime64("ns").astype(np.int64))
        assert np.all(np.diff(times) == round(increment * 1e9))
        assert table.num_rows == len(channel)
        assert table.schema.names[1:] == [ch.name for ch in raw["DAQ"].channels()]
        for ch in raw["DAQ"].channels():
            np.testing.assert_array_equal(table.column(ch.name).to_numpy(), ch[:])
        assert not ctx.notices


def _write(path: Path, segments: list[list[ChannelObject]]) -> Path:
    with TdmsWriter(path) as writer:
        for objects in segments:
            writer.write_segment(objects)
    return path


def _waveform(start_ns: int, rate_hz: float, unit: str = "V") -> dict[str, object]:
    return {"wf_start_time": tdms_timestamp(start_ns), "wf_increment": 1.0 / rate_hz, "unit_string": unit}


def _multi_segment_file(path: Path) -> Path:
    """Two groups; group A has channels at 1 kHz (two) and 100 Hz (one); three segments."""
    segments = []
    for s in range(3):
        first = s == 0
        fast = np.arange(s * 1000, (s + 1) * 1000, dtype=np.float64)
        slow = np.arange(s * 100, (s + 1) * 100, dtype=np.int32)
        segments.append(
            [
                RootObject({"name": "test"}) if first else RootObject(),
                GroupObject("A"),
                ChannelObject("A", "fast1", fast, _waveform(T0_NS, 1000.0) if first else None),
                ChannelObject("A", "fast2", -fast, _waveform(T0_NS, 1000.0, "m/s^2") if first else None),
                ChannelObject("A", "slow", slow, _waveform(T0_NS, 100.0, "counts") if first else None),
                ChannelObject("B", "label", np.array([f"s{s}-{i}" for i in range(10)])),
                ChannelObject("B", "value", np.full(10, s, dtype=np.int16)),
            ]
        )
    return _write(path, segments)


def test_groups_rates_segments_and_strings(tmp_path: Path) -> None:
    path = _multi_segment_file(tmp_path / "multi.tdms")
    streams, ctx = read_all(path, chunk_rows=256)
    assert sorted(streams) == ["A", "A@100Hz", "B"]
    a = streams["A"]
    assert a.schema.names == ["time_ns", "fast1", "fast2"]
    assert a.num_rows == 3000
    np.testing.assert_array_equal(a.column("fast1").to_numpy(), np.arange(3000.0))
    times = a.column("time_ns").to_numpy()
    assert times[0] == T0_NS and np.all(np.diff(times) == 1_000_000)
    assert a.schema.field("fast2").metadata[UNIT_KEY] == b"m/s^2"
    slow = streams["A@100Hz"]
    assert slow.schema.names == ["time_ns", "slow"]
    assert slow.column("slow").to_numpy().tolist() == list(range(300))
    assert np.all(np.diff(slow.column("time_ns").to_numpy()) == 10_000_000)
    b = streams["B"]
    assert b.schema.field("label").type == pa.string()
    assert b.column("label").to_pylist()[:2] == ["s0-0", "s0-1"]
    assert b.column("label").to_pylist()[-1] == "s2-9"
    assert b.schema.metadata[b"time_basis"] == b"sample_index"
    assert b.column("time_ns").to_numpy().tolist() == list(range(30))
    assert any("sample index" in n.message for n in ctx.notices)
    rated, ctx2 = read_all(path, options={"tdms": {"sample_rate_hz": 5.0}})
    assert rated["B"].schema.metadata[TIME_REFERENCE_KEY] == b"relative"
    assert rated["B"].column("time_ns").to_numpy()[:3].tolist() == [0, 200_000_000, 400_000_000]
    assert not ctx2.notices


def test_int16_with_ni_scaling_gives_scaled_values(tmp_path: Path) -> None:
    raw = np.array([-32768, -1, 0, 1, 1000, 32767], dtype=np.int16)
    props = {
        **_waveform(T0_NS, 10.0, "Pa"),
        "NI_Scaling_Status": "unscaled",
        "NI_Number_Of_Scales": 1,
        "NI_Scale[0]_Scale_Type": "Linear",
        "NI_Scale[0]_Linear_Slope": 0.5,
        "NI_Scale[0]_Linear_Y_Intercept": 3.0,
    }
    path = _write(tmp_path / "scaled.tdms", [[ChannelObject("G", "p", raw, props)]])
    streams, _ = read_all(path)
    values = streams["G"].column("p").to_numpy()
    np.testing.assert_array_equal(values, raw * 0.5 + 3.0)
    np.testing.assert_array_equal(values, TdmsFile.read(path)["G"]["p"][:])


def test_time_channel_is_used_as_time(tmp_path: Path) -> None:
    stamps = np.array([T0_NS + k * 2_500_000 for k in range(5)], dtype="datetime64[ns]")
    path = _write(
        tmp_path / "timed.tdms",
        [[ChannelObject("G", "Time", stamps), ChannelObject("G", "x", np.arange(5.0), {"unit_string": "V"})]],
    )
    streams, _ = read_all(path)
    table = streams["G"]
    assert table.schema.names == ["time_ns", "x"]
    assert table.schema.metadata[TIME_REFERENCE_KEY] == b"unix"
    in_file = TdmsFile.read(path, raw_timestamps=True)["G"]["Time"][:]
    exact = tdms_timestamps_ns(in_file.seconds, in_file.second_fractions)
    assert table.column("time_ns").to_numpy().tolist() == exact.tolist()
    # npTDMS's writer stores datetime64 values through a float, so the file is within 1 µs of them
    assert np.abs(exact - stamps.astype(np.int64)).max() < 1000


def test_truncated_copies_recover_or_raise(tmp_path: Path) -> None:
    path = _multi_segment_file(tmp_path / "whole.tdms")
    data = path.read_bytes()
    last_segment = scan_segments(path)
    assert last_segment.segments == 3 and last_segment.cut_at is None
    whole, _ = read_all(path)
    for cut in (10, 27, 300, len(data) // 2, len(data) - 500, len(data) - 40, len(data) - 1):
        copy = tmp_path / f"cut{cut}.tdms"
        copy.write_bytes(data[:cut])
        try:
            streams, ctx = read_all(copy)
        except TruncatedFile as exc:
            assert exc.path == copy and exc.reader == "tdms"
            assert cut < 1000
            continue
        (notice,) = [n for n in ctx.notices if "incomplete" in n.message]
        assert " lost: " in notice.message, cut
        assert 0 < streams["A"].num_rows <= whole["A"].num_rows
        assert streams["A"].num_rows < whole["A"].num_rows or cut > len(data) - 600
        kept = streams["A"].num_rows
        first = streams["A"].schema.names[1]
        expected = np.arange(float(kept)) * (1 if first == "fast1" else -1)
        np.testing.assert_array_equal(streams["A"].column(first).to_numpy(), expected)


def test_bad_tag_first_segment_raises_and_later_segment_recovers(tmp_path: Path) -> None:
    path = _multi_segment_file(tmp_path / "whole.tdms")
    data = bytearray(path.read_bytes())
    first = tmp_path / "bad0.tdms"
    first.write_bytes(b"XDSm" + bytes(data[4:]))
    with pytest.raises(CorruptRecord) as info:
        read_all(first)
    assert info.value.offset == 0 and info.value.path == first
    scan = scan_segments(path)
    second_at = bytes(data).index(b"TDSm", 4)
    data[second_at] = ord("X")
    later = tmp_path / "bad1.tdms"
    later.write_bytes(bytes(data))
    assert scan_segments(later).bad_tag_at == second_at
    streams, ctx = read_all(later)
    assert streams["A"].num_rows == 1000
    assert any(f"byte {second_at}" in n.message for n in ctx.notices)
    assert scan.segments == 3


def test_flipped_bytes_never_escape_as_bare_errors(tmp_path: Path) -> None:
    path = _multi_segment_file(tmp_path / "whole.tdms")
    data = path.read_bytes()
    rng = random.Random(7)
    outcomes = set()
    for k in range(40):
        damaged = bytearray(data)
        for _ in range(6):
            damaged[rng.randrange(len(damaged))] ^= 1 << rng.randrange(8)
        copy = tmp_path / f"flip{k}.tdms"
        copy.write_bytes(bytes(damaged))
        try:
            read_all(copy)
            outcomes.add("read")
        except IngestError as exc:
            assert exc.path == copy and exc.reader == "tdms"
            outcomes.add(type(exc).__name__)
    assert outcomes


def test_can_read_by_content(tmp_path: Path) -> None:
    good = _write(tmp_path / "x.tdms", [[ChannelObject("G", "c", np.arange(3.0))]])
    assert READER.can_read(good)
    other = tmp_path / "y.tdms"
    other.write_bytes(b"MDF     4.10")
    assert not READER.can_read(other)
    assert not READER.can_read(tmp_path / "missing.tdms")
    assert READER.suffixes == (".tdms",)
    assert isinstance(tdms_timestamp(0), TdmsTimestamp)
