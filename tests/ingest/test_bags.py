"""MCAP, ROS 1 bag and ROS 2 bag readers: real files, files written here with the reference libraries,
and damaged files. Every count and value is checked against the file's own structure or a reference
library (mcap, mcap-ros2-support, mcap-protobuf-support, rosbags, sqlite3)."""

from __future__ import annotations

import collections
import json
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pytest
from google.protobuf import struct_pb2, timestamp_pb2
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_protobuf.writer import Writer as ProtobufWriter
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory
from mcap_ros2.writer import Writer as Ros2McapWriter
from rosbags.rosbag1 import Reader as Bag1Reader
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2 import Writer as Bag2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from ingest.errors import CorruptRecord, IngestError, TruncatedFile
from ingest.model import SOURCE_CHANNEL_KEY, TIME_REFERENCE_KEY, TIME_UNIX, UNIT_KEY, ReadContext
from ingest.readers import mcap_file, ros1, ros2
from ingest.readers.flatten import stream_name

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real"
CONFORMANCE = REAL / "mcap" / "conformance"
real = pytest.mark.skipif(not REAL.is_dir(), reason=f"real data folder {REAL} is absent")

HUMBLE = get_typestore(Stores.ROS2_HUMBLE)
NOETIC = get_typestore(Stores.ROS1_NOETIC)
T0 = 1_700_000_000_123_456_789


def read_all(module: Any, path: Path, chunk_rows: int = 1_000_000) -> tuple[dict[str, pa.Table], list[str]]:
    """Every stream of ``path`` as one table (chunks concatenated), and the notice messages."""
    ctx = ReadContext(chunk_rows=chunk_rows)
    parts: dict[str, list[pa.Table]] = collections.defaultdict(list)
    for chunk in module.read(path, ctx):
        assert chunk.table.column_names[0] == "time_ns"
        assert chunk.table.schema.field("time_ns").type == pa.int64()
        if parts[chunk.stream]:
            assert chunk.table.schema == parts[chunk.stream][0].schema, (
                "chunks of one stream differ in schema"
            )
        parts[chunk.stream].append(chunk.table)
    return {name: pa.concat_tables(tables) for name, tables in parts.items()}, [
        n.message for n in ctx.notices
    ]


def check_metadata(table: pa.Table, topic: str) -> None:
    assert table.schema.metadata[TIME_REFERENCE_KEY] == TIME_UNIX
    for fld in table.schema:
        assert fld.metadata[UNIT_KEY] == (b"ns" if fld.name.endswith("time_ns") else b"")
        if not fld.name.endswith("time_ns"):
            assert fld.metadata[SOURCE_CHANNEL_KEY] == f"{topic}/{fld.name}".encode()


# --------------------------------------------------------------------------- MCAP conformance suite

CONFORMANCE_FILES = sorted(CONFORMANCE.glob("*/*.mcap")) if CONFORMANCE.is_dir() else []


def expected_messages(spec: Path) -> dict[str, list[tuple[int, int, bytes]]]:
    """Messages per stream listed in a conformance ``.json``: (log time, publish time, data)."""
    topics: dict[str, str] = {}
    out: dict[str, list[tuple[int, int, bytes]]] = collections.defaultdict(list)
    for record in json.loads(spec.read_text())["records"]:
        fields = dict(record["fields"])
        if record["type"] == "Channel":
            topics[fields["id"]] = fields["topic"]
        elif record["type"] == "Message":
            out[stream_name(topics[fields["channel_id"]])].append(
                (int(fields["log_time"]), int(fields["publish_time"]), bytes(int(b) for b in fields["data"]))
            )
    return out


@real
def test_conformance_suite_is_complete() -> None:
    assert len(CONFORMANCE_FILES) == 416
    assert all(p.with_suffix(".json").is_file() for p in CONFORMANCE_FILES)


@real
@pytest.mark.parametrize("path", CONFORMANCE_FILES, ids=[p.stem for p in CONFORMANCE_FILES])
def test_conformance(path: Path) -> None:
    want = expected_messages(path.with_suffix(".json"))
    tables, notices = read_all(mcap_file, path)
    got = {
        name: sorted(
            zip(
                t["time_ns"].to_pylist(), t["publish_time_ns"].to_pylist(), t["data"].to_pylist(), strict=True
            )
        )
        for name, t in tables.items()
    }
    assert got == {name: sorted(messages) for name, messages in want.items()}
    for table in tables.values():
        assert table["time_ns"].to_pylist() == sorted(table["time_ns"].to_pylist())
        assert set(table.column_names) == {
            "time_ns",
            "publish_time_ns",
            "data",
            "schema_name",
            "message_encoding",
        }
    # The suite's messages use made-up encodings: each topic is kept raw and says so.
    assert len(notices) == len(want)


# ----------------------------------------------------------------------------- real MCAP files


def library_messages(path: Path, factories: list[Any]) -> list[tuple[str, int, Any]]:
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=factories)
        return [
            (channel.topic, message.log_time, decoded)
            for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True)
        ]


@real
def test_keelson_protobuf_matches_library() -> None:
    path = REAL / "mcap" / "keelson" / "test.mcap"
    tables, notices = read_all(mcap_file, path)
    assert notices == []
    want = library_messages(path, [ProtobufDecoderFactory()])
    by_topic: dict[str, list[tuple[int, Any]]] = collections.defaultdict(list)
    for topic, log_time, decoded in want:
        by_topic[topic].append((log_time, decoded))
    assert set(tables) == {stream_name(t) for t in by_topic}
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None
    assert sum(t.num_rows for t in tables.values()) == len(want) == summary.statistics.message_count
    for topic, messages in by_topic.items():
        table = tables[stream_name(topic)]
        check_metadata(table, topic)
        assert table["time_ns"].to_pylist() == [t for t, _ in messages]
        assert table["timestamp.seconds"].to_pylist() == [m.timestamp.seconds for _, m in messages]
        assert table["timestamp.nanos"].to_pylist() == [m.timestamp.nanos for _, m in messages]
        assert table["value"].to_pylist() == [m.value for _, m in messages]


@real
@pytest.mark.parametrize("name", ["custom-camera-model.mcap", "example.mcap", "example_logs.mcap"])
def test_lichtblick_json_matches_library(name: str) -> None:
    path = REAL / "mcap" / "lichtblick" / name
    tables, notices = read_all(mcap_file, path)
    assert notices == []
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        counts = {
            summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()
        }
        raw = [
            (c.topic, m.log_time, json.loads(m.data)) for _, c, m in reader.iter_messages(log_time_order=True)
        ]
    assert {name: t.num_rows for name, t in tables.items()} == {stream_name(t): n for t, n in counts.items()}
    for topic in counts:
        table = tables[stream_name(topic)]
        check_metadata(table, topic)
        messages = [(t, m) for top, t, m in raw if top == topic]
        assert table["time_ns"].to_pylist() == [t for t, _ in messages]
        first = messages[0][1]
        for key, value in first.items():
            if isinstance(value, dict):
                for sub in value:
                    assert table[f"{key}.{sub}"].to_pylist() == [m[key][sub] for _, m in messages]
            else:
                assert table[key].to_pylist() == [m[key] for _, m in messages]


# ------------------------------------------------------------------------------------ ROS 1 bags


def rosbags_bag1(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """Messages per topic decoded by rosbags with each connection's embedded definition."""
    out: dict[str, list[tuple[int, Any]]] = collections.defaultdict(list)
    with Bag1Reader(path) as reader:
        stores = {}
        for conn in reader.connections:
            store = get_typestore(Stores.EMPTY)
            store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
            stores[conn.id] = store
        for conn, timestamp, data in reader.messages():
            out[conn.topic].append((timestamp, stores[conn.id].deserialize_ros1(data, conn.msgtype)))
    return out


@real
@pytest.mark.parametrize("name", ["example.bag", "example-bz2.bag", "example-lz4.bag"])
def test_ros1_bags_match_rosbags(name: str) -> None:
    path = REAL / "ros1bag" / "rosbag.js" / name
    tables, notices = read_all(ros1, path)
    assert notices == []
    want = rosbags_bag1(path)
    assert {n: t.num_rows for n, t in tables.items()} == {stream_name(t): len(m) for t, m in want.items()}
    assert sum(t.num_rows for t in tables.values()) == 8647
    for topic, messages in want.items():
        table = tables[stream_name(topic)]
        check_metadata(table, topic)
        assert table["time_ns"].to_pylist() == [t for t, _ in messages]
    pose = tables["turtle1.pose"]
    for column in ("x", "y", "theta", "linear_velocity", "angular_velocity"):
        assert pose[column].to_pylist() == [getattr(m, column) for _, m in want["/turtle1/pose"]]
    assert pose.schema.field("x").type == pa.float32()
    rosout = tables["rosout"]
    assert rosout["msg"].to_pylist() == [m.msg for _, m in want["/rosout"]]
    assert rosout["header.stamp.nanosec"].to_pylist() == [m.header.stamp.nanosec for _, m in want["/rosout"]]
    assert rosout["topics"].to_pylist() == [list(m.topics) for _, m in want["/rosout"]]
    tf = tables["tf"]
    assert [len(x) for x in tf["transforms"].to_pylist()] == [len(m.transforms) for _, m in want["/tf"]]
    first = tf["transforms"][0].as_py()[0]
    expected = want["/tf"][0][1].transforms[0]
    assert first["child_frame_id"] == expected.child_frame_id
    assert first["transform"]["translation"]["x"] == expected.transform.translation.x


@real
def test_ros1_bag_without_messages_gives_no_stream() -> None:
    tables, notices = read_all(ros1, REAL / "ros1bag" / "rosbag.js" / "no-messages.bag")
    assert tables == {} and notices == []


@real
def test_ros1_unsorted_chunks_come_out_in_time_order() -> None:
    path = REAL / "ros1bag" / "rosbag.js" / "example-unsorted-chunks.bag"
    tables, _ = read_all(ros1, path)
    want = rosbags_bag1(path)["foo"]
    assert tables["foo"]["time_ns"].to_pylist() == sorted(t for t, _ in want)
    assert tables["foo"]["data"].to_pylist() == [m.data for _, m in sorted(want, key=lambda x: x[0])]


# ------------------------------------------------------------------------------------ ROS 2 bags

ROS2_BAGS = ["bag_with_topics_and_service_events", "cdr_test", "talker", "wbag"]


def storage_counts(folder: Path) -> collections.Counter[str]:
    """Messages per topic counted in the storage files themselves."""
    counts: collections.Counter[str] = collections.Counter()
    for db in sorted(folder.glob("*.db3")):
        with sqlite3.connect(f"file:{db}?mode=ro&immutable=1", uri=True) as con:
            query = (
                "SELECT t.name, COUNT(*) FROM messages m JOIN topics t ON m.topic_id = t.id GROUP BY t.name"
            )
            counts.update(dict(con.execute(query)))
    for file in sorted(folder.glob("*.mcap")):
        with open(file, "rb") as stream:
            summary = make_reader(stream).get_summary()
        assert summary is not None and summary.statistics is not None
        for cid, n in summary.statistics.channel_message_counts.items():
            counts[summary.channels[cid].topic] += n
    return counts


@real
@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
@pytest.mark.parametrize("name", ROS2_BAGS)
def test_ros2_bags_match_storage(storage: str, name: str) -> None:
    folder = REAL / "ros2bag" / storage / name
    assert ros2.can_read(folder)
    tables, notices = read_all(ros2, folder)
    counts = storage_counts(folder)
    assert {n: t.num_rows for n, t in tables.items()} == {stream_name(t): c for t, c in counts.items()}
    for topic in counts:
        check_metadata(tables[stream_name(topic)], topic)
    assert not any("undecoded" in n or "raw bytes" in n for n in notices)  # every message decodes
    metadata_disagrees = [n for n in notices if "metadata.yaml disagrees" in n]
    assert len(metadata_disagrees) == (1 if name == "wbag" else 0)


@real
@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_wbag_trusts_storage_over_metadata(storage: str) -> None:
    folder = REAL / "ros2bag" / storage / "wbag"
    tables, notices = read_all(ros2, folder)
    assert len(tables) == 8
    times = np.concatenate([t["time_ns"].to_numpy() for t in tables.values()])
    assert (times.min(), times.max()) == (1000, 2998)  # metadata.yaml claims 2623 + 411
    (notice,) = [n for n in notices if "metadata.yaml" in n]
    assert "starting time 2623 ns listed, first message at 1000 ns" in notice
    for table in tables.values():
        assert all(s.startswith("Hello, world! ") for s in table["data"].to_pylist())


@real
def test_ros2_sqlite_and_mcap_storage_agree() -> None:
    for name in ROS2_BAGS:
        sql, _ = read_all(ros2, REAL / "ros2bag" / "sqlite3" / name)
        mc, _ = read_all(ros2, REAL / "ros2bag" / "mcap" / name)
        assert set(sql) == set(mc)
        for stream, table in sql.items():
            other = mc[stream].drop_columns(["publish_time_ns"])
            if name in ("talker", "wbag", "bag_with_topics_and_service_events"):
                # separate recordings of the same program: same columns, same payload texts
                assert table.schema.names == other.schema.names
                continue
            assert table.equals(other)


@real
def test_ros2_wrong_embedded_definition_falls_back_to_rosbags_type() -> None:
    tables, notices = read_all(ros2, REAL / "ros2bag" / "sqlite3" / "talker")
    # talker.db3 stores "uint8 level" as the definition of rcl_interfaces/msg/Log
    assert any("rcl_interfaces/msg/Log" in n and "rosbags default ROS 2 definition" in n for n in notices)
    with sqlite3.connect(
        f"file:{REAL / 'ros2bag/sqlite3/talker/talker.db3'}?mode=ro&immutable=1", uri=True
    ) as con:
        rows = con.execute(
            "SELECT m.timestamp, m.data FROM messages m JOIN topics t ON t.id = m.topic_id "
            "WHERE t.name = '/rosout' ORDER BY m.timestamp"
        ).fetchall()
    latest = get_typestore(Stores.LATEST)
    logs = [latest.deserialize_cdr(data, "rcl_interfaces/msg/Log") for _, data in rows]
    rosout = tables["rosout"]
    assert rosout["time_ns"].to_pylist() == [t for t, _ in rows]
    assert rosout["msg"].to_pylist() == [m.msg for m in logs]
    assert rosout["line"].to_pylist() == [m.line for m in logs]
    assert tables["topic"]["data"].to_pylist() == [f"Hello, world! {i}" for i in range(10)]


@real
@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_service_events_decoded_from_srv_definition(storage: str) -> None:
    tables, _ = read_all(ros2, REAL / "ros2bag" / storage / "bag_with_topics_and_service_events")
    for name in ("test_service1._service_event", "test_service2._service_event"):
        table = tables[name]
        kinds = table["info.event_type"].to_pylist()
        requests = [len(x) for x in table["request"].to_pylist()]
        responses = [len(x) for x in table["response"].to_pylist()]
        # client-side events: REQUEST_SENT (0) carries the request, RESPONSE_RECEIVED (3) the response
        assert sorted(kinds) == [0, 0, 3, 3]
        assert requests == [1 if k < 2 else 0 for k in kinds]
        assert responses == [0 if k < 2 else 1 for k in kinds]
        assert table.schema.field("request").type.value_type.field("string_value").type == pa.string()


@real
def test_ros2_lone_db3_file() -> None:
    path = REAL / "ros2bag" / "sqlite3" / "cdr_test" / "cdr_test_0.db3"
    assert ros2.can_read(path)
    tables, _ = read_all(ros2, path)
    assert {n: t.num_rows for n, t in tables.items()} == {"test_topic": 3, "array_topic": 4}
    arrays = tables["array_topic"]
    assert [f"bool_values.{i}" in arrays.column_names for i in range(3)] == [True] * 3
    assert arrays.schema.field("float64_values.0").type == pa.float64()


# ----------------------------------------------------------------------------- files written here


def imu_messages(n: int) -> list[dict[str, Any]]:
    rng = np.random.default_rng(7)
    out = []
    for i in range(n):
        t = T0 + i * 10_000_000
        out.append(
            {
                "header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": f"imu{i % 3}"},
                "orientation": dict(zip("xyzw", rng.normal(size=4).tolist(), strict=True)),
                "orientation_covariance": rng.normal(size=9).tolist(),
                "angular_velocity": dict(zip("xyz", rng.normal(size=3).tolist(), strict=True)),
                "angular_velocity_covariance": rng.normal(size=9).tolist(),
                "linear_acceleration": dict(zip("xyz", rng.normal(size=3).tolist(), strict=True)),
                "linear_acceleration_covariance": rng.normal(size=9).tolist(),
            }
        )
    return out


def check_imu(table: pa.Table, messages: list[dict[str, Any]], times: list[int]) -> None:
    assert table["time_ns"].to_pylist() == times
    assert table["header.stamp.sec"].to_pylist() == [m["header"]["stamp"]["sec"] for m in messages]
    assert table["header.stamp.nanosec"].to_pylist() == [m["header"]["stamp"]["nanosec"] for m in messages]
    assert table["header.frame_id"].to_pylist() == [m["header"]["frame_id"] for m in messages]
    for group, axes in (("orientation", "xyzw"), ("angular_velocity", "xyz"), ("linear_acceleration", "xyz")):
        for axis in axes:
            assert table[f"{group}.{axis}"].to_pylist() == [m[group][axis] for m in messages]
        for index in range(9):
            column = table[f"{group}_covariance.{index}"]
            assert column.type == pa.float64()
            assert column.to_pylist() == [m[f"{group}_covariance"][index] for m in messages]


def test_written_mcap_ros2_imu(tmp_path: Path) -> None:
    path = tmp_path / "imu.mcap"
    messages = imu_messages(250)
    times = [T0 + i * 10_000_000 for i in range(250)]
    msgdef, _ = HUMBLE.generate_msgdef("sensor_msgs/msg/Imu", ros_version=2)
    with open(path, "wb") as stream, Ros2McapWriter(stream, chunk_size=4096) as writer:
        schema = writer.register_msgdef("sensor_msgs/msg/Imu", msgdef)
        for t, message in zip(times, messages, strict=True):
            writer.write_message("/imu/data", schema, message, log_time=t, publish_time=t + 5)
    assert mcap_file.can_read(path)
    tables, notices = read_all(mcap_file, path, chunk_rows=100)
    assert notices == [] and set(tables) == {"imu.data"}
    table = tables["imu.data"]
    check_metadata(table, "/imu/data")
    check_imu(table, messages, times)
    assert table["publish_time_ns"].to_pylist() == [t + 5 for t in times]
    decoded = library_messages(path, [Ros2DecoderFactory()])
    assert table["linear_acceleration.x"].to_pylist() == [m.linear_acceleration.x for _, _, m in decoded]


@pytest.mark.parametrize("compression", [None, "bz2", "lz4"])
def test_written_ros1_bag(tmp_path: Path, compression: str | None) -> None:
    path = tmp_path / "imu.bag"
    messages = imu_messages(120)
    times = [T0 + i * 10_000_000 for i in range(120)]
    imu = NOETIC.types["sensor_msgs/msg/Imu"]
    header, time = NOETIC.types["std_msgs/msg/Header"], NOETIC.types["builtin_interfaces/msg/Time"]
    vector, quaternion = (
        NOETIC.types["geometry_msgs/msg/Vector3"],
        NOETIC.types["geometry_msgs/msg/Quaternion"],
    )
    writer = Bag1Writer(path)
    if compression:
        writer.set_compression(getattr(Bag1Writer.CompressionFormat, compression.upper()))
    with writer:
        conn = writer.add_connection("/imu/data", "sensor_msgs/msg/Imu", typestore=NOETIC)
        for seq, (t, m) in enumerate(zip(times, messages, strict=True)):
            msg = imu(
                header=header(seq=seq, stamp=time(**m["header"]["stamp"]), frame_id=m["header"]["frame_id"]),
                orientation=quaternion(**m["orientation"]),
                orientation_covariance=np.array(m["orientation_covariance"]),
                angular_velocity=vector(**m["angular_velocity"]),
                angular_velocity_covariance=np.array(m["angular_velocity_covariance"]),
                linear_acceleration=vector(**m["linear_acceleration"]),
                linear_acceleration_covariance=np.array(m["linear_acceleration_covariance"]),
            )
            writer.write(conn, t, NOETIC.serialize_ros1(msg, "sensor_msgs/msg/Imu"))
    assert ros1.can_read(path) and not mcap_file.can_read(path)
    tables, notices = read_all(ros1, path, chunk_rows=50)
    assert notices == []
    table = tables["imu.data"]
    check_metadata(table, "/imu/data")
    check_imu(table, messages, times)
    assert table["header.seq"].to_pylist() == list(range(120))


def ros2_imu_objects(messages: list[dict[str, Any]]) -> list[Any]:
    types = HUMBLE.types
    out = []
    for m in messages:
        out.append(
            types["sensor_msgs/msg/Imu"](
                header=types["std_msgs/msg/Header"](
                    stamp=types["builtin_interfaces/msg/Time"](**m["header"]["stamp"]),
                    frame_id=m["header"]["frame_id"],
                ),
                orientation=types["geometry_msgs/msg/Quaternion"](**m["orientation"]),
                orientation_covariance=np.array(m["orientation_covariance"]),
                angular_velocity=types["geometry_msgs/msg/Vector3"](**m["angular_velocity"]),
                angular_velocity_covariance=np.array(m["angular_velocity_covariance"]),
                linear_acceleration=types["geometry_msgs/msg/Vector3"](**m["linear_acceleration"]),
                linear_acceleration_covariance=np.array(m["linear_acceleration_covariance"]),
            )
        )
    return out


def write_ros2_bag(folder: Path, storage: StoragePlugin, n: int) -> tuple[list[dict[str, Any]], list[int]]:
    messages = imu_messages(n)
    times = [T0 + i * 10_000_000 for i in range(n)]
    with Bag2Writer(folder, version=8, storage_plugin=storage) as writer:
        imu = writer.add_connection("/imu/data", "sensor_msgs/msg/Imu", typestore=HUMBLE)
        text = writer.add_connection("/status", "std_msgs/msg/String", typestore=HUMBLE)
        for i, (t, msg) in enumerate(zip(times, ros2_imu_objects(messages), strict=True)):
            writer.write(imu, t, HUMBLE.serialize_cdr(msg, "sensor_msgs/msg/Imu"))
            if i % 10 == 0:
                status = HUMBLE.types["std_msgs/msg/String"](data=f"status {i} ✓")
                writer.write(text, t + 1, HUMBLE.serialize_cdr(status, "std_msgs/msg/String"))
    return messages, times


@pytest.mark.parametrize("storage", [StoragePlugin.SQLITE3, StoragePlugin.MCAP])
def test_written_ros2_bag(tmp_path: Path, storage: StoragePlugin) -> None:
    folder = tmp_path / "bag"
    messages, times = write_ros2_bag(folder, storage, 90)
    assert ros2.can_read(folder)
    tables, notices = read_all(ros2, folder)
    assert notices == []
    check_imu(tables["imu.data"], messages, times)
    check_metadata(tables["imu.data"], "/imu/data")
    assert tables["status"]["data"].to_pylist() == [f"status {i} ✓" for i in range(0, 90, 10)]
    assert tables["status"]["time_ns"].to_pylist() == [times[i] + 1 for i in range(0, 90, 10)]


def test_written_json_mcap(tmp_path: Path) -> None:
    path = tmp_path / "json.mcap"
    messages = [
        {
            "speed": 1.5 * i,
            "gear": i % 5,
            "ok": i % 2 == 0,
            "label": f"m{i}",
            "pos": {"x": i, "y": -i},
            "hist": [i] * i,
        }
        for i in range(30)
    ]
    with open(path, "wb") as stream:
        writer = McapWriter(stream, chunk_size=512, compression=CompressionType.LZ4)
        writer.start()
        schema = writer.register_schema("Vehicle", "jsonschema", json.dumps({"type": "object"}).encode())
        channel = writer.register_channel("/vehicle/state", "json", schema)
        bare = writer.register_channel("/vehicle/raw", "json", 0)
        for i, message in enumerate(messages):
            writer.add_message(channel, T0 + i, json.dumps(message).encode(), T0 + i)
            writer.add_message(bare, T0 + i, json.dumps(i).encode(), T0 + i)
        writer.finish()
    tables, notices = read_all(mcap_file, path)
    assert notices == []
    state = tables["vehicle.state"]
    check_metadata(state, "/vehicle/state")
    for key in ("speed", "gear", "ok", "label", "hist"):
        assert state[key].to_pylist() == [m[key] for m in messages]
    assert state["pos.x"].to_pylist() == list(range(30)) and state["pos.y"].to_pylist() == [
        -i for i in range(30)
    ]
    assert tables["vehicle.raw"]["value"].to_pylist() == list(range(30))


def test_written_protobuf_mcap(tmp_path: Path) -> None:
    path = tmp_path / "proto.mcap"
    stamps, structs = [], []
    for i in range(40):
        stamp = timestamp_pb2.Timestamp(seconds=1_700_000_000 + i, nanos=i * 1000)
        value = struct_pb2.Struct()
        value.update({"name": f"tire{i}", "pressure": 200.0 + i, "nested": {"a": i}})
        stamps.append(stamp)
        structs.append(value)
    with open(path, "wb") as stream, ProtobufWriter(stream) as writer:
        for i, (stamp, value) in enumerate(zip(stamps, structs, strict=True)):
            writer.write_message("/clock", stamp, log_time=T0 + i, publish_time=T0 + i)
            writer.write_message("/tire/info", value, log_time=T0 + i, publish_time=T0 + i)
    tables, notices = read_all(mcap_file, path)
    assert notices == []
    clock = tables["clock"]
    assert clock["seconds"].to_pylist() == [s.seconds for s in stamps]
    assert clock["nanos"].to_pylist() == [s.nanos for s in stamps]
    assert clock.schema.field("seconds").type == pa.int64()
    info = tables["tire.info"]
    entries = [dict(row) for row in info["fields"].to_pylist()]
    assert [e["name"]["string_value"] for e in entries] == [f"tire{i}" for i in range(40)]
    assert [e["pressure"]["number_value"] for e in entries] == [200.0 + i for i in range(40)]
    # Value -> Struct -> Value is recursive: the nested struct is kept as its protobuf bytes
    nested = [struct_pb2.Struct.FromString(e["nested"]["struct_value"]) for e in entries]
    assert [n["a"] for n in nested] == [float(i) for i in range(40)]


def test_written_mcap_with_ros1_messages(tmp_path: Path) -> None:
    path = tmp_path / "ros1.mcap"
    msgdef, _ = NOETIC.generate_msgdef("geometry_msgs/msg/TwistStamped", ros_version=1)
    types = NOETIC.types
    speeds = [0.25 * i for i in range(50)]
    with open(path, "wb") as stream:
        writer = McapWriter(stream, chunk_size=1024)
        writer.start(profile="ros1")
        schema = writer.register_schema("geometry_msgs/TwistStamped", "ros1msg", msgdef.encode())
        channel = writer.register_channel("/vbox/velocity", "ros1", schema)
        for i, speed in enumerate(speeds):
            msg = types["geometry_msgs/msg/TwistStamped"](
                header=types["std_msgs/msg/Header"](
                    seq=i,
                    stamp=types["builtin_interfaces/msg/Time"](sec=1_700_000_000, nanosec=i),
                    frame_id="vbox",
                ),
                twist=types["geometry_msgs/msg/Twist"](
                    linear=types["geometry_msgs/msg/Vector3"](x=speed, y=0.0, z=-speed),
                    angular=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.5),
                ),
            )
            data = bytes(NOETIC.serialize_ros1(msg, "geometry_msgs/msg/TwistStamped"))
            writer.add_message(channel, T0 + i, data, T0 + i)
        writer.finish()
    tables, notices = read_all(mcap_file, path)
    assert notices == []
    table = tables["vbox.velocity"]
    assert table["twist.linear.x"].to_pylist() == speeds
    assert table["twist.linear.z"].to_pylist() == [-v for v in speeds]
    assert table["header.seq"].to_pylist() == list(range(50))
    assert table["header.stamp.nanosec"].to_pylist() == list(range(50))


def test_undecodable_messages_are_kept_raw(tmp_path: Path) -> None:
    path = tmp_path / "mixed.mcap"
    msgdef, _ = HUMBLE.generate_msgdef("std_msgs/msg/String", ros_version=2)
    good = HUMBLE.serialize_cdr(HUMBLE.types["std_msgs/msg/String"](data="fine"), "std_msgs/msg/String")
    with open(path, "wb") as stream:
        writer = McapWriter(stream)
        writer.start()
        schema = writer.register_schema("std_msgs/msg/String", "ros2msg", msgdef.encode())
        channel = writer.register_channel("/text", "cdr", schema)
        other = writer.register_channel("/cbor", "cbor", 0)
        for i in range(6):
            writer.add_message(
                channel, T0 + i, bytes(good) if i != 3 else b"\x00\x01\x00\x00\xff\xff", T0 + i
            )
            writer.add_message(other, T0 + i, bytes([i]), T0 + i)
        writer.finish()
    tables, notices = read_all(mcap_file, path)
    assert tables["text"]["data"].to_pylist() == ["fine"] * 5
    raw = tables["text.raw"]
    assert raw["time_ns"].to_pylist() == [T0 + 3]
    assert raw["data"].to_pylist() == [b"\x00\x01\x00\x00\xff\xff"]
    assert raw["schema_name"].to_pylist() == ["std_msgs/msg/String"]
    assert tables["cbor"]["data"].to_pylist() == [bytes([i]) for i in range(6)]
    assert tables["cbor"]["message_encoding"].to_pylist() == ["cbor"] * 6
    assert len(notices) == 2 and any("1 of 6 messages" in n for n in notices)


# -------------------------------------------------------------------------- generated campaign


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("campaign") / "logs"
    subprocess.run(
        [sys.executable, "-m", "pipeline", "generate", "--campaign", "smoke", str(out)],
        check=True,
        capture_output=True,
    )
    return out


def test_generated_nav_files(campaign: Path) -> None:
    mcaps, bags = sorted(campaign.glob("*/nav.mcap")), sorted(campaign.glob("*/nav.bag"))
    assert mcaps and bags
    for path in mcaps:
        tables, notices = read_all(mcap_file, path)
        assert notices == [] and set(tables) == {"imu.data", "vbox.velocity", "vbox.fix"}
        decoded = library_messages(path, [Ros2DecoderFactory()])
        imu = [m for topic, _, m in decoded if topic == "/imu/data"]
        assert tables["imu.data"]["linear_acceleration.y"].to_pylist() == [
            m.linear_acceleration.y for m in imu
        ]
        fix = [m for topic, _, m in decoded if topic == "/vbox/fix"]
        assert tables["vbox.fix"]["latitude"].to_pylist() == [m.latitude for m in fix]
    for path in bags:
        tables, notices = read_all(ros1, path)
        want = rosbags_bag1(path)
        assert notices == [] and {n: t.num_rows for n, t in tables.items()} == {
            stream_name(t): len(m) for t, m in want.items()
        }
        assert tables["vbox.velocity"]["twist.linear.x"].to_pylist() == [
            m.twist.linear.x for _, m in want["/vbox/velocity"]
        ]


# ------------------------------------------------------------------------------------- bad input


@pytest.fixture(scope="module")
def chunked_mcap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("mcap") / "chunked.mcap"
    msgdef, _ = HUMBLE.generate_msgdef("sensor_msgs/msg/Imu", ros_version=2)
    with open(path, "wb") as stream, Ros2McapWriter(stream, chunk_size=2048) as writer:
        schema = writer.register_msgdef("sensor_msgs/msg/Imu", msgdef)
        for i, message in enumerate(imu_messages(200)):
            writer.write_message("/imu/data", schema, message, log_time=T0 + i)
    return path


def mcap_summary_start(data: bytes) -> int:
    """``summary_start`` of the footer (the byte where the data section's records end)."""
    footer = data[-8 - 20 : -8]
    return int.from_bytes(footer[:8], "little")


@pytest.mark.parametrize("fraction", [0.0005, 0.01, 0.2, 0.5, 0.77, 0.95, 0.999])
def test_truncated_mcap_recovers_messages_before_the_cut(
    chunked_mcap: Path, tmp_path: Path, fraction: float
) -> None:
    data = chunked_mcap.read_bytes()
    cut = max(1, int(len(data) * fraction))
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[:cut])
    ctx = ReadContext()
    try:
        chunks = list(mcap_file.read(path, ctx))
    except TruncatedFile as exc:
        assert exc.path == path and exc.reader == "mcap" and exc.offset is not None
        assert fraction < 0.2
        return
    rows = sum(c.table.num_rows for c in chunks)
    assert 0 < rows <= 200
    assert rows < 200 or fraction > 0.9  # the summary may be cut without losing messages
    assert any("byte" in n.message and f"{rows} messages read" in n.message for n in ctx.notices)
    times = np.concatenate([c.table["time_ns"].to_numpy() for c in chunks])
    assert times.tolist() == [T0 + i for i in range(rows)]  # exactly the messages before the cut


@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE])
def test_truncated_single_chunk_mcap_recovers_the_chunk_start(
    tmp_path: Path, compression: CompressionType
) -> None:
    path = tmp_path / "one_chunk.mcap"
    msgdef, _ = HUMBLE.generate_msgdef("std_msgs/msg/String", ros_version=2)
    text = HUMBLE.types["std_msgs/msg/String"]
    rng = np.random.default_rng(11)
    with open(path, "wb") as stream:  # incompressible payloads: the cut falls mid-way in the records
        writer = McapWriter(stream, chunk_size=10**8, compression=compression)
        writer.start(profile="ros2")
        channel = writer.register_channel(
            "/text", "cdr", writer.register_schema("std_msgs/msg/String", "ros2msg", msgdef.encode())
        )
        for i in range(3000):
            payload = f"{i:05d} " + rng.bytes(30).hex()
            writer.add_message(
                channel,
                T0 + i,
                bytes(HUMBLE.serialize_cdr(text(data=payload), "std_msgs/msg/String")),
                T0 + i,
            )
        writer.finish()
    data = path.read_bytes()
    assert len(chunk_offsets(data)) == 1
    path.write_bytes(data[: len(data) // 2])
    tables, notices = read_all(mcap_file, path)
    rows = tables["text"].num_rows
    assert 500 < rows < 3000
    assert [int(s[:5]) for s in tables["text"]["data"].to_pylist()] == list(range(rows))
    assert len(notices) == 1 and f"{rows} messages recovered from its first part" in notices[0]


def test_mcap_without_summary_or_footer(chunked_mcap: Path, tmp_path: Path) -> None:
    data = chunked_mcap.read_bytes()
    path = tmp_path / "nosummary.mcap"
    path.write_bytes(data[: mcap_summary_start(data)])
    tables, notices = read_all(mcap_file, path)
    assert tables["imu.data"].num_rows == 200
    assert len(notices) == 1 and "without a footer" in notices[0] and "200 messages read" in notices[0]


def chunk_offsets(data: bytes) -> list[int]:
    """Byte offsets of the Chunk records, from the file's summary (mcap library)."""
    import io

    summary = make_reader(io.BytesIO(data)).get_summary()
    assert summary is not None
    return [index.chunk_start_offset for index in summary.chunk_indexes]


def test_flipped_byte_in_a_chunk_skips_that_chunk(chunked_mcap: Path, tmp_path: Path) -> None:
    data = bytearray(chunked_mcap.read_bytes())
    offsets = chunk_offsets(bytes(data))
    assert len(offsets) > 3
    target = offsets[2]
    data[target + 60] ^= 0xFF  # inside the compressed records of the third chunk
    path = tmp_path / "flipped.mcap"
    path.write_bytes(bytes(data))
    tables, notices = read_all(mcap_file, path)
    assert 0 < tables["imu.data"].num_rows < 200
    assert any(f"at byte {target}" in n and "chunk" in n for n in notices)


def test_flipped_byte_in_the_only_chunk_raises(tmp_path: Path) -> None:
    path = tmp_path / "single.mcap"
    msgdef, _ = HUMBLE.generate_msgdef("sensor_msgs/msg/Imu", ros_version=2)
    with open(path, "wb") as stream, Ros2McapWriter(stream) as writer:
        schema = writer.register_msgdef("sensor_msgs/msg/Imu", msgdef)
        for i, message in enumerate(imu_messages(20)):
            writer.write_message("/imu/data", schema, message, log_time=T0 + i)
    data = bytearray(path.read_bytes())
    (offset,) = chunk_offsets(bytes(data))
    data[offset + 80] ^= 0x55
    path.write_bytes(bytes(data))
    with pytest.raises(CorruptRecord) as info:
        list(mcap_file.read(path, ReadContext()))
    assert info.value.offset == offset and "chunk" in info.value.reason


def test_random_byte_flips_never_escape_as_library_errors(chunked_mcap: Path, tmp_path: Path) -> None:
    data = chunked_mcap.read_bytes()
    rng = np.random.default_rng(3)
    path = tmp_path / "random.mcap"
    for position in rng.integers(0, len(data), size=60):
        damaged = bytearray(data)
        damaged[position] ^= int(rng.integers(1, 256))
        path.write_bytes(bytes(damaged))
        ctx = ReadContext()
        try:
            rows = sum(c.table.num_rows for c in mcap_file.read(path, ctx))
        except IngestError as exc:
            assert exc.path == path and exc.reader == "mcap"
            continue
        assert rows <= 200


@pytest.mark.parametrize("content", [b"", b"\x89MC", b"\x89MCAP0\r\n", b"not an mcap file at all"])
def test_empty_or_foreign_mcap(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    assert mcap_file.can_read(path) == content.startswith(b"\x89MCAP0\r\n")
    with pytest.raises((TruncatedFile, CorruptRecord)):
        list(mcap_file.read(path, ReadContext()))


@pytest.fixture(scope="module")
def written_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("bag") / "strings.bag"
    writer = Bag1Writer(path)
    writer.chunk_threshold = 512
    with writer:
        conn = writer.add_connection("/text", "std_msgs/msg/String", typestore=NOETIC)
        for i in range(300):
            msg = NOETIC.types["std_msgs/msg/String"](data=f"message {i:04d}")
            writer.write(conn, T0 + i, NOETIC.serialize_ros1(msg, "std_msgs/msg/String"))
    return path


@pytest.mark.parametrize("fraction", [0.001, 0.05, 0.3, 0.6, 0.8, 0.99])
def test_truncated_ros1_bag(written_bag: Path, tmp_path: Path, fraction: float) -> None:
    data = written_bag.read_bytes()
    path = tmp_path / "cut.bag"
    path.write_bytes(data[: int(len(data) * fraction)])
    ctx = ReadContext()
    try:
        chunks = list(ros1.read(path, ctx))
    except TruncatedFile as exc:
        assert exc.path == path and exc.reader == "ros1"
        assert fraction < 0.3
        return
    table = pa.concat_tables([c.table for c in chunks])
    assert 0 < table.num_rows <= 300
    assert table["data"].to_pylist() == [f"message {i:04d}" for i in range(table.num_rows)]
    assert any(f"{table.num_rows} messages read" in n.message for n in ctx.notices)


@pytest.mark.parametrize("compression", [None, "bz2", "lz4"])
def test_truncated_ros1_bag_with_one_chunk(tmp_path: Path, compression: str | None) -> None:
    path = tmp_path / "one_chunk.bag"
    rng = np.random.default_rng(13)
    writer = Bag1Writer(path)
    if compression:
        writer.set_compression(getattr(Bag1Writer.CompressionFormat, compression.upper()))
    with writer:  # the default chunk threshold (1 MiB) keeps every message in one chunk
        conn = writer.add_connection("/text", "std_msgs/msg/String", typestore=NOETIC)
        for i in range(3000):
            msg = NOETIC.types["std_msgs/msg/String"](data=f"{i:05d} " + rng.bytes(30).hex())
            writer.write(conn, T0 + i, NOETIC.serialize_ros1(msg, "std_msgs/msg/String"))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    if compression == "bz2":  # a bz2 block (900 kB) decodes only whole: nothing precedes the cut
        with pytest.raises(TruncatedFile) as info:
            read_all(ros1, path)
        assert info.value.offset == 4109 and info.value.reader == "ros1"
        return
    tables, notices = read_all(ros1, path)
    rows = tables["text"].num_rows
    assert 500 < rows < 3000
    assert [int(s[:5]) for s in tables["text"]["data"].to_pylist()] == list(range(rows))
    assert any(f"{rows} messages recovered from its first part" in n for n in notices)


def test_flipped_bytes_in_ros1_bag_never_escape(written_bag: Path, tmp_path: Path) -> None:
    data = written_bag.read_bytes()
    rng = np.random.default_rng(5)
    path = tmp_path / "flipped.bag"
    for position in rng.integers(0, len(data), size=60):
        damaged = bytearray(data)
        damaged[position] ^= int(rng.integers(1, 256))
        path.write_bytes(bytes(damaged))
        try:
            rows = sum(c.table.num_rows for c in ros1.read(path, ReadContext()))
        except IngestError as exc:
            assert exc.path == path and exc.reader == "ros1"
            continue
        assert rows <= 300


@real
def test_ros2_folder_with_a_missing_db3(tmp_path: Path) -> None:
    source = REAL / "ros2bag" / "sqlite3" / "wbag"
    folder = tmp_path / "wbag"
    folder.mkdir()
    for file in source.iterdir():
        if file.name != "wbag_2.db3":
            shutil.copyfile(file, folder / file.name)
    assert ros2.can_read(folder)
    with pytest.raises(IngestError) as info:
        list(ros2.read(folder, ReadContext()))
    assert "wbag_2.db3" in str(info.value) and info.value.reader == "ros2"


def test_ros2_damaged_db3(tmp_path: Path) -> None:
    folder = tmp_path / "bag"
    write_ros2_bag(folder, StoragePlugin.SQLITE3, 40)
    (db,) = folder.glob("*.db3")
    db.write_bytes(db.read_bytes()[:1500])
    with pytest.raises(CorruptRecord) as info:
        list(ros2.read(folder, ReadContext()))
    assert info.value.reader == "ros2" and db.name in str(info.value)


def test_ros2_compressed_bags(tmp_path: Path) -> None:
    for mode in (CompressionMode.FILE, CompressionMode.MESSAGE):
        folder = tmp_path / f"bag_{mode.name.lower()}"
        messages = imu_messages(30)
        times = [T0 + i * 10_000_000 for i in range(30)]
        writer = Bag2Writer(folder, version=8)
        writer.set_compression(mode, CompressionFormat.ZSTD)
        with writer:
            conn = writer.add_connection("/imu/data", "sensor_msgs/msg/Imu", typestore=HUMBLE)
            for t, msg in zip(times, ros2_imu_objects(messages), strict=True):
                writer.write(conn, t, HUMBLE.serialize_cdr(msg, "sensor_msgs/msg/Imu"))
        tables, notices = read_all(ros2, folder)
        assert notices == []
        check_imu(tables["imu.data"], messages, times)
