"""The DAQ readers (MDF4, TDMS, CSV) count what they lose: one :class:`~ingest.model.Loss` per stream
that lost rows (CAN frames for bus logging), kept against what the file's own headers announce, and
none for an intact file; a size field of the file that cannot be true is a clean error or a counted
loss, never an allocation sized by it.

Files are real ones (``../shared/data/real/``) or written here with the reference libraries (npTDMS,
asammdf, the csv module), then cut or byte-flipped; the counts the reader must give are worked out in
the test from the intact file (read with the reference library) and the damage done.
"""

from __future__ import annotations

import csv
import struct
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from asammdf import MDF, Signal
from nptdms import ChannelObject, GroupObject, RootObject, TdmsFile, TdmsWriter
from real_files import REAL

from ingest.errors import CorruptRecord
from ingest.model import Loss, ReadContext
from ingest.readers import csv_text, mdf, tdms
from ingest.readers.tdms_layout import read_segments

TDMS_REAL = sorted((REAL / "tdms" / "npTDMS").glob("*.tdms"))
MDF_REAL = sorted(p for p in (REAL / "mdf4").rglob("*") if p.suffix.lower() == ".mf4")
BUS_REAL = sorted((REAL / "mf4_bus").rglob("*.MF4"))
CANEDGE = REAL / "mf4_bus" / "css-api-examples" / "17BD1DB7" / "00000006" / "00000170.MF4"
DATALIST = (
    REAL / "mdf4" / "openatfx-asam-examples" / "compressed_data" / "datalist" / "Vector_DataList_Deflate.mf4"
)
SINGLE_DZ = (
    REAL / "mdf4" / "openatfx-asam-examples" / "compressed_data" / "simple" / "Vector_SingleDZ_Deflate.mf4"
)
needs_real = pytest.mark.skipif(
    not TDMS_REAL or not CANEDGE.exists(), reason=f"real data folder {REAL} is absent"
)
MiB = 1 << 20


def read(module: object, path: Path) -> tuple[dict[str, pa.Table], ReadContext]:
    """Every stream of ``path`` read with ``module.READER``, and the context with its notices."""
    ctx = ReadContext(chunk_rows=1000)
    parts: dict[str, list[pa.Table]] = {}
    for chunk in module.READER.read(path, ctx):  # type: ignore[attr-defined]
        parts.setdefault(chunk.stream, []).append(chunk.table)
    return {name: pa.concat_tables(tables) for name, tables in parts.items()}, ctx


def losses(ctx: ReadContext) -> dict[str, Loss]:
    """The losses of the notices, by stream (a stream never has two)."""
    found = [n.loss for n in ctx.notices if n.loss is not None]
    by_stream = {loss.stream: loss for loss in found}
    assert len(by_stream) == len(found), found
    return by_stream


def flip(source: Path, target: Path, at: int, mask: int = 0xFF) -> Path:
    data = bytearray(source.read_bytes())
    data[at] ^= mask
    target.write_bytes(bytes(data))
    return target


# ---------------------------------------------------------------------------------------------- TDMS


def write_daq_tdms(path: Path, rows_per_segment: int = 5000, segments: int = 2) -> Path:
    """Four waveform channels of mixed types written segment by segment as LabVIEW streams them:
    properties (with ``wf_samples`` = all samples) with the first segment only."""
    total = rows_per_segment * segments
    types = (np.float64, np.float64, np.int16, np.float32)
    with TdmsWriter(path) as writer:
        for s in range(segments):
            objects: list[object] = [RootObject(), GroupObject("DAQ")] if s == 0 else []
            for i, dtype in enumerate(types):
                values = (
                    np.arange(s * rows_per_segment, (s + 1) * rows_per_segment) * (i + 1) % 1000
                ).astype(dtype)
                props = {"wf_increment": 0.001, "wf_samples": total, "unit_string": "V"} if s == 0 else None
                objects.append(ChannelObject("DAQ", f"c{i}", values, props))
            writer.write_segment(objects)
    return path


def first_segment_kept(path: Path, cut: int) -> list[int]:
    """Values of each channel lying whole in the first ``cut`` bytes when the cut is inside the raw
    data of segment 1 (contiguous: the channels one after the other), from the lead-in and the sizes."""
    data = path.read_bytes()
    raw_offset = struct.unpack_from("<Q", data, 20)[0]
    present = cut - 28 - raw_offset
    first = TdmsFile.read(path)
    kept = []
    for channel in first["DAQ"].channels():
        size = channel.data_type.size
        kept.append(int(np.clip(present // size, 0, 5000)))
        present = max(0, present - 5000 * size)
    return kept


def test_tdms_cut_in_half_counts_each_stream_against_the_whole_file(tmp_path: Path) -> None:
    """The issue's case: a 50 % cut of a two-segment file ends inside the last channel of segment 1;
    every stream is counted against the 10,000 rows ``wf_samples`` announces (the note said 5,000)."""
    intact = write_daq_tdms(tmp_path / "daq.tdms")
    total = len(TdmsFile.read(intact)["DAQ"]["c0"])
    assert total == 10_000
    cut = tmp_path / "cut" / "daq.tdms"
    cut.parent.mkdir()
    size = intact.stat().st_size
    cut.write_bytes(intact.read_bytes()[: size // 2])
    kept = first_segment_kept(intact, size // 2)
    assert kept[:3] == [5000] * 3 and 0 < kept[3] < 5000

    streams, ctx = read(tdms, cut)
    partial = f"DAQ@{kept[3]}samples"
    assert {name: t.num_rows for name, t in streams.items()} == {"DAQ": 5000, partial: kept[3]}
    assert losses(ctx) == {
        "DAQ": Loss("rows", 5000, total, "DAQ"),
        partial: Loss("rows", kept[3], total, partial),
    }
    assert "wf_samples announces up to 10000 rows" in ctx.notices[0].message


def test_tdms_cut_before_the_last_channels_counts_the_channels_left_out(tmp_path: Path) -> None:
    """A cut inside c1 of segment 1 of 3 (segments of 5,000 rows): c2 and c3 have no complete value and
    are left out, each counted 0 of 15,000."""
    intact = write_daq_tdms(tmp_path / "daq.tdms", segments=3)
    raw_offset = struct.unpack_from("<Q", intact.read_bytes(), 20)[0]
    at = 28 + raw_offset + 5000 * 8 + 1234 * 8 + 3
    cut = tmp_path / "cut" / "daq.tdms"
    cut.parent.mkdir()
    cut.write_bytes(intact.read_bytes()[:at])
    assert first_segment_kept(intact, at) == [5000, 1234, 0, 0]
    _, ctx = read(tdms, cut)
    assert losses(ctx) == {
        "DAQ": Loss("rows", 5000, 15_000, "DAQ"),
        "DAQ@1234samples": Loss("rows", 1234, 15_000, "DAQ@1234samples"),
        "DAQ/c2": Loss("rows", 0, 15_000, "DAQ/c2"),
        "DAQ/c3": Loss("rows", 0, 15_000, "DAQ/c3"),
    }


def test_tdms_intact_and_boundary_files_give_no_loss(tmp_path: Path) -> None:
    intact = write_daq_tdms(tmp_path / "daq.tdms", rows_per_segment=1000, segments=3)
    _, ctx = read(tdms, intact)
    assert not ctx.notices


def test_tdms_bad_tag_counts_the_segments_after_it(tmp_path: Path) -> None:
    """A flipped tag of segment 2 of 3: segment 1 is kept; the segments after the tag still form a
    clean chain to the end of the file, so the loss is counted in rows against all three."""
    intact = write_daq_tdms(tmp_path / "daq.tdms", rows_per_segment=1000, segments=3)
    second = [s.position for s in read_segments(intact, intact.stat().st_size)][1]
    damaged = flip(intact, tmp_path / "tag.tdms", second + 1)
    streams, ctx = read(tdms, damaged)
    assert streams["DAQ"].num_rows == 1000
    assert losses(ctx) == {"DAQ": Loss("rows", 1000, 3000, "DAQ")}
    assert f"segment lead-in at byte {second} has a bad tag" in ctx.notices[0].message


def test_tdms_damaged_segment_size_keeps_the_segments_before_it(tmp_path: Path) -> None:
    """Segment 2's next-segment offset flipped to 2^40 + its value: not a whole number of chunks, past
    the end of the file: its lead-in is damaged, not the file cut (which would read the segments after
    it as data of segment 2); segment 1 is kept and the loss counted."""
    intact = write_daq_tdms(tmp_path / "daq.tdms", rows_per_segment=1000, segments=3)
    second = read_segments(intact, intact.stat().st_size)[1].position
    damaged = flip(intact, tmp_path / "size.tdms", second + 12 + 5, 0x01)
    streams, ctx = read(tdms, damaged)
    assert {name: t.num_rows for name, t in streams.items()} == {"DAQ": 1000}
    assert losses(ctx) == {"DAQ": Loss("rows", 1000, 3000, "DAQ")}
    assert "not a whole number of its" in ctx.notices[0].message


def test_tdms_damaged_first_segment_size_is_a_clean_error_at_its_offset(tmp_path: Path) -> None:
    intact = write_daq_tdms(tmp_path / "daq.tdms", rows_per_segment=1000, segments=3)
    damaged = flip(intact, tmp_path / "size.tdms", 12 + 4, 0x10)
    tracemalloc.start()
    with pytest.raises(CorruptRecord) as info:
        read(tdms, damaged)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert info.value.path == damaged and info.value.reader == "tdms" and info.value.offset == 12
    assert peak < 64 * MiB


def test_tdms_object_path_damaged_in_a_later_segment_is_a_counted_loss(tmp_path: Path) -> None:
    """A flipped byte in the path of c1 in segment 2's metadata: npTDMS files the segment's values of
    c1 under a path that is no channel and drops them; the segments' headers still count them."""
    intact = write_daq_tdms(tmp_path / "daq.tdms", rows_per_segment=1000, segments=2)
    data = intact.read_bytes()
    second = read_segments(intact, len(data))[1].position
    at = data.index(b"/'DAQ'/'c1'", second) + len("/'DAQ'/'c1")
    damaged = flip(intact, tmp_path / "path.tdms", at, ord("'") ^ ord("z"))
    _, ctx = read(tdms, damaged)
    assert losses(ctx) == {"/'DAQ'/'c1z": Loss("rows", 0, 1000, "/'DAQ'/'c1z")}


@needs_real
@pytest.mark.parametrize("path", TDMS_REAL, ids=lambda p: p.name)
def test_real_tdms_intact_no_loss_cut_counted_against_the_intact_count(path: Path, tmp_path: Path) -> None:
    _, ctx = read(tdms, path)
    assert not [n for n in ctx.notices if n.loss]
    intact = {f"{g.name}/{c.name}": len(c) for g in TdmsFile.read(path).groups() for c in g.channels()}
    cut = tmp_path / path.name
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    streams, ctx = read(tdms, cut)
    found = losses(ctx)
    assert found
    for name, loss in found.items():
        group = name.split("@")[0]
        assert loss.unit == "rows" and loss.kept == streams[name].num_rows < loss.expected
        channels = streams[name].schema.names[1:]
        assert loss.expected == max(intact[f"{group}/{c}"] for c in channels)


# ---------------------------------------------------------------------------------------------- MDF4


def canedge_frames_whole_in(data: bytes, data_start: int) -> int:
    """CAN frames of the CANedge log whose two records (fixed 22 bytes, record id 1; then its data bytes
    as a VLSD record, record id 2: 4-byte length and the bytes) lie whole in ``data``."""
    pos, frames = data_start, 0
    while pos + 1 + 22 <= len(data) and data[pos] == 1:
        pos += 1 + 22
        if pos + 5 > len(data) or data[pos] != 2:
            break
        (length,) = struct.unpack_from("<I", data, pos + 1)
        if pos + 5 + length > len(data):
            break
        pos += 5 + length
        frames += 1
    return frames


@needs_real
def test_canedge_log_cut_in_half_keeps_its_whole_frames_count_unknown(tmp_path: Path) -> None:
    """An unfinalised CANedge log keeps no cycle count (0, with the 'update counters' flag): the loss of
    a cut is the frames before the cut against an unknown total, and the frames are the first ones."""
    whole, ctx = read(mdf, CANEDGE)
    assert whole["can_raw"].num_rows == 2010 and not ctx.notices
    data = CANEDGE.read_bytes()
    cut = tmp_path / CANEDGE.name
    cut.write_bytes(data[: len(data) // 2])
    expected_kept = canedge_frames_whole_in(data[: len(data) // 2], 7480)
    assert canedge_frames_whole_in(data, 7480) == 2010
    streams, ctx = read(mdf, cut)
    assert streams["can_raw"].num_rows == expected_kept
    assert losses(ctx) == {"can_raw": Loss("frames", expected_kept, None, "can_raw")}
    assert streams["can_raw"].column("time_ns") == whole["can_raw"].column("time_ns")[:expected_kept]


@needs_real
def test_canedge_flipped_vlsd_offset_is_counted_against_the_frames_its_records_hold(tmp_path: Path) -> None:
    """The issue's mutant: byte 61,033 ^ 0x74 leaves every record in place (2,010 frames by the record
    walk) but asammdf reads the data bytes of only the first 1,487: counted, 1,487 of 2,010."""
    damaged = flip(CANEDGE, tmp_path / CANEDGE.name, 61_033, 0x74)
    assert canedge_frames_whole_in(damaged.read_bytes(), 7480) == 2010
    streams, ctx = read(mdf, damaged)
    kept = streams["can_raw"].num_rows
    assert losses(ctx) == {"can_raw": Loss("frames", kept, 2010, "can_raw")}
    assert kept == 1487


@needs_real
def test_canedge_record_id_flipped_stops_the_records_there(tmp_path: Path) -> None:
    """Byte 11,139 ^ 0x76 turns a record id into one no channel group has: the records after it cannot
    be told apart, so the frames before it are kept and how many followed is unknown."""
    damaged = flip(CANEDGE, tmp_path / CANEDGE.name, 11_139, 0x76)
    before = canedge_frames_whole_in(damaged.read_bytes(), 7480)
    streams, ctx = read(mdf, damaged)
    assert before == 101 and streams["can_raw"].num_rows == before
    assert losses(ctx) == {"can_raw": Loss("frames", before, None, "can_raw")}
    assert "its records stop at byte 11,139" in ctx.notices[0].message


@needs_real
def test_damaged_compressed_block_of_a_data_list_is_skipped_and_counted(tmp_path: Path) -> None:
    """A byte flipped inside the 4th of the 10 deflate blocks of a data list: the block is skipped,
    the other nine (1,000 records each) are read, and the loss is 1,000 of the 10,000 announced."""
    with MDF(DATALIST) as intact:
        blocks = list(intact.groups[0].get_data_blocks())
        record = intact.groups[0].channel_group.samples_byte_nr
        announced = intact.groups[0].channel_group.cycles_nr
        times = intact.get_master(0)
    per_block = [int(b.original_size) // record for b in blocks]
    assert len(blocks) == 10 and announced == sum(per_block) == 10_000
    fourth = blocks[3]
    damaged = flip(DATALIST, tmp_path / DATALIST.name, int(fourth.address) + int(fourth.compressed_size) // 2)
    streams, ctx = read(mdf, damaged)
    kept = announced - per_block[3]
    assert losses(ctx) == {"group_0": Loss("rows", kept, announced, "group_0")}
    start, end = sum(per_block[:3]), sum(per_block[:4])
    expected_ns = np.rint(np.concatenate([times[:start], times[end:]]) * 1e9).astype(np.int64)
    got_ns = streams["group_0"].column("time_ns").to_numpy()
    np.testing.assert_array_equal(got_ns - got_ns[0], expected_ns - expected_ns[0])
    assert f"at byte {int(fourth.address):,}" in ctx.notices[0].message


@needs_real
def test_bogus_uncompressed_size_is_a_clean_error_before_any_allocation(tmp_path: Path) -> None:
    """The DZ block's uncompressed size set to 2^40: more than deflate can give from its compressed
    bytes: a CorruptRecord at the block, raised before asammdf inflates into a buffer of that size."""
    data = bytearray(SINGLE_DZ.read_bytes())
    at = data.index(b"##DZ")
    struct.pack_into("<Q", data, at + 24 + 8, 1 << 40)
    damaged = tmp_path / SINGLE_DZ.name
    damaged.write_bytes(bytes(data))
    tracemalloc.start()
    with pytest.raises(CorruptRecord) as info:
        read(mdf, damaged)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert info.value.offset == at and info.value.reader == "mdf" and info.value.path == damaged
    assert "more than its" in info.value.reason
    assert peak < 64 * MiB


def write_daq_mf4(path: Path, rows: int = 4000) -> Path:
    """A sorted MDF 4.10 file of three channels written with asammdf (data block before the metadata)."""
    t = np.arange(rows) / 1000.0
    signals = [Signal(np.sin(t * k).astype(np.float64), t, name=f"s{k}", unit="V") for k in (1, 2, 3)]
    with MDF(version="4.10") as out:
        out.append(signals, acq_name="DAQ")
        out.save(path, overwrite=True)
    return path


def set_cycle_count(path: Path, target: Path, cycles: int) -> Path:
    """``path`` with the cycle count of its first channel group set to ``cycles``."""
    with MDF(path) as written:
        address = written.groups[0].channel_group.address
    data = bytearray(path.read_bytes())
    (links,) = struct.unpack_from("<Q", data, address + 16)
    struct.pack_into("<Q", data, address + 24 + 8 * links + 8, cycles)
    target.write_bytes(bytes(data))
    return target


def test_bogus_cycle_count_reads_what_the_data_hold_without_allocating_by_it(tmp_path: Path) -> None:
    """A cycle count of 2^27 (asammdf would size a 1 GiB time array by it) in a file whose data block
    holds 4,000 records: the 4,000 are read, nothing is lost, a note says the count was not used."""
    intact = write_daq_mf4(tmp_path / "daq.mf4")
    (tmp_path / "bogus").mkdir()
    damaged = set_cycle_count(intact, tmp_path / "bogus" / "daq.mf4", 1 << 27)
    tracemalloc.start()
    streams, ctx = read(mdf, damaged)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert streams["DAQ"].num_rows == 4000
    assert not losses(ctx)
    assert any("its cycle count 134,217,728 is more than" in n.message for n in ctx.notices)
    assert peak < 128 * MiB


def test_cycle_count_short_of_the_data_block_is_a_counted_loss(tmp_path: Path) -> None:
    """A cycle count of 3,997 for a data block of 4,000 records: asammdf reads 3,997, the 3 records
    left in the file are counted."""
    intact = write_daq_mf4(tmp_path / "daq.mf4")
    (tmp_path / "low").mkdir()
    damaged = set_cycle_count(intact, tmp_path / "low" / "daq.mf4", 3997)
    streams, ctx = read(mdf, damaged)
    assert streams["DAQ"].num_rows == 3997
    assert losses(ctx) == {"DAQ": Loss("rows", 3997, 4000, "DAQ")}


CHILD = """
import sys
from pathlib import Path
from ingest.model import ReadContext
from ingest.readers.mdf import READER
ctx = ReadContext()
rows = sum(chunk.table.num_rows for chunk in READER.read(Path(sys.argv[1]), ctx))
print(rows, [(n.loss.kept, n.loss.expected, n.loss.stream) for n in ctx.notices if n.loss])
"""


def test_channel_outside_its_records_is_left_out_and_counted(tmp_path: Path) -> None:
    """A channel's byte offset flipped far outside the 24-byte records (asammdf would read past each
    record in C: a segfault): the channel is left out with its rows counted, the others are read.
    Read in a child process, so that a regression crashes the child, not the test run."""
    intact = write_daq_mf4(tmp_path / "daq.mf4")
    with MDF(intact) as written:
        channel = next(c for c in written.groups[0].channels if c.name == "s2")
        address = channel.address
    data = bytearray(intact.read_bytes())
    (links,) = struct.unpack_from("<Q", data, address + 16)
    struct.pack_into("<I", data, address + 24 + 8 * links + 4, 0x1C00_0000)
    damaged = tmp_path / "offset.mf4"
    damaged.write_bytes(bytes(data))
    done = subprocess.run(
        [sys.executable, "-c", CHILD, str(damaged)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=Path.cwd(),
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split(" ", 1) == ["4000", "[(0, 4000, 'DAQ/s2')]\n"]


@pytest.mark.skipif(not MDF_REAL, reason=f"real data folder {REAL} is absent")
@pytest.mark.parametrize("path", MDF_REAL + BUS_REAL, ids=lambda p: p.name)
def test_real_mdf_files_give_no_loss(path: Path) -> None:
    _, ctx = read(mdf, path)
    assert not [n for n in ctx.notices if n.loss], [n.message for n in ctx.notices]


# ----------------------------------------------------------------------------------------------- CSV


def write_daq_csv(path: Path, rows: int = 500) -> Path:
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["time_s", "acc", "count"])
        for k in range(rows):
            writer.writerow([f"{k / 1000:.3f}", f"{np.sin(k / 10):.6f}", k])
    return path


def test_csv_cut_inside_the_last_row_is_one_row_against_an_unknown_total(tmp_path: Path) -> None:
    intact = write_daq_csv(tmp_path / "daq.csv")
    data = intact.read_bytes()
    cut = tmp_path / "cut" / "daq.csv"
    cut.parent.mkdir()
    cut.write_bytes(data[: len(data) // 2])
    with cut.open(newline="") as handle:
        lines = list(csv.reader(handle))
    whole = [row for row in lines[1:] if len(row) == 3 and row[2]]
    last_is_cut = not data[: len(data) // 2].endswith(b"\n")
    assert last_is_cut and len(lines[-1]) < 3
    streams, ctx = read(csv_text, cut)
    assert streams["daq"].num_rows == len(whole)
    (notice,) = ctx.notices
    assert notice.loss == Loss("rows", len(whole), None, "daq")
    last_ns = round(float(whole[-1][0]) * 1e9)
    assert f"the last row read is at time_ns {last_ns}" in notice.message
    _, clean = read(csv_text, intact)
    assert not clean.notices


def test_csv_value_that_is_not_a_number_drops_its_row_counted(tmp_path: Path) -> None:
    """A byte flipped inside a number of row 300 (was: the whole file failed): that row is dropped, the
    others are read with their types, the loss is 1 of the 500 rows the file holds."""
    intact = write_daq_csv(tmp_path / "daq.csv")
    data = intact.read_bytes()
    line = data.split(b"\n")[301]
    at = data.index(line) + line.index(b",") + 3
    (tmp_path / "flip").mkdir()
    damaged = flip(intact, tmp_path / "flip" / "daq.csv", at, data[at] ^ ord(")"))
    streams, ctx = read(csv_text, damaged)
    table = streams["daq"]
    assert table.num_rows == 499 and table.schema.field("count").type == pa.int64()
    counts = table.column("count").to_pylist()
    assert 300 not in counts and counts == [k for k in range(500) if k != 300]
    (notice,) = ctx.notices
    assert notice.loss == Loss("rows", 499, 500, "daq")
    assert "values that are not numbers" in notice.message


def test_csv_row_with_missing_fields_in_the_middle_is_a_known_loss(tmp_path: Path) -> None:
    intact = write_daq_csv(tmp_path / "daq.csv")
    lines = intact.read_bytes().split(b"\n")
    lines[101] = lines[101].rsplit(b",", 1)[0]
    damaged = tmp_path / "fields" / "daq.csv"
    damaged.parent.mkdir()
    damaged.write_bytes(b"\n".join(lines))
    streams, ctx = read(csv_text, damaged)
    assert streams["daq"].num_rows == 499
    (notice,) = ctx.notices
    assert notice.loss == Loss("rows", 499, 500, "daq")
    assert "line 102" in notice.message
