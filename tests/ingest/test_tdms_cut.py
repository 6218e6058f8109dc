"""TDMS files cut inside their last segment: what lies whole is kept (at least what npTDMS itself
reads), per channel equal to the first rows of the intact file, and one notice tells rows kept of
rows promised. Real files of npTDMS and files written with npTDMS's ``TdmsWriter`` (rearranged
into interleaved, multi-chunk, metadata-less and size-less segments where npTDMS cannot write them)."""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from nptdms import ChannelObject, GroupObject, RootObject, TdmsFile, TdmsWriter

from datasets.writers.daq import tdms_timestamp
from ingest.errors import TruncatedFile
from ingest.model import SOURCE_CHANNEL_KEY, ReadContext
from ingest.readers.tdms import READER
from ingest.readers.tdms_layout import TOC_INTERLEAVED, TOC_RAW_DATA, read_segments

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real" / "tdms" / "npTDMS"
REAL_FILES = sorted(REAL.glob("*.tdms")) if REAL.is_dir() else []
needs_real = pytest.mark.skipif(not REAL_FILES, reason=f"real data folder {REAL} is absent")
T0_NS = 1_700_000_000_000_000_000


@dataclass(frozen=True)
class Column:
    """One channel as ingested: its stream's ``time_ns``, its values and the stream's time basis;
    ``is_time``: the channel is the stream's time (a TDMS timestamp channel), not a column."""

    times: np.ndarray
    values: np.ndarray
    basis: bytes
    is_time: bool = False


Channels = dict[str, Column]


def read_channels(path: Path, **ctx_args: object) -> tuple[Channels, ReadContext, dict[str, pa.Table]]:
    """Our reader: ``group/channel`` -> :class:`Column`, from whichever stream of the group holds it."""
    ctx = ReadContext(**ctx_args)
    tables: dict[str, list[pa.Table]] = {}
    for chunk in READER.read(path, ctx):
        tables.setdefault(chunk.stream, []).append(chunk.table)
    streams = {name: pa.concat_tables(parts) for name, parts in tables.items()}
    channels: Channels = {}
    for name, table in streams.items():
        group = name.split("@")[0]
        times = table.column("time_ns").to_numpy()
        basis = table.schema.metadata[b"time_basis"]
        for column in table.schema.names[1:]:
            key = f"{group}/{column}"
            assert key not in channels, f"{key} is in two streams"
            channels[key] = Column(times, table.column(column).to_numpy(zero_copy_only=False), basis)
        if basis == b"time_channel":
            timer = table.schema.field("time_ns").metadata[SOURCE_CHANNEL_KEY].decode()
            channels[f"{group}/{timer}"] = Column(times, times, basis, is_time=True)
    return channels, ctx, streams


def nptdms_counts(path: Path) -> dict[str, int]:
    """What npTDMS itself reads of a cut file, ``group/channel`` -> samples ({} when it cannot)."""
    try:
        tdms = TdmsFile.read(path)
    except Exception:  # npTDMS raises EOFError, ValueError, struct.error ... on cut files
        return {}
    return {f"{g.name}/{c.name}": len(c) for g in tdms.groups() for c in g.channels()}


def check_cuts(intact: Path, tmp: Path, cuts: list[int]) -> list[dict[str, int]]:
    """Cut ``intact`` at each length; per cut the rows kept per channel (checked against npTDMS and
    against the intact file's first rows); {} where the reader raised :class:`TruncatedFile`."""
    reference, _, _ = read_channels(intact)
    data = intact.read_bytes()
    boundaries = {s.position for s in read_segments(intact, len(data))} | {len(data)}
    results = []
    for cut in cuts:
        copy = tmp / f"{intact.stem}-{cut}.tdms"
        copy.write_bytes(data[:cut])
        theirs = nptdms_counts(copy)
        try:
            ours, ctx, _ = read_channels(copy)
        except TruncatedFile as exc:
            assert exc.path == copy and exc.reader == "tdms"
            assert not any(theirs.values()), (cut, theirs)
            results.append({})
            continue
        for key, count in theirs.items():
            if not (key in ours and ours[key].is_time):
                assert (key in ours and len(ours[key].values) >= count) or count == 0, (cut, key)
        for key, got in ours.items():
            ref = reference[key]
            n = len(got.values)
            assert 0 < n <= len(ref.values), (cut, key)
            np.testing.assert_array_equal(got.values, ref.values[:n], err_msg=f"{cut} {key}")
            if got.basis == ref.basis:  # the timing properties may sit in a segment cut off
                np.testing.assert_array_equal(got.times, ref.times[:n], err_msg=f"{cut} {key}")
        cut_notes = [n for n in ctx.notices if "incomplete" in n.message or "lead-in of" in n.message]
        assert len(cut_notes) == (0 if cut in boundaries else 1), (cut, ctx.notices)
        results.append({key: len(got.values) for key, got in ours.items() if not got.is_time})
    return results


def twentieths(path: Path) -> list[int]:
    size = path.stat().st_size
    return [size * k // 20 for k in range(1, 20)] + [size - 1]


def lead_in(data: bytes, at: int = 0) -> tuple[int, int, int]:
    """(ToC, next segment offset, raw data offset) of the little-endian lead-in at ``at``."""
    toc, _version, next_offset, raw_offset = struct.unpack_from("<iiQQ", data, at + 4)
    return toc, next_offset, raw_offset


def write(path: Path, *segments: list[object]) -> Path:
    with TdmsWriter(path) as writer:
        for objects in segments:
            writer.write_segment(objects)
    return path


def waveform(rate_hz: float) -> dict[str, object]:
    return {"wf_start_time": tdms_timestamp(T0_NS), "wf_increment": 1.0 / rate_hz, "unit_string": "V"}


DAQ_TYPES = (np.float64, np.float32, np.int16, np.int32, np.uint8, np.float64)


def daq_file(path: Path, rows: int = 5000, channels: int = 12, offset: int = 0) -> Path:
    """The issue's file: one segment, ``channels`` waveform channels of ``rows`` samples, mixed types."""
    objects: list[object] = [RootObject({"name": "daq"}), GroupObject("DAQ")]
    for i in range(channels):
        values = (np.arange(rows) * (i + 1) + offset) % 250
        props = waveform(1000.0) if offset == 0 else None
        objects.append(ChannelObject("DAQ", f"c{i}", values.astype(DAQ_TYPES[i % len(DAQ_TYPES)]), props))
    return write(path, objects)


def expected_contiguous(path: Path, cut: int) -> list[int]:
    """Rows of each channel of a one-segment, one-chunk contiguous file that lie whole in ``cut`` bytes,
    counted from the channels' value sizes in file order."""
    tdms = TdmsFile.read(path)
    _, _, raw_offset = lead_in(path.read_bytes())
    present = cut - 28 - raw_offset
    kept = []
    for channel in tdms["DAQ"].channels():
        size = channel.data_type.size
        kept.append(int(np.clip(present // size, 0, len(channel))))
        present = max(0, present - len(channel) * size)
    return kept


def test_the_issue_file_cut_to_a_third(tmp_path: Path) -> None:
    intact = daq_file(tmp_path / "daq.tdms")
    data = intact.read_bytes()
    _, next_offset, raw_offset = lead_in(data)
    cut = len(data) // 3
    (kept,) = check_cuts(intact, tmp_path, [cut])
    expected = expected_contiguous(intact, cut)
    assert [kept.get(f"DAQ/c{i}", 0) for i in range(12)] == expected
    assert expected[:3] == [5000] * 3 and 0 < expected[3] < 5000 and expected[4:] == [0] * 8
    assert kept == {k: v for k, v in nptdms_counts(tmp_path / f"daq-{cut}.tdms").items() if v}
    _, ctx, streams = read_channels(tmp_path / f"daq-{cut}.tdms")
    assert streams["DAQ"].num_rows == 5000 and len(streams) == 2
    assert f"DAQ@{expected[3]}samples" in streams
    notice = ctx.notices[0]
    present, promised = cut - 28 - raw_offset, next_offset - raw_offset
    total = sum(expected)
    assert notice.message == (
        f"segment 1 of 1 incomplete ({present:,} of {promised:,} bytes of raw data): kept {total} of 60000 "
        f"values of 12 channels, {60000 - total} lost: 5000 of 5000 rows of DAQ/c0, DAQ/c1, DAQ/c2; "
        f"{expected[3]} of 5000 rows of DAQ/c3; 0 of 5000 rows of DAQ/c4, DAQ/c5 … DAQ/c11 (8 channels)"
    )


def test_contiguous_multi_group_file_cut_at_every_twentieth(tmp_path: Path) -> None:
    """Three segments, two groups, a string channel, a second rate, a channel missing from a segment."""
    segments = []
    for s in range(3):
        fast = np.arange(s * 400, (s + 1) * 400, dtype=np.float64)
        objects: list[object] = [RootObject(), GroupObject("A"), GroupObject("B")]
        objects += [
            ChannelObject("A", "fast", fast, waveform(1000.0) if s == 0 else None),
            ChannelObject("A", "fast_i", fast.astype(np.int32), waveform(1000.0) if s == 0 else None),
            ChannelObject("A", "slow", fast[::10].astype(np.float32), waveform(100.0) if s == 0 else None),
            ChannelObject("B", "label", np.array([f"s{s}-{i}" for i in range(30)])),
            ChannelObject("B", "count", np.arange(30, dtype=np.int16) + 30 * s),
        ]
        if s != 1:
            objects.append(ChannelObject("B", "sometimes", np.full(30, s, dtype=np.uint8)))
        segments.append(objects)
    intact = write(tmp_path / "multi.tdms", *segments)
    results = check_cuts(intact, tmp_path, twentieths(intact))
    assert sum(1 for r in results if r) >= 17
    assert max(r.get("A/fast", 0) for r in results) > 800  # recovered inside the last segment


def interleave(source: Path, target: Path) -> Path:
    """``source`` (one segment of equal-length fixed-size channels) with its raw data interleaved."""
    data = source.read_bytes()
    toc, _, raw_offset = lead_in(data)
    start = 28 + raw_offset
    channels = [c for g in TdmsFile.read(source).groups() for c in g.channels()]
    rows = len(channels[0])
    columns, pos = [], start
    for channel in channels:
        width = channel.data_type.size
        columns.append(np.frombuffer(data, np.uint8, rows * width, pos).reshape(rows, width))
        pos += rows * width
    assert pos == len(data)
    body = np.hstack(columns).tobytes()
    target.write_bytes(data[:4] + struct.pack("<i", toc | TOC_INTERLEAVED) + data[8:start] + body)
    return target


def test_interleaved_file_keeps_the_complete_rows(tmp_path: Path) -> None:
    contiguous = daq_file(tmp_path / "contiguous.tdms", rows=3000, channels=6)
    intact = interleave(contiguous, tmp_path / "interleaved.tdms")
    written = TdmsFile.read(contiguous)["DAQ"]
    for channel in TdmsFile.read(intact)["DAQ"].channels():
        np.testing.assert_array_equal(channel[:], written[channel.name][:])
    data = intact.read_bytes()
    _, _, raw_offset = lead_in(data)
    row_bytes = sum(c.data_type.size for c in written.channels())
    cuts = twentieths(intact)
    for cut, kept in zip(cuts, check_cuts(intact, tmp_path, cuts), strict=True):
        rows = min(3000, max(0, (cut - 28 - raw_offset) // row_bytes))
        assert kept == ({f"DAQ/c{i}": rows for i in range(6)} if rows else {}), cut


def repeat_chunks(sources: list[Path], target: Path) -> Path:
    """One segment whose raw data is the chunks of one-segment files with equal metadata."""
    first = sources[0].read_bytes()
    _, _, raw_offset = lead_in(first)
    start = 28 + raw_offset
    parts = [p.read_bytes() for p in sources]
    assert all(p[28:start] == first[28:start] for p in parts)
    body = b"".join(p[start:] for p in parts)
    lead = first[:12] + struct.pack("<QQ", raw_offset + len(body), raw_offset)
    target.write_bytes(lead + first[28:start] + body)
    return target


def test_multi_chunk_segment_keeps_whole_chunks_and_the_cut_one(tmp_path: Path) -> None:
    sources = [daq_file(tmp_path / f"part{k}.tdms", rows=500, channels=4, offset=k * 7 + 1) for k in range(3)]
    intact = repeat_chunks(sources, tmp_path / "chunks.tdms")
    tdms = TdmsFile.read(intact)
    assert len(tdms["DAQ"]["c0"]) == 1500
    np.testing.assert_array_equal(tdms["DAQ"]["c1"][500:1000], TdmsFile.read(sources[1])["DAQ"]["c1"][:])
    data = intact.read_bytes()
    _, _, raw_offset = lead_in(data)
    chunk = (len(data) - 28 - raw_offset) // 3
    cut = 28 + raw_offset + 2 * chunk + 500 * 8 + 123 * 4  # c0 whole in chunk 3, 123 values of c1
    (kept,) = check_cuts(intact, tmp_path, [cut])
    assert kept == {"DAQ/c0": 1500, "DAQ/c1": 1123, "DAQ/c2": 1000, "DAQ/c3": 1000}
    check_cuts(intact, tmp_path, twentieths(intact))


def test_segment_without_metadata_and_unrecorded_size(tmp_path: Path) -> None:
    """A raw-data-only segment repeats the previous layout; LabVIEW stopped before writing its size."""
    first = daq_file(tmp_path / "first.tdms", rows=400, channels=3)
    second = daq_file(tmp_path / "second.tdms", rows=400, channels=3, offset=3)
    _, _, raw_offset = lead_in(second.read_bytes())
    chunk = second.read_bytes()[28 + raw_offset :]
    lead = b"TDSm" + struct.pack("<iiQQ", TOC_RAW_DATA, 4712, len(chunk), 0)
    intact = tmp_path / "reuse.tdms"
    intact.write_bytes(first.read_bytes() + lead + chunk)
    tdms = TdmsFile.read(intact)
    np.testing.assert_array_equal(tdms["DAQ"]["c2"][400:], TdmsFile.read(second)["DAQ"]["c2"][:])
    results = check_cuts(intact, tmp_path, twentieths(intact))
    assert max(r.get("DAQ/c0", 0) for r in results) == 800

    unknown = bytearray(intact.read_bytes())
    at = len(first.read_bytes())
    unknown[at + 12 : at + 20] = struct.pack("<Q", 0xFFFF_FFFF_FFFF_FFFF)
    cut = tmp_path / "unknown.tdms"
    cut.write_bytes(bytes(unknown[: at + 28 + 400 * 8 + 50 * 4]))
    channels, ctx, _ = read_channels(cut)
    assert {k: len(c.values) for k, c in channels.items()} == {"DAQ/c0": 800, "DAQ/c1": 450, "DAQ/c2": 400}
    notice = ctx.notices[0]
    assert "segment 2 of 2 incomplete (3,400 of" in notice.message
    assert "the lead-in records no segment size" in notice.message


def test_time_channel_times_only_its_complete_rows(tmp_path: Path) -> None:
    stamps = np.array([T0_NS + k * 1_000_000 for k in range(1000)], dtype="datetime64[ns]")
    x = np.arange(1000, dtype=np.float64)
    intact = write(tmp_path / "timed.tdms", [ChannelObject("G", "Time", stamps), ChannelObject("G", "x", x)])
    _, _, raw_offset = lead_in(intact.read_bytes())
    cut = 28 + raw_offset + 1000 * 16 + 640 * 8 + 3
    (kept,) = check_cuts(intact, tmp_path, [cut])
    assert kept == {"G/x": 640}
    _, ctx, streams = read_channels(tmp_path / f"timed-{cut}.tdms")
    assert list(streams) == ["G"] and streams["G"].schema.metadata[b"time_basis"] == b"time_channel"
    assert "kept 1280 of 2000 values of 2 channels, 720 lost: 640 of 1000 rows of G/Time, G/x" in (
        ctx.notices[0].message
    )


@needs_real
@pytest.mark.parametrize("path", REAL_FILES, ids=lambda p: p.name)
def test_real_files_cut_at_every_twentieth(path: Path, tmp_path: Path) -> None:
    results = check_cuts(path, tmp_path, twentieths(path))
    assert any(results)


@needs_real
def test_real_daqmx_file_keeps_the_complete_rows_of_its_cut_segment(tmp_path: Path) -> None:
    """raw1.tdms: 7 DAQmx channels of 2000 int16 samples interleaved in one 14-byte-wide buffer."""
    path = REAL / "raw1.tdms"
    data = path.read_bytes()
    segment = read_segments(path, len(data))[1]
    assert segment.chunk_bytes == 28_000 and segment.objects[0].widths == (14,)
    cut = segment.data_start + 14 * 777 + 9
    (kept,) = check_cuts(path, tmp_path, [cut])
    assert set(kept.values()) == {777} and len(kept) == 7
    _, ctx, _ = read_channels(tmp_path / f"raw1-{cut}.tdms")
    assert ctx.notices[0].message.startswith(
        f"segment 2 of 2 incomplete ({14 * 777 + 9:,} of 28,000 bytes of raw data): kept 5439 of 14000 values"
    )


def test_cut_file_with_nothing_whole_raises_naming_the_file(tmp_path: Path) -> None:
    intact = daq_file(tmp_path / "daq.tdms", rows=100, channels=3)
    _, _, raw_offset = lead_in(intact.read_bytes())
    for cut in (200, 28 + raw_offset + 7):
        copy = tmp_path / f"nothing{cut}.tdms"
        copy.write_bytes(intact.read_bytes()[:cut])
        with pytest.raises(TruncatedFile) as info:
            read_channels(copy)
        assert info.value.path == copy and "no rows could be read: segment 1 of 1 incomplete" in str(
            info.value
        )
        assert str(copy) in str(info.value)


def test_progress_is_reported_up_to_the_whole_file(tmp_path: Path) -> None:
    intact = daq_file(tmp_path / "daq.tdms", rows=5000, channels=4)
    fractions: list[float] = []
    read_channels(intact, chunk_rows=50, progress=fractions.append)
    assert fractions[-1] == 1.0 and fractions == sorted(fractions)
    assert 20 <= len(fractions) <= 102
