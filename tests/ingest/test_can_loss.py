"""CAN log readers count every loss (issue 11, points 3 and 4).

A reader that ingests a damaged file reports the data it could not read as a ``Notice`` with a
``Loss``, counted against what the file itself announces: BLF objects against the header's object
count (python-can and Vector's binlog count every logged object, not the log containers and not the
restore-point containers), TRC records against their message numbers, ASC / candump / CSV frames
one per damaged record line, and "expected unknown" where the file was cut off (an ASC without its
``End TriggerBlock``, a BLF whose writer never completed its header). Clean files give no loss.
Sizes read from a BLF (object sizes, a container's uncompressed size) are bounded by the file before
anything is allocated. The expected counts come from python-can reading the intact file.
"""

from __future__ import annotations

import struct
import tracemalloc
import zlib
from pathlib import Path

import can
import numpy as np
import pyarrow as pa
import pytest

from ingest.errors import IngestError
from ingest.model import CAN_RAW_SCHEMA, Loss, ReadContext, Reader
from ingest.readers.can_logs import ASC_READER, BLF_READER, CAN_CSV_READER, CANDUMP_READER, TRC_READER

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real"
needs_real = pytest.mark.skipif(not REAL.is_dir(), reason=f"real log folder {REAL} is absent")

START_S = 1_700_000_000.0
HEADER_COUNTS = struct.Struct("<QQL")  # file size, uncompressed size, object count: at byte 16 of LOGG
OBJECT_BASE = struct.Struct("<4sHHLL")  # signature, header size, version, object size, type


def read(reader: Reader, path: Path) -> tuple[pa.Table, list[Loss], list[str]]:
    """The ``can_raw`` rows of a file, the losses and the messages of its notices."""
    ctx = ReadContext()
    chunks = [c.table for c in reader.read(path, ctx) if c.stream == "can_raw"]
    table = pa.concat_tables(chunks) if chunks else CAN_RAW_SCHEMA.empty_table()
    return table, [n.loss for n in ctx.notices if n.loss is not None], [n.message for n in ctx.notices]


def frames(n: int) -> list[can.Message]:
    """``n`` classic frames of 0-8 bytes on two channels, 1 ms apart."""
    return [
        can.Message(
            timestamp=START_S + k * 1e-3,
            arbitration_id=0x100 + k % 0x500,
            is_extended_id=k % 7 == 0,
            data=bytes((k + j) % 256 for j in range(k % 9)),
            channel=k % 2,
        )
        for k in range(n)
    ]


def write(writer: type, path: Path, n: int, **kwargs: object) -> Path:
    """A log of ``n`` frames written by python-can's ``writer``."""
    with writer(path, **kwargs) as w:
        for message in frames(n):
            w.on_message_received(message)
    return path


def containers(data: bytes) -> list[int]:
    """File offsets of the top-level objects (log containers) of a BLF file."""
    offsets, pos = [], 144
    while pos + OBJECT_BASE.size <= len(data):
        offsets.append(pos)
        size = OBJECT_BASE.unpack_from(data, pos)[3]
        pos += size + size % 4
    return offsets


# --- clean files --------------------------------------------------------------------------------


@needs_real
@pytest.mark.parametrize(
    ("reader", "folder", "pattern"),
    [
        (BLF_READER, "blf", "*.blf"),
        (ASC_READER, "asc", "*.asc"),
        (TRC_READER, "trc", "*.trc"),
        (CANDUMP_READER, "candump", "*.log"),
        (CAN_CSV_READER, "csv", "*.csv"),
    ],
    ids=lambda v: v if isinstance(v, str) and "*" not in v else None,
)
def test_real_files_give_no_loss(reader: Reader, folder: str, pattern: str) -> None:
    paths = sorted((REAL / folder).rglob(pattern))
    assert paths
    for path in paths:
        table, losses, _ = read(reader, path)
        assert table.num_rows > 0 and losses == [], path


def test_written_files_give_no_loss(tmp_path: Path) -> None:
    for writer, name, kwargs in (
        (can.BLFWriter, "w.blf", {"max_container_size": 2048}),
        (can.BLFWriter, "stored.blf", {"compression_level": 0}),
        (can.ASCWriter, "w.asc", {}),
        (can.TRCWriter, "w.trc", {}),
        (can.CanutilsLogWriter, "w.log", {}),
        (can.CSVWriter, "w.csv", {}),
    ):
        path = write(writer, tmp_path / name, 500, **kwargs)
        reader = {
            ".blf": BLF_READER,
            ".asc": ASC_READER,
            ".trc": TRC_READER,
            ".log": CANDUMP_READER,
            ".csv": CAN_CSV_READER,
        }
        table, losses, _ = read(reader[path.suffix], path)
        assert table.num_rows == 500 and losses == [], name


# --- BLF: objects against the header's count ---------------------------------------------------------


def test_blf_cut_at_half_counts_objects_against_the_header(tmp_path: Path) -> None:
    path = write(can.BLFWriter, tmp_path / "w.blf", 2000, max_container_size=4096)
    announced = can.BLFReader(path).object_count
    assert announced == len(list(can.BLFReader(path))) == 2000
    data = path.read_bytes()
    cut = tmp_path / "half.blf"
    cut.write_bytes(data[: len(data) // 2])
    readable = len(list(can.BLFReader(cut)))
    table, losses, messages = read(BLF_READER, cut)
    assert 0 < readable < 2000 and table.num_rows == readable
    assert losses == [Loss("objects", readable, announced)]
    assert any("the header counts 2000 objects" in m for m in messages)


def test_blf_damaged_container_loses_its_objects_and_the_rest(tmp_path: Path) -> None:
    path = write(can.BLFWriter, tmp_path / "w.blf", 2000, max_container_size=4096)
    data = bytearray(path.read_bytes())
    third = containers(bytes(data))[2]
    before = tmp_path / "before.blf"
    before.write_bytes(bytes(data[:third]))
    readable = len(list(can.BLFReader(before)))  # frames wholly in the first two containers
    data[third + 60 : third + 80] = b"\xff" * 20  # inside the third container's zlib stream
    damaged = tmp_path / "damaged.blf"
    damaged.write_bytes(bytes(data))
    table, losses, messages = read(BLF_READER, damaged)
    assert table.num_rows == readable
    assert losses == [Loss("objects", readable, 2000)]
    assert any("zlib" in m and f"at byte {third}" in m for m in messages)


def test_blf_writer_killed_expected_unknown(tmp_path: Path) -> None:
    """python-can writes the object count and file size when it closes the file: a logger killed
    while logging leaves its placeholder header (0 objects, 144 bytes), the containers it flushed as
    its buffer filled, and loses what was still in the buffer."""
    path = tmp_path / "killed.blf"
    writer = can.BLFWriter(path, max_container_size=4096)
    for message in frames(1500):
        writer.on_message_received(message)
    writer.file.close()  # the process dies: stop() never flushes the buffer nor rewrites the header
    assert can.BLFReader(path).object_count == 0
    flushed = len(list(can.BLFReader(path)))
    table, losses, messages = read(BLF_READER, path)
    assert 0 < table.num_rows == flushed < 1500
    assert losses == [Loss("objects", flushed, None)]
    assert any("never completed" in m for m in messages)


def test_blf_count_off_by_a_flip_in_an_intact_file_is_no_loss(tmp_path: Path) -> None:
    """A flipped object count in a file whose containers add up to the header's uncompressed size:
    every byte of the object stream is there, so nothing is lost (said, not counted)."""
    path = write(can.BLFWriter, tmp_path / "w.blf", 300, max_container_size=4096)
    data = bytearray(path.read_bytes())
    file_size, uncompressed, count = HEADER_COUNTS.unpack_from(data, 16)
    for bogus, said in ((count + 1, "the count is off"), (0x7FFFFFFF, "more than its sizes leave room for")):
        HEADER_COUNTS.pack_into(data, 16, file_size, uncompressed, bogus)
        flipped = tmp_path / f"count{bogus}.blf"
        flipped.write_bytes(bytes(data))
        table, losses, messages = read(BLF_READER, flipped)
        assert table.num_rows == 300 and losses == []
        assert any(said in m for m in messages), messages


def traced_peak(fn, *args: object) -> tuple[object, int]:
    """``fn(*args)`` and the peak of the Python and numpy memory it allocated, bytes."""
    tracemalloc.start()
    try:
        result = fn(*args)
        return result, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_blf_bogus_object_size_reads_no_more_than_the_file(tmp_path: Path) -> None:
    """A container whose object size says 4 GiB (the old reader asked for 4.3 GB): read to the end of
    the file only; its zlib stream ends where it ends, so the frames of the first two containers are
    kept and the rest is a counted loss."""
    path = write(can.BLFWriter, tmp_path / "w.blf", 2000, max_container_size=4096)
    data = bytearray(path.read_bytes())
    second, third = containers(bytes(data))[1:3]
    before = tmp_path / "before.blf"
    before.write_bytes(bytes(data[:third]))
    readable = len(list(can.BLFReader(before)))
    struct.pack_into("<L", data, second + 8, 0xFFFFFFF0)
    bogus = tmp_path / "bogus.blf"
    bogus.write_bytes(bytes(data))
    (table, losses, messages), peak = traced_peak(read, BLF_READER, bogus)
    assert peak < 16 * len(data) + (4 << 20)
    assert table.num_rows == readable and losses == [Loss("objects", readable, 2000)]
    assert any(f"4294967280-byte object ({len(data) - second - 16} bytes left)" in m for m in messages)


def test_blf_inflate_stops_at_the_declared_size(tmp_path: Path) -> None:
    """A container whose stream inflates to 64 MiB while its header declares 4 KiB (a zip bomb):
    inflated to 4 KiB, then a counted loss; a declared size of 4 GiB caps nothing the stream holds."""
    path = write(can.BLFWriter, tmp_path / "w.blf", 2000, max_container_size=4096)
    data = path.read_bytes()
    second, third = containers(data)[1:3]
    before = tmp_path / "before.blf"
    before.write_bytes(data[:second])
    readable = len(list(can.BLFReader(before)))
    bomb = zlib.compress(bytes(64 << 20), 9)
    body = struct.pack("<H6xL4x", 2, 4096) + bomb
    container = OBJECT_BASE.pack(b"LOBJ", 16, 1, 16 + len(body), 10) + body
    bombed = tmp_path / "bomb.blf"
    bombed.write_bytes(data[:second] + container + bytes(len(container) % 4) + data[third:])
    (table, losses, messages), peak = traced_peak(read, BLF_READER, bombed)
    assert peak < 4 * len(bombed.read_bytes()) + (4 << 20)
    assert table.num_rows == readable and losses == [Loss("objects", readable, 2000)]
    assert any("inflates to more than the 4096 bytes" in m for m in messages)
    stream = bytearray(data)
    struct.pack_into("<L", stream, second + 16 + 8, 0xFFFFFFF0)
    declared = tmp_path / "declared.blf"
    declared.write_bytes(bytes(stream))
    table, losses, _ = read(BLF_READER, declared)
    assert table.num_rows == 2000 and losses == []


def test_blf_declared_size_below_the_stream_is_a_counted_loss(tmp_path: Path) -> None:
    path = write(can.BLFWriter, tmp_path / "w.blf", 2000, max_container_size=4096)
    data = bytearray(path.read_bytes())
    second = containers(bytes(data))[1]
    struct.pack_into("<L", data, second + 16 + 8, 100)  # declares 100 of its 4096 bytes
    small = tmp_path / "small.blf"
    small.write_bytes(bytes(data))
    before = tmp_path / "before.blf"
    before.write_bytes(bytes(data[:second]))
    readable = len(list(can.BLFReader(before)))
    table, losses, messages = read(BLF_READER, small)
    assert table.num_rows == readable and losses == [Loss("objects", readable, 2000)]
    assert any("more than the 100 bytes its header allows" in m for m in messages)


def test_blf_objects_of_no_type_are_lost_not_passed_over(tmp_path: Path) -> None:
    path = write(can.BLFWriter, tmp_path / "stored.blf", 50, compression_level=0)
    data = bytearray(path.read_bytes())
    inner = [i for i in range(144 + 32, len(data) - 4) if data[i : i + 4] == b"LOBJ"]
    struct.pack_into("<L", data, inner[10] + 12, 0x4B000001)  # type 1 with a flipped high byte
    flipped = tmp_path / "flipped.blf"
    flipped.write_bytes(bytes(data))
    table, losses, messages = read(BLF_READER, flipped)
    assert table.num_rows == 49 and losses == [Loss("objects", 49, 50)]
    assert any("damaged objects of no BLF object type" in m for m in messages)


# --- ASC ---------------------------------------------------------------------------------------------


def test_asc_cut_at_half_keeps_whole_lines_expected_unknown(tmp_path: Path) -> None:
    path = write(can.ASCWriter, tmp_path / "w.asc", 1704)
    data = path.read_bytes()
    cut = tmp_path / "half.asc"
    cut.write_bytes(data[: len(data) // 2])
    whole_lines = tmp_path / "lines.asc"
    whole_lines.write_bytes(data[: data[: len(data) // 2].rfind(b"\n") + 1])
    readable = len(list(can.ASCReader(whole_lines)))
    table, losses, messages = read(ASC_READER, cut)
    assert 0 < readable < 1704 and table.num_rows == readable
    assert losses == [Loss("frames", readable, None)]
    assert any("no End TriggerBlock" in m for m in messages)
    table, losses, _ = read(ASC_READER, whole_lines)  # cut at a line end: still cut off
    assert table.num_rows == readable and losses == [Loss("frames", readable, None)]


def test_asc_damaged_frame_lines_counted_header_damage_informs(tmp_path: Path) -> None:
    path = write(can.ASCWriter, tmp_path / "w.asc", 300)
    total = len(list(can.ASCReader(path)))
    lines = path.read_bytes().split(b"\n")
    first = next(i for i, ln in enumerate(lines) if b" Rx " in ln)
    rows = [first + 10, first + 20, first + 30, first + 40]
    lines[rows[0]] = lines[rows[0]].replace(b"Rx   d", b"Rx\x9ad", 1)  # a separator damaged
    lines[rows[1]] = lines[rows[1]].replace(b" 1  ", b" A  ", 1).replace(b" 0  ", b" A  ", 1)  # channel
    lines[rows[2]] = lines[rows[2]][:-3]  # a data byte short of the DLC (or a cut empty frame)
    lines[rows[3]] = lines[rows[3]] + b"\t" + lines[rows[3] + 1]  # two lines run into one
    del lines[rows[3] + 1]
    lines[1] = b"bbse hex  timestamps absolute"  # a header line: no frame
    damaged = tmp_path / "damaged.asc"
    damaged.write_bytes(b"\n".join(lines))
    table, losses, messages = read(ASC_READER, damaged)
    assert table.num_rows == total - 4
    assert losses == [Loss("frames", total - 4, total)]
    assert any("hold no frame: 2" in m for m in messages)


# --- TRC, candump, CSV --------------------------------------------------------------------------------


def test_trc_records_counted_by_their_numbers(tmp_path: Path) -> None:
    path = write(can.TRCWriter, tmp_path / "w.trc", 400)
    total = len(list(can.TRCReader(path)))
    lines = path.read_bytes().split(b"\n")
    first = next(i for i, ln in enumerate(lines) if ln.strip() and not ln.startswith(b";"))
    lines[first + 50] = b";" + lines[first + 50]  # a record turned into a comment: no bad line at all
    lines[first + 100] = lines[first + 100] + b" " + lines[first + 101]  # two records run into one
    del lines[first + 101]
    lines[first + 200] = lines[first + 200].replace(b" DT ", b" D\x00 ", 1)  # a record unreadable
    lines[first + 300] = b"   3\xe0" + lines[first + 300][5:]  # a damaged number, the frame still reads
    damaged = tmp_path / "damaged.trc"
    damaged.write_bytes(b"\n".join(lines))
    table, losses, _ = read(TRC_READER, damaged)
    assert table.num_rows == total - 3
    assert losses == [Loss("records", total - 3, total)]


def test_candump_cut_and_run_together_lines_counted(tmp_path: Path) -> None:
    path = write(can.CanutilsLogWriter, tmp_path / "w.log", 200)
    total = len(list(can.CanutilsLogReader(path)))
    data = path.read_bytes()
    cut = tmp_path / "cut.log"
    cut.write_bytes(data[:-8])  # the last line loses its end: one frame
    table, losses, _ = read(CANDUMP_READER, cut)
    assert losses == [Loss("frames", total - 1, total)] and table.num_rows == total - 1
    lines = data.split(b"\n")
    lines[20] = lines[20] + b"\x05" + lines[21]  # a line break flipped: two frames in one line
    del lines[21]
    lines[40] = lines[40].replace(b"#", b"$", 1)
    joined = tmp_path / "joined.log"
    joined.write_bytes(b"\n".join(lines))
    table, losses, _ = read(CANDUMP_READER, joined)
    assert losses == [Loss("frames", total - 3, total)] and table.num_rows == total - 3


@needs_real
def test_savvycan_rows_run_together_are_counted(tmp_path: Path) -> None:
    source = REAL / "csv/eldominio/subaru08/sidrive514.csv"
    total = read(CAN_CSV_READER, source)[0].num_rows
    lines = source.read_bytes().split(b"\n")
    lines[100] = lines[100] + b"R" + lines[101]  # parsed before as one frame, the other lost silently
    del lines[101]
    joined = tmp_path / "joined.csv"
    joined.write_bytes(b"\n".join(lines))
    table, losses, _ = read(CAN_CSV_READER, joined)
    assert table.num_rows == total - 2 and losses == [Loss("frames", total - 2, total)]


# --- byte-flip fuzz over real files ---------------------------------------------------------------


FUZZ_FILES = [
    (BLF_READER, "blf/python-can/issue_1905.blf"),  # zlib containers
    (BLF_READER, "blf/vector_blf/events_from_binlog/test_CanMessage2.blf"),  # stored containers
    (ASC_READER, "asc/python-can/logfile.asc"),
    (TRC_READER, "trc/python-can/test_CanMessage_V1_1.trc"),
    (CANDUMP_READER, "candump/css-mdf4-converters/multiple_CAN.log"),
    (CAN_CSV_READER, "csv/css-mdf4-converters/multiple_CAN.csv"),
]


@needs_real
@pytest.mark.parametrize(("reader", "name"), FUZZ_FILES, ids=[n.split("/")[-1] for _, n in FUZZ_FILES])
def test_byte_flips_end_in_success_clean_error_or_counted_loss(
    tmp_path: Path, reader: Reader, name: str
) -> None:
    """30 single-byte flips (fixed seed): every mutant reads the intact rows with no loss, fails with
    an ``IngestError`` or reports a loss whose kept count is the rows read; no uncounted loss (a BLF
    object whose type a flip turned into another bus's is named in a notice, as such objects are)."""
    source = REAL / name
    data = source.read_bytes()
    intact, losses, _ = read(reader, source)
    assert losses == []
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    outcomes = set()
    for k in range(30):
        mutant = bytearray(data)
        mutant[int(rng.integers(0, len(data)))] ^= int(rng.integers(1, 256))
        path = tmp_path / f"m{k}{source.suffix}"
        path.write_bytes(bytes(mutant))
        try:
            table, losses, messages = read(reader, path)
        except IngestError as exc:
            assert exc.path == path and exc.reader == reader.name
            outcomes.add("error")
            continue
        if losses:
            (loss,) = losses
            assert loss.kept >= table.num_rows if loss.unit != "frames" else loss.kept == table.num_rows
            assert loss.expected is None or loss.expected > loss.kept
            outcomes.add("loss")
        elif table.num_rows < intact.num_rows:
            passed = [m for m in messages if "objects that are not CAN frames" in m]
            assert reader is BLF_READER and passed, (k, messages)
            outcomes.add("passed over")
        else:
            assert table.num_rows >= intact.num_rows, k
            outcomes.add("read")
    assert "read" in outcomes
