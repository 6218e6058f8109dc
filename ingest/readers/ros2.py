"""ROS 2 bags: a folder with ``metadata.yaml`` and ``.db3`` (SQLite) or ``.mcap`` storage files.

One stream per topic over all storage files of the bag, one row per message, ``time_ns`` = the
receive timestamp rosbag2 stored (ns since the Unix epoch). Messages are CDR, decoded with the
definitions the storage embeds (the ``message_definitions`` table of newer SQLite bags, the schemas of
MCAP storage); rosbags' built-in ROS 2 types are the fallback for known type names (older bags carry
no definition, and some carry wrong ones). ``metadata.yaml`` says which files make the bag, how they
are compressed and how many messages each topic has: the storage is what is read (a notice says where
its times disagree), and every topic with fewer messages than ``metadata.yaml`` lists (or, without
counts there, than the storage files announce) is a counted loss. A lone ``.db3`` file can be read too.
"""

from __future__ import annotations

import io
import os
import sqlite3
from collections import Counter
from collections.abc import Iterator
from contextlib import closing
from importlib.metadata import version
from pathlib import Path
from typing import Any

import yaml

from ingest.errors import CorruptRecord, IngestError, TruncatedFile, UnsupportedFile
from ingest.model import Chunk, Notice, ReadContext, Reader
from ingest.readers.decompress import decompress_stream
from ingest.readers.flatten import PUBLISH_TIME_COLUMN, Announced, Decoding, Streams, ros_decodings
from ingest.readers.mcap_file import McapDecoders, McapScan

NAME = "ros2"
METADATA = "metadata.yaml"
SQLITE_MAGIC = b"SQLite format 3\x00"
_STORAGE_SUFFIXES = {"sqlite3": ".db3", "mcap": ".mcap"}
_STORAGE_SOURCE = "its storage files"


def _is_bag_folder(path: Path) -> bool:
    meta = path / METADATA
    if not meta.is_file():
        return False
    try:
        with open(meta, "rb") as stream:
            return b"rosbag2_bagfile_information" in stream.read(4096)
    except OSError:
        return False


def _is_db3(path: Path) -> bool:
    try:
        with open(path, "rb") as stream:
            if stream.read(len(SQLITE_MAGIC)) != SQLITE_MAGIC:
                return False
        with closing(_connect(path)) as con:
            tables = {row[0] for row in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    except (OSError, sqlite3.Error):
        return False
    return {"topics", "messages"} <= tables


def can_read(path: Path) -> bool:
    """True for a rosbag2 folder (``metadata.yaml``) or a rosbag2 SQLite file (``topics``, ``messages``)."""
    path = Path(path)
    return _is_bag_folder(path) if path.is_dir() else _is_db3(path)


def _connect(path: Path) -> sqlite3.Connection:
    """Read-only, immutable connection: nothing is written next to the bag (no journal, no lock)."""
    return sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro&immutable=1", uri=True)


def _load_metadata(folder: Path) -> dict[str, Any]:
    meta = folder / METADATA
    try:
        doc = yaml.safe_load(meta.read_text(encoding="utf-8"))
        info = doc["rosbag2_bagfile_information"]
        if not isinstance(info, dict):
            raise TypeError("rosbag2_bagfile_information is not a mapping")
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise CorruptRecord(meta, NAME, f"metadata.yaml cannot be read: {exc}") from exc
    return info


class _Bag:
    """One bag being read: its storage files, shared streams and what it found."""

    def __init__(self, path: Path, ctx: ReadContext, storage: str) -> None:
        self.path = path
        self.ctx = ctx
        self.storage = storage
        extras = (PUBLISH_TIME_COLUMN,) if storage == "mcap" else ()
        self.streams = Streams(path, NAME, ctx, extras=extras)
        self.damage: list[IngestError] = []
        self.mcap_decoders = McapDecoders()
        self.ros_decodings: dict[tuple[str, str, str], tuple[tuple[Decoding, ...], str]] = {}
        self.messages_compressed = False
        self.lossy = False
        self.storage_announced: list[Announced] = []

    def read_file(self, file: Path, index: int, compressed: bool) -> Iterator[Chunk]:
        """Chunks of one storage file (``compressed``: the whole file is zstd-compressed)."""
        data = self._decompressed(file) if compressed else None
        if self.storage == "mcap":
            yield from self._read_mcap(file, index, data)
        else:
            yield from self._read_db3(file, index, data)

    def _decompressed(self, file: Path) -> bytes:
        """The storage file decompressed (at most zstd's ratio times its size)."""
        try:
            with open(file, "rb") as stream:
                size = os.fstat(stream.fileno()).st_size
                return decompress_stream("zstd", stream, size, "zstd-compressed storage file")
        except (OSError, ValueError) as exc:
            raise CorruptRecord(file, NAME, f"storage file cannot be read: {exc}") from exc

    def _read_mcap(self, file: Path, index: int, data: bytes | None) -> Iterator[Chunk]:
        try:
            with io.BytesIO(data) if data is not None else open(file, "rb") as source:
                size = len(data) if data is not None else file.stat().st_size
                scan = McapScan(source, size, file, self.streams, self.mcap_decoders, key=index)
                yield from scan.chunks()
        except OSError as exc:
            raise CorruptRecord(file, NAME, f"cannot be read: {exc}") from exc
        scan.note_unknown_channels()
        self.damage.extend(scan.damage)
        self.lossy = self.lossy or scan.lossy
        self.storage_announced.append(scan.announced())

    def _decodings(self, typename: str, encoding: str, text: str) -> tuple[tuple[Decoding, ...], str]:
        key = (typename, encoding, text)
        if key not in self.ros_decodings:
            if encoding in ("ros2msg", "ros2idl") and text.strip():
                self.ros_decodings[key] = ros_decodings(typename, encoding, text, ros1=False)
            else:
                self.ros_decodings[key] = ros_decodings(typename, "ros2msg", "", ros1=False)
        return self.ros_decodings[key]

    def _read_db3(self, file: Path, index: int, data: bytes | None) -> Iterator[Chunk]:
        try:
            if data is None:
                con = _connect(file)
            else:
                con = sqlite3.connect(":memory:")
                con.deserialize(data)
        except sqlite3.Error as exc:
            raise CorruptRecord(file, NAME, f"SQLite storage cannot be opened: {exc}") from exc
        read = 0
        unknown: Counter[int] = Counter()
        try:
            topics = self._db3_topics(con, file, index)
            self.storage_announced.append(_db3_counts(con, topics, index))
            cursor = con.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id")
            for topic_id, timestamp, payload in cursor:
                read += 1
                key = (index, topic_id)
                if key not in topics:
                    unknown[topic_id] += 1
                    continue
                chunk = self.streams.add(key, int(timestamp), self._payload(payload))
                if chunk is not None:
                    yield chunk
        except sqlite3.Error as exc:
            self.lossy = True
            self.damage.append(
                CorruptRecord(file, NAME, f"SQLite storage is damaged after {read} messages: {exc}")
            )
        finally:
            con.close()
        if unknown:
            self.lossy = True
            ids = ", ".join(str(topic_id) for topic_id in sorted(unknown))
            reason = f"{unknown.total()} messages of topic ids the storage does not declare ({ids}) skipped"
            self.damage.append(CorruptRecord(file, NAME, reason))

    def _payload(self, payload: bytes) -> bytes:
        if not self.messages_compressed:
            return payload
        try:
            return decompress_stream("zstd", io.BytesIO(payload), len(payload), "compressed message")
        except ValueError:
            return payload  # kept as stored; decoding fails and the message is kept raw with a notice

    def _db3_topics(self, con: sqlite3.Connection, file: Path, index: int) -> dict[tuple[int, int], str]:
        """Declare the file's topics as channels; returns their names by (file index, topic id)."""
        tables = {row[0] for row in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not {"topics", "messages"} <= tables:
            raise sqlite3.DatabaseError("no 'topics' and 'messages' tables: not a rosbag2 SQLite file")
        definitions: dict[str, tuple[str, str]] = {}
        if "message_definitions" in tables:
            query = "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"
            for typename, encoding, text in con.execute(query):
                definitions[typename] = (encoding or "", text or "")
        names: dict[tuple[int, int], str] = {}
        for topic_id, topic, typename, serialization in con.execute(
            "SELECT id, name, type, serialization_format FROM topics"
        ):
            names[(index, topic_id)] = topic
            if serialization != "cdr":
                reason = f"serialization format {serialization!r} is not supported"
                self.streams.add_channel((index, topic_id), topic, typename, serialization, (), reason)
                continue
            service = typename.removesuffix("_Event")  # service events carry the .srv definition
            encoding, text = definitions.get(typename) or definitions.get(service, ("", ""))
            candidates, why = self._decodings(typename, encoding, text)
            self.streams.add_channel((index, topic_id), topic, typename, "cdr", candidates, why)
        return names

    def compare(self, info: dict[str, Any], meta: Path) -> None:
        """Notice where metadata.yaml's starting time and duration disagree with the stored messages
        (its message counts are checked by :meth:`announced`)."""
        differences = self._time_differences(info)
        if differences:
            self.ctx.notices.append(
                Notice(
                    self.path,
                    NAME,
                    f"{meta.name} disagrees with the storage (the storage is used): "
                    + "; ".join(differences),
                )
            )

    def announced(self, info: dict[str, Any] | None) -> Announced:
        """The messages per topic the bag announces: metadata.yaml's ``topics_with_message_count``
        (or its ``message_count``), or else the sum of what every storage file announces."""
        listed = _metadata_counts(info) if info is not None else Announced()
        parts = self.storage_announced
        if listed.known or not parts or not all(part.known for part in parts):
            return listed
        if any(not part.by_topic and part.total for part in parts):
            return Announced(_STORAGE_SOURCE, total=sum(part.expected_total() or 0 for part in parts))
        by_topic: Counter[str] = Counter()
        for part in parts:
            by_topic.update(part.by_topic)
        unattributed = sum(part.unattributed for part in parts)
        return Announced(_STORAGE_SOURCE, dict(by_topic), unattributed=unattributed)

    def _time_differences(self, info: dict[str, Any]) -> list[str]:
        """Where metadata.yaml's starting time and duration (ns) disagree with the stored timestamps."""
        first, last = self.streams.first_time, self.streams.last_time
        if first is None or last is None:
            return []
        out: list[str] = []
        try:
            start = int(info["starting_time"]["nanoseconds_since_epoch"])
            duration = int(info["duration"]["nanoseconds"])
        except (KeyError, TypeError, ValueError):
            return out
        if start != first:
            out.append(f"starting time {start} ns listed, first message at {first} ns")
        if duration != last - first:
            out.append(f"duration {duration} ns listed, messages span {last - first} ns")
        return out


def _metadata_counts(info: dict[str, Any]) -> Announced:
    """The counts metadata.yaml lists: per topic, or else the total."""
    listed: Counter[str] = Counter()
    for entry in info.get("topics_with_message_count") or []:
        try:
            listed[str(entry["topic_metadata"]["name"])] += int(entry["message_count"])
        except (KeyError, TypeError, ValueError):
            continue
    if listed:
        return Announced(METADATA, dict(listed))
    total = info.get("message_count")
    return Announced(METADATA, total=total) if isinstance(total, int) and total >= 0 else Announced()


def _db3_counts(con: sqlite3.Connection, topics: dict[tuple[int, int], str], index: int) -> Announced:
    """Messages per topic as the SQLite storage counts them (nothing when it cannot count)."""
    try:
        rows = con.execute("SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id").fetchall()
    except sqlite3.Error:
        return Announced()
    by_topic: Counter[str] = Counter()
    unattributed = 0
    for topic_id, count in rows:
        topic = topics.get((index, topic_id))
        if topic is None:
            unattributed += count
        else:
            by_topic[topic] += count
    if not by_topic and not unattributed:
        return Announced("its SQLite storage", total=0)
    return Announced("its SQLite storage", dict(by_topic), unattributed=unattributed)


def _storage_files(folder: Path, info: dict[str, Any], storage: str) -> tuple[list[Path], list[Path]]:
    """Listed storage files (each must exist) and unlisted ones of the storage's kind found in the folder."""
    listed = [str(name) for name in info.get("relative_file_paths") or []]
    if not listed:
        listed = [str(entry["path"]) for entry in info.get("files") or [] if isinstance(entry, dict)]
    files = [folder / name for name in listed]
    for file in files:
        if not file.is_file():
            raise TruncatedFile(
                folder, NAME, f"storage file {file.name!r} listed in {METADATA} is missing from the bag"
            )
    suffix = _STORAGE_SUFFIXES[storage]
    known = {file.resolve() for file in files}
    extra = sorted(
        p for p in folder.iterdir() if p.suffix == suffix and p.is_file() and p.resolve() not in known
    )
    return files, extra


def _read_folder(folder: Path, ctx: ReadContext) -> Iterator[Chunk]:
    info = _load_metadata(folder)
    storage = str(info.get("storage_identifier") or "sqlite3")
    if storage not in _STORAGE_SUFFIXES:
        raise UnsupportedFile(folder, NAME, f"storage {storage!r} is not supported (sqlite3, mcap)")
    compression = str(info.get("compression_format") or "")
    mode = str(info.get("compression_mode") or "").lower()
    if compression not in ("", "zstd"):
        raise UnsupportedFile(folder, NAME, f"compression format {compression!r} is not supported (zstd)")
    files, extra = _storage_files(folder, info, storage)
    bag = _Bag(folder, ctx, storage)
    bag.messages_compressed = compression == "zstd" and mode == "message"
    if extra:
        names = ", ".join(p.name for p in extra)
        ctx.notices.append(
            Notice(folder, NAME, f"storage files not listed in {METADATA} are read too: {names}")
        )
    for index, file in enumerate([*files, *extra]):
        whole_file = compression == "zstd" and mode == "file" and file.suffix == ".zstd"
        yield from bag.read_file(file, index, whole_file)
    bag.compare(info, folder / METADATA)
    bag.streams.settle(bag.damage, bag.announced(info), bag.lossy)
    yield from bag.streams.finish()


def read(path: Path, ctx: ReadContext) -> Iterator[Chunk]:
    """Chunks of every topic of a ROS 2 bag folder (or of a lone ``.db3`` file)."""
    path = Path(path)
    if path.is_dir():
        yield from _read_folder(path, ctx)
        return
    bag = _Bag(path, ctx, "sqlite3")
    yield from bag.read_file(path, 0, compressed=False)
    bag.streams.settle(bag.damage, bag.announced(None), bag.lossy)
    yield from bag.streams.finish()


READER = Reader(name=NAME, suffixes=(), can_read=can_read, read=read, version=f"rosbags {version('rosbags')}")
