"""Every message an MCAP, ROS 1 bag or ROS 2 bag reader could not read is counted, per stream, against
the counts the file announces (MCAP Statistics, ROS 1 chunk info records, ROS 2 metadata.yaml); sizes
read from the file are bounded before anything is allocated.

Expected counts come from the reference libraries (mcap, rosbags, sqlite3) reading the intact file; the
damaged files are real files or files those libraries wrote, cut or with bytes changed.
"""

from __future__ import annotations

import collections
import io
import json
import shutil
import sqlite3
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.rosbag1 import Reader as Bag1Reader
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.rosbag2 import CompressionFormat, CompressionMode
from rosbags.rosbag2 import Writer as Bag2Writer
from rosbags.typesys import Stores, get_typestore

from ingest.errors import IngestError, TruncatedFile
from ingest.model import Loss, Notice, ReadContext
from ingest.readers import mcap_file, ros1, ros2
from ingest.readers.flatten import stream_name

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real"
real = pytest.mark.skipif(not REAL.is_dir(), reason=f"real data folder {REAL} is absent")

HUMBLE = get_typestore(Stores.ROS2_HUMBLE)
NOETIC = get_typestore(Stores.ROS1_NOETIC)
T0 = 1_700_000_000_000_000_000
ROOT = Path(__file__).resolve().parents[2]


class Read:
    """What a reader made of a file: rows per stream (all streams of a topic together), notices."""

    def __init__(self, module: Any, path: Path) -> None:
        ctx = ReadContext()
        self.rows: collections.Counter[str] = collections.Counter()
        self.times: dict[str, list[int]] = collections.defaultdict(list)
        for chunk in module.read(path, ctx):
            source = chunk.table.schema.field("time_ns").metadata[b"source_channel"].decode()
            stream = stream_name(source.rsplit("/", 1)[0])
            self.rows[stream] += chunk.table.num_rows
            self.times[stream].extend(chunk.table["time_ns"].to_pylist())
        self.notices: list[Notice] = ctx.notices

    @property
    def losses(self) -> dict[str, Loss]:
        out = {n.loss.stream: n.loss for n in self.notices if n.loss is not None}
        assert len(out) == sum(n.loss is not None for n in self.notices), "one loss per stream"
        return out

    def message_of(self, stream: str) -> str:
        (message,) = [n.message for n in self.notices if n.loss is not None and n.loss.stream == stream]
        return message


def exact_losses(expected: dict[str, int], kept: dict[str, int]) -> dict[str, Loss]:
    """The losses a reader must report: one per stream whose kept messages fall short."""
    return {
        stream: Loss("messages", kept.get(stream, 0), count, stream)
        for stream, count in expected.items()
        if kept.get(stream, 0) < count
    }


# ---------------------------------------------------------------------------------------- clean files

CLEAN = [
    (mcap_file, "mcap/keelson/test.mcap"),
    (mcap_file, "mcap/lichtblick/custom-camera-model.mcap"),
    (mcap_file, "mcap/lichtblick/example.mcap"),
    (mcap_file, "mcap/lichtblick/example_logs.mcap"),
    *[(ros1, f"ros1bag/rosbag.js/{name}") for name in ("example.bag", "example-bz2.bag", "example-lz4.bag")],
    (ros1, "ros1bag/rosbag.js/example-unsorted-chunks.bag"),
    (ros1, "ros1bag/rosbag.js/no-messages.bag"),
    *[
        (ros2, f"ros2bag/{storage}/{name}")
        for storage in ("sqlite3", "mcap")
        for name in ("bag_with_topics_and_service_events", "cdr_test", "talker", "wbag")
    ],
]


@real
@pytest.mark.parametrize(("module", "name"), CLEAN, ids=[name for _, name in CLEAN])
def test_clean_real_files_report_no_loss(module: Any, name: str) -> None:
    read = Read(module, REAL / name)
    assert read.losses == {}


@real
def test_conformance_files_report_no_loss() -> None:
    files = sorted((REAL / "mcap" / "conformance").glob("*/*.mcap"))
    assert len(files) == 416
    lossy = [f.name for f in files if Read(mcap_file, f).losses]
    assert lossy == []


# ------------------------------------------------------------------------------------------- MCAP


def string_cdr(text: str) -> bytes:
    return bytes(HUMBLE.serialize_cdr(HUMBLE.types["std_msgs/msg/String"](data=text), "std_msgs/msg/String"))


def write_mcap(path: Path, counts: dict[str, int], chunk_size: int, payload: int = 40) -> None:
    """Topics of ``std_msgs/String`` interleaved in log-time order, zstd chunks of ``chunk_size``."""
    rng = np.random.default_rng(21)
    msgdef, _ = HUMBLE.generate_msgdef("std_msgs/msg/String", ros_version=2)
    with open(path, "wb") as stream:
        writer = McapWriter(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        writer.start(profile="ros2")
        schema = writer.register_schema("std_msgs/msg/String", "ros2msg", msgdef.encode())
        channels = {topic: writer.register_channel(topic, "cdr", schema) for topic in counts}
        order = [topic for topic, n in counts.items() for _ in range(n)]
        rng.shuffle(order)
        seen: collections.Counter[str] = collections.Counter()
        for i, topic in enumerate(order):
            text = f"{topic} {seen[topic]:05d} " + rng.bytes(payload).hex()
            seen[topic] += 1
            writer.add_message(channels[topic], T0 + i * 1000, string_cdr(text), T0 + i * 1000)
        writer.finish()


def library_counts(path: Path) -> dict[str, int]:
    """Messages per stream announced by the file's Statistics record (mcap library)."""
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None
    counts: collections.Counter[str] = collections.Counter()
    for channel_id, n in summary.statistics.channel_message_counts.items():
        counts[stream_name(summary.channels[channel_id].topic)] += n
    return dict(counts)


def library_chunks(data: bytes) -> list[tuple[int, collections.Counter[str]]]:
    """Per chunk (in file order): its byte offset and its messages per stream (mcap library)."""
    summary = make_reader(io.BytesIO(data)).get_summary()
    assert summary is not None
    offsets = sorted(index.chunk_start_offset for index in summary.chunk_indexes)
    topics: dict[int, str] = {}
    per_chunk: list[collections.Counter[str]] = []
    for record in StreamReader(io.BytesIO(data), emit_chunks=True).records:
        if isinstance(record, Channel):
            topics[record.id] = stream_name(record.topic)
        if type(record).__name__ == "Chunk":
            counts: collections.Counter[str] = collections.Counter()
            for inner in breakup_chunk(record):  # type: ignore[arg-type]
                if isinstance(inner, Channel):
                    topics[inner.id] = stream_name(inner.topic)
                if isinstance(inner, Message):
                    counts[topics[inner.channel_id]] += 1
            per_chunk.append(counts)
    assert len(per_chunk) == len(offsets)
    return list(zip(offsets, per_chunk, strict=True))


def library_times(path: Path) -> dict[str, list[int]]:
    """Log times per stream in file order (mcap library)."""
    out: dict[str, list[int]] = collections.defaultdict(list)
    with open(path, "rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            out[stream_name(channel.topic)].append(message.log_time)
    return out


@pytest.fixture(scope="module")
def two_topic_mcap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("loss_mcap") / "two.mcap"
    write_mcap(path, {"/a": 300, "/b": 120}, chunk_size=4096)
    return path


def damaged_copy(source: Path, tmp_path: Path, edit: Any) -> Path:
    data = bytearray(source.read_bytes())
    edit(data)
    path = tmp_path / source.name
    path.write_bytes(bytes(data))
    return path


def test_mcap_skipped_chunk_is_an_exact_loss_per_stream(two_topic_mcap: Path, tmp_path: Path) -> None:
    chunks = library_chunks(two_topic_mcap.read_bytes())
    offset, lost = chunks[3]
    assert lost["a"] > 0 and lost["b"] > 0

    def flip(data: bytearray) -> None:
        data[offset + 80] ^= 0x5A  # inside the compressed records of the chunk

    read = Read(mcap_file, damaged_copy(two_topic_mcap, tmp_path, flip))
    expected = library_counts(two_topic_mcap)
    kept = {stream: n - lost[stream] for stream, n in expected.items()}
    assert dict(read.rows) == kept
    assert read.losses == exact_losses(expected, kept)
    message = read.message_of("a")
    assert "zstd chunk is damaged" in message and f"at byte {offset}" in message
    assert "counts announced by its Statistics record" in message


def test_mcap_cut_in_half_reports_what_was_read_with_the_count_unknown(
    two_topic_mcap: Path, tmp_path: Path
) -> None:
    def cut(data: bytearray) -> None:
        del data[len(data) // 2 :]

    read = Read(mcap_file, damaged_copy(two_topic_mcap, tmp_path, cut))
    intact = library_times(two_topic_mcap)
    assert set(read.rows) == {"a", "b"} and all(0 < read.rows[s] < len(intact[s]) for s in read.rows)
    assert read.losses == {s: Loss("messages", read.rows[s], None, s) for s in read.rows}
    for stream in read.rows:
        assert read.times[stream] == intact[stream][: read.rows[stream]]  # exactly the first messages
        assert f"last message read at {read.times[stream][-1]} ns" in read.message_of(stream)


def test_mcap_cut_after_its_data_section_loses_nothing(two_topic_mcap: Path, tmp_path: Path) -> None:
    data = two_topic_mcap.read_bytes()
    summary_start = int.from_bytes(data[-8 - 20 : -8 - 12], "little")

    def cut(data: bytearray) -> None:
        del data[summary_start + 30 :]  # inside the summary: the data section (to DataEnd) is whole

    read = Read(mcap_file, damaged_copy(two_topic_mcap, tmp_path, cut))
    assert dict(read.rows) == library_counts(two_topic_mcap)
    assert read.losses == {} and len(read.notices) == 1


def set_u64(data: bytearray, at: int, value: int) -> None:
    data[at : at + 8] = struct.pack("<Q", value)


def test_mcap_bogus_chunk_length_goes_on_at_the_next_chunk(two_topic_mcap: Path, tmp_path: Path) -> None:
    chunks = library_chunks(two_topic_mcap.read_bytes())
    offset, _ = chunks[2]
    read = Read(
        mcap_file,
        damaged_copy(two_topic_mcap, tmp_path, lambda d: set_u64(d, offset + 1, 1 << 50)),
    )
    # The chunk's own fields are intact, so its messages are still read; nothing is lost.
    assert dict(read.rows) == library_counts(two_topic_mcap)
    assert read.losses == {}
    (notice,) = read.notices
    assert f"reading on at the next chunk (byte {chunks[3][0]})" in notice.message


def test_mcap_short_chunk_length_loses_exactly_that_chunk(two_topic_mcap: Path, tmp_path: Path) -> None:
    chunks = library_chunks(two_topic_mcap.read_bytes())
    offset, lost = chunks[2]
    read = Read(mcap_file, damaged_copy(two_topic_mcap, tmp_path, lambda d: set_u64(d, offset + 1, 60)))
    expected = library_counts(two_topic_mcap)
    kept = {stream: n - lost[stream] for stream, n in expected.items()}
    assert dict(read.rows) == kept
    assert read.losses == exact_losses(expected, kept)
    assert "Chunk record is damaged (field of" in read.message_of("a")


CHILD = """
import json, resource, sys
from pathlib import Path
from ingest.errors import IngestError
from ingest.model import ReadContext
from ingest.readers import mcap_file, ros1, ros2

status = {k: v for k, v in (line.split(":", 1) for line in open("/proc/self/status"))}
size = int(status["VmSize"].split()[0]) * 1024
resource.setrlimit(resource.RLIMIT_AS, (size + (1 << 30), resource.getrlimit(resource.RLIMIT_AS)[1]))
module = {"mcap": mcap_file, "ros1": ros1, "ros2": ros2}[sys.argv[1]]
ctx = ReadContext()
rows = {}
try:
    for chunk in module.read(Path(sys.argv[2]), ctx):
        rows[chunk.stream] = rows.get(chunk.stream, 0) + chunk.table.num_rows
except IngestError as exc:
    print(json.dumps({"error": type(exc).__name__, "reason": exc.reason, "offset": exc.offset}))
    sys.exit(0)
losses = [[n.loss.stream, n.loss.kept, n.loss.expected] for n in ctx.notices if n.loss]
print(json.dumps({"rows": rows, "losses": losses, "notices": [n.message for n in ctx.notices]}))
"""


def read_in_one_more_gib(kind: str, path: Path) -> dict[str, Any]:
    """Read ``path`` in a child process whose address space may grow by 1 GiB only."""
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, kind, str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def zstd_content_size_at(data: bytes, frame: int) -> tuple[int, int]:
    """Offset and width of the Frame_Content_Size field of the zstd frame at ``frame``."""
    assert data[frame : frame + 4] == b"\x28\xb5\x2f\xfd"
    descriptor = data[frame + 4]
    single_segment = bool(descriptor & 0x20)
    width = {0: 1 if single_segment else 0, 1: 2, 2: 4, 3: 8}[descriptor >> 6]
    dictionary = {0: 0, 1: 1, 2: 2, 3: 4}[descriptor & 0x03]
    return frame + 5 + (0 if single_segment else 1) + dictionary, width


def test_mcap_bogus_zstd_frame_size_is_no_allocation(tmp_path: Path) -> None:
    path = tmp_path / "big_chunks.mcap"
    write_mcap(path, {"/a": 3000, "/b": 1000}, chunk_size=200_000, payload=200)
    data = bytearray(path.read_bytes())
    chunks = library_chunks(bytes(data))
    assert len(chunks) > 2
    offset, lost = chunks[1]
    frame = offset + 9 + 28 + 4 + len(b"zstd") + 8  # record header, chunk fields, compression, size
    field, width = zstd_content_size_at(bytes(data), frame)
    assert width == 4
    data[field : field + 4] = b"\xff\xff\xff\xff"  # 4 GiB: more than the child may allocate
    path.write_bytes(bytes(data))
    result = read_in_one_more_gib("mcap", path)
    expected = library_counts(tmp_path / "big_chunks.mcap")
    kept = {stream: n - lost[stream] for stream, n in expected.items()}
    assert result["rows"] == kept
    assert sorted(result["losses"]) == sorted([s, kept[s], n] for s, n in expected.items())


def test_mcap_bogus_uncompressed_size_is_bounded(two_topic_mcap: Path, tmp_path: Path) -> None:
    chunks = library_chunks(two_topic_mcap.read_bytes())
    offset, _ = chunks[1]
    path = damaged_copy(two_topic_mcap, tmp_path, lambda d: set_u64(d, offset + 9 + 16, 1 << 62))
    result = read_in_one_more_gib("mcap", path)
    # The chunk's compressed data is intact: its messages are recovered, none is lost.
    assert result["rows"] == library_counts(two_topic_mcap) and result["losses"] == []
    (notice,) = result["notices"]
    assert f"declares {1 << 62} bytes uncompressed" in notice and f"at byte {offset}" in notice


def test_huge_fixed_array_in_an_embedded_definition_is_refused_quickly(tmp_path: Path) -> None:
    path = tmp_path / "array.mcap"
    with open(path, "wb") as stream:
        writer = McapWriter(stream)
        writer.start(profile="ros2")
        schema = writer.register_schema("pkg/msg/Names", "ros2msg", b"string[100000000] names")
        channel = writer.register_channel("/names", "cdr", schema)
        for i in range(5):
            writer.add_message(channel, T0 + i, b"\x00\x01\x00\x00" + b"\x02\x00\x00\x00a\x00" * 3, T0 + i)
        writer.finish()
    start = time.perf_counter()
    read = Read(mcap_file, path)
    assert time.perf_counter() - start < 5
    assert read.rows == {"names": 5} and read.losses == {}  # kept as raw bytes, with the reason
    (notice,) = read.notices
    assert "100000000 fields once its fixed-size arrays are unrolled" in notice.message


# ------------------------------------------------------------------------------------------ ROS 1


def write_bag(path: Path, counts: dict[str, int], compression: str | None) -> None:
    rng = np.random.default_rng(5)
    writer = Bag1Writer(path)
    writer.chunk_threshold = 2048
    if compression:
        writer.set_compression(getattr(Bag1Writer.CompressionFormat, compression.upper()))
    order = [topic for topic, n in counts.items() for _ in range(n)]
    rng.shuffle(order)
    with writer:
        conns = {t: writer.add_connection(t, "std_msgs/msg/String", typestore=NOETIC) for t in counts}
        for i, topic in enumerate(order):
            msg = NOETIC.types["std_msgs/msg/String"](data=f"{topic} {i:05d} " + rng.bytes(20).hex())
            writer.write(conns[topic], T0 + i * 1000, NOETIC.serialize_ros1(msg, "std_msgs/msg/String"))


def bag_chunks(path: Path) -> tuple[dict[str, int], list[tuple[int, collections.Counter[str]]]]:
    """Messages per stream and, per chunk, its position and messages per stream (rosbags)."""
    with Bag1Reader(path) as reader:
        topics = {c.id: stream_name(c.topic) for c in reader.connections}
        counts = collections.Counter(topics[c.id] for c, _, _ in reader.messages())
        chunks = [
            (info.pos, collections.Counter({topics[c]: n for c, n in info.connection_counts.items()}))
            for info in reader.chunk_infos
        ]
    return dict(counts), sorted(chunks, key=lambda item: item[0])


def bag_times(path: Path) -> dict[str, list[int]]:
    out: dict[str, list[int]] = collections.defaultdict(list)
    with Bag1Reader(path) as reader:
        for connection, timestamp, _ in reader.messages():
            out[stream_name(connection.topic)].append(timestamp)
    return out


@pytest.fixture(scope="module", params=[None, "lz4"])
def two_topic_bag(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("loss_bag") / f"two_{request.param or 'none'}.bag"
    write_bag(path, {"/a": 300, "/b": 120}, request.param)
    return path


def chunk_data_at(data: bytes, pos: int) -> tuple[int, int]:
    """Offset of the data of the record at ``pos`` and the offset of its data length field."""
    (header_len,) = struct.unpack_from("<I", data, pos)
    return pos + 8 + header_len, pos + 4 + header_len


def header_field_at(data: bytes, pos: int, name: bytes) -> int:
    """Offset of the value of header field ``name`` of the record at ``pos``."""
    (header_len,) = struct.unpack_from("<I", data, pos)
    at = data.index(name + b"=", pos + 4, pos + 4 + header_len)
    return at + len(name) + 1


def test_ros1_damaged_chunk_is_an_exact_loss_per_stream(two_topic_bag: Path, tmp_path: Path) -> None:
    expected, chunks = bag_chunks(two_topic_bag)
    pos, lost = chunks[4]
    assert lost["a"] > 0 and lost["b"] > 0
    start, _ = chunk_data_at(two_topic_bag.read_bytes(), pos)

    def damage(data: bytearray) -> None:
        # uncompressed: the first record's header length runs past the chunk; lz4: no frame magic
        data[start : start + 4] = b"\xf0\xff\xff\xff"

    read = Read(ros1, damaged_copy(two_topic_bag, tmp_path, damage))
    kept = {stream: n - lost[stream] for stream, n in expected.items()}
    assert dict(read.rows) == kept
    assert read.losses == exact_losses(expected, kept)
    assert f"at byte {pos}" in read.message_of("a") and "chunk info records" in read.message_of("a")


def test_ros1_cut_in_half_reports_what_was_read_with_the_count_unknown(
    two_topic_bag: Path, tmp_path: Path
) -> None:
    read = Read(
        ros1, damaged_copy(two_topic_bag, tmp_path, lambda d: d.__delitem__(slice(len(d) // 2, None)))
    )
    intact = bag_times(two_topic_bag)
    assert set(read.rows) == {"a", "b"} and all(0 < read.rows[s] < len(intact[s]) for s in read.rows)
    assert read.losses == {s: Loss("messages", read.rows[s], None, s) for s in read.rows}
    for stream in read.rows:
        assert sorted(read.times[stream]) == intact[stream][: read.rows[stream]]
        assert f"last message read at {max(read.times[stream])} ns" in read.message_of(stream)


def test_ros1_bogus_chunk_length_goes_on_at_the_next_chunk(two_topic_bag: Path, tmp_path: Path) -> None:
    expected, chunks = bag_chunks(two_topic_bag)
    pos = chunks[2][0]
    _, length_field = chunk_data_at(two_topic_bag.read_bytes(), pos)

    def damage(data: bytearray) -> None:
        data[length_field : length_field + 4] = b"\xff\xff\xff\x7f"

    read = Read(ros1, damaged_copy(two_topic_bag, tmp_path, damage))
    assert dict(read.rows) == expected and read.losses == {}  # the chunk's own sizes are intact
    (notice,) = read.notices
    assert f"reading on at the next chunk (byte {chunks[3][0]})" in notice.message


@pytest.mark.parametrize("compression", ["lz4", "bz2"])
def test_ros1_bogus_chunk_size_is_bounded(tmp_path: Path, compression: str) -> None:
    path = tmp_path / f"two_{compression}.bag"
    write_bag(path, {"/a": 300, "/b": 120}, compression)
    expected, chunks = bag_chunks(path)
    pos = chunks[1][0]
    data = bytearray(path.read_bytes())
    field = header_field_at(bytes(data), pos, b"size")
    data[field : field + 4] = b"\xff\xff\xff\xff"
    path.write_bytes(bytes(data))
    result = read_in_one_more_gib("ros1", path)
    assert result["rows"] == expected and result["losses"] == []  # the chunk's data is intact
    (notice,) = result["notices"]
    assert f"at byte {pos}" in notice and "4294967295" in notice


# ------------------------------------------------------------------------------------------ ROS 2


def metadata_counts(folder: Path) -> dict[str, int]:
    info = yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {
        stream_name(e["topic_metadata"]["name"]): e["message_count"]
        for e in info["topics_with_message_count"]
    }


def sqlite_counts(db: Path) -> dict[str, int]:
    with sqlite3.connect(db) as con:
        query = "SELECT t.name, COUNT(*) FROM messages m JOIN topics t ON m.topic_id = t.id GROUP BY t.name"
        return {stream_name(name): n for name, n in con.execute(query)}


def copy_bag(source: Path, tmp_path: Path) -> Path:
    folder = tmp_path / source.name
    shutil.copytree(source, folder)
    folder.chmod(0o755)
    for file in folder.iterdir():
        file.chmod(0o644)
    return folder


@real
def test_ros2_mcap_storage_cut_is_an_exact_loss_against_metadata(tmp_path: Path) -> None:
    folder = copy_bag(REAL / "ros2bag" / "mcap" / "wbag", tmp_path)
    victim = folder / "wbag_2.mcap"
    others: collections.Counter[str] = collections.Counter()
    for file in sorted(folder.glob("*.mcap")):
        if file != victim:
            others.update(library_counts(file))
    data = victim.read_bytes()
    ((offset, in_victim),) = library_chunks(data)
    length = int.from_bytes(data[offset + 1 : offset + 9], "little")
    victim.write_bytes(data[: offset + length // 2])  # half-way through its one chunk (one zstd block)
    read = Read(ros2, folder)
    expected = metadata_counts(folder)
    assert expected == dict(others + in_victim)
    assert dict(read.rows) == dict(others)  # a zstd block decodes only whole: nothing of the cut one
    assert read.losses == exact_losses(expected, dict(others))
    assert all("counts announced by metadata.yaml" in read.message_of(s) for s in expected)


@real
def test_ros2_sqlite_message_of_an_undeclared_topic_is_counted(tmp_path: Path) -> None:
    folder = copy_bag(REAL / "ros2bag" / "sqlite3" / "wbag", tmp_path)
    with sqlite3.connect(folder / "wbag_2.db3") as con:
        (aaa,) = con.execute("SELECT id FROM topics WHERE name = 'AAA'").fetchone()
        ids = [row[0] for row in con.execute("SELECT id FROM messages WHERE topic_id = ? LIMIT 7", (aaa,))]
        con.executemany("UPDATE messages SET topic_id = 99 WHERE id = ?", [(i,) for i in ids])
    with sqlite3.connect(folder / "wbag_1.db3") as con:  # and 5 BBB messages gone without a trace
        con.execute(
            "DELETE FROM messages WHERE id IN (SELECT m.id FROM messages m JOIN topics t "
            "ON m.topic_id = t.id WHERE t.name = 'BBB' LIMIT 5)"
        )
    read = Read(ros2, folder)
    expected = metadata_counts(folder)
    stored = collections.Counter()
    for db in folder.glob("*.db3"):
        stored.update(sqlite_counts(db))
    assert stored["AAA"] == expected["AAA"] - 7 and stored["BBB"] == expected["BBB"] - 5
    assert dict(read.rows) == dict(stored)
    assert read.losses == {
        "AAA": Loss("messages", expected["AAA"] - 7, expected["AAA"], "AAA"),
        "BBB": Loss("messages", expected["BBB"] - 5, expected["BBB"], "BBB"),
    }
    assert "7 messages of topic ids the storage does not declare (99) skipped" in read.message_of("AAA")


def test_ros2_compressed_message_with_a_bogus_frame_size(tmp_path: Path) -> None:
    folder = tmp_path / "bag"
    writer = Bag2Writer(folder, version=8)
    writer.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
    with writer:
        conn = writer.add_connection("/text", "std_msgs/msg/String", typestore=HUMBLE)
        for i in range(20):
            writer.write(conn, T0 + i, string_cdr(f"message {i}"))
    (db,) = folder.glob("*.db3")
    payload = string_cdr("message 3")
    block = struct.pack("<I", (len(payload) << 3) | 1)[:3]  # last block, raw, its size
    frame = b"\x28\xb5\x2f\xfd\xe0" + struct.pack("<Q", 1 << 40) + block + payload  # declares 1 TiB
    with sqlite3.connect(db) as con:
        con.execute("UPDATE messages SET data = ? WHERE timestamp = ?", (frame, T0 + 3))
    result = read_in_one_more_gib("ros2", folder)
    assert result["rows"] == {"text": 19, "text.raw": 1} and result["losses"] == []
    assert any("1 of 20 messages do not decode" in n for n in result["notices"])


# ------------------------------------------------------------------------------------ byte-flip fuzz

FUZZ = [
    (mcap_file, "mcap/lichtblick/example_logs.mcap", None),
    (ros1, "ros1bag/rosbag.js/example-unsorted-chunks.bag", None),
    (ros2, "ros2bag/sqlite3/talker", "talker.db3"),
    (ros2, "ros2bag/mcap/talker", "talker.mcap"),
]


def fuzz_outcome(module: Any, path: Path, intact: collections.Counter[str]) -> str:
    """``ok`` (nothing lost), ``counted`` (every shortfall reported, exactly) or ``error``; asserts
    that nothing else happens (a library exception, an uncounted or miscounted loss)."""
    try:
        read = Read(module, path)
    except IngestError as exc:
        assert exc.reader == module.NAME
        return "error"
    losses = read.losses
    for stream, n in intact.items():
        if read.rows[stream] < n:
            assert stream in losses, f"uncounted loss in {stream}: {read.rows[stream]} of {n}"
    for stream, loss in losses.items():
        assert loss.kept == read.rows[stream]
        assert loss.expected in (None, intact[stream]) or stream not in intact
    return "counted" if losses else "ok"


@real
@pytest.mark.parametrize(("module", "name", "file"), FUZZ, ids=[name for _, name, _ in FUZZ])
def test_byte_flips_end_in_success_a_clean_error_or_a_counted_loss(
    module: Any, name: str, file: str | None, tmp_path: Path
) -> None:
    source = REAL / name
    if source.is_dir():
        path = copy_bag(source, tmp_path)
        victim = path / str(file)
    else:
        path = victim = tmp_path / source.name
        shutil.copyfile(source, path)
    intact = Read(module, path)
    assert intact.losses == {}
    data = victim.read_bytes()
    rng = np.random.default_rng(2024)
    outcomes: collections.Counter[str] = collections.Counter()
    for _ in range(30):
        damaged = bytearray(data)
        damaged[int(rng.integers(0, len(data)))] ^= int(rng.integers(1, 256))
        victim.write_bytes(bytes(damaged))
        outcomes[fuzz_outcome(module, path, intact.rows)] += 1
    assert sum(outcomes.values()) == 30


def test_cut_bag_with_nothing_left_is_a_clean_error(two_topic_bag: Path, tmp_path: Path) -> None:
    with pytest.raises(TruncatedFile) as info:
        Read(ros1, damaged_copy(two_topic_bag, tmp_path, lambda d: d.__delitem__(slice(4200, None))))
    assert info.value.reader == "ros1" and info.value.offset is not None
