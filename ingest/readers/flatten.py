"""Turning decoded log messages (MCAP, ROS 1 and ROS 2 bags) into Arrow tables, one stream per topic.

A message type is described by a small tree of nodes (:class:`Scalar`, :class:`Struct`,
:class:`Array`, :class:`Sequence`, :class:`Mapping`, :class:`Serialized`) built from the message
definitions the file carries (ROS ``msg`` / IDL text through rosbags, protobuf descriptors). The tree
is compiled once per type into column extractors: scalar fields become one column each named by their
path (``linear_acceleration.x``), fixed-size arrays one column per element (``covariance.0``),
variable-length arrays and nested message sequences one list column. JSON messages have no fixed
type and are flattened by key path instead.

:class:`Streams` collects the rows of every topic of one file (or bag), picks for each channel the
first definition that decodes its messages, keeps messages that cannot be decoded as raw bytes
(``data``, ``schema_name``, ``message_encoding``) and cuts the rows into Arrow tables of at most a
chunk of rows. Times are int64 nanoseconds since the Unix epoch.
"""

from __future__ import annotations

import json
import operator
import re
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from google.protobuf.descriptor import Descriptor, FieldDescriptor
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.base import normalize_fieldname
from rosbags.typesys.msg import normalize_msgtype
from rosbags.typesys.store import Typestore

from ingest.errors import CorruptRecord, IngestError
from ingest.model import (
    SOURCE_CHANNEL_KEY,
    TIME_COLUMN,
    TIME_REFERENCE_KEY,
    TIME_UNIX,
    UNIT_KEY,
    Chunk,
    Loss,
    Notice,
    ReadContext,
)

MAX_CHUNK_ROWS = 100_000
"""Rows per Arrow table at most (messages are small; the context may ask for fewer)."""

MAX_CHUNK_BYTES = 256 * 2**20
"""Raw message bytes per Arrow table at most (a chunk of large messages such as images is cut early)."""

PUBLISH_TIME_COLUMN = "publish_time_ns"

MAX_SPLIT_ITEMS = 1024
"""A fixed-size numeric array of up to this many items becomes one column per item; a longer one
becomes one fixed-size list column."""

MAX_UNROLLED_FIELDS = 1024
"""Fields one ROS message type may have once its fixed-size arrays of strings or messages are
unrolled (a definition embedded in the file could ask for millions; rosbags generates code per field)."""


# ----------------------------------------------------------------------------------------- type tree


@dataclass(frozen=True)
class Scalar:
    """A number, bool, string or bytes field of Arrow type ``type``."""

    type: pa.DataType


@dataclass(frozen=True)
class Struct:
    """A message: ``fields`` are (column name, attribute name, node), in definition order."""

    fields: tuple[tuple[str, str, Node], ...]


@dataclass(frozen=True)
class Array:
    """A fixed-size array of ``size`` items."""

    item: Node
    size: int


@dataclass(frozen=True)
class Sequence:
    """A variable-length array."""

    item: Node


@dataclass(frozen=True)
class Mapping:
    """A protobuf map field (kept as an Arrow map column)."""

    key: Node
    value: Node


@dataclass(frozen=True)
class Serialized:
    """A protobuf message nested in itself (recursive type), kept as its serialized bytes."""


Node = Scalar | Struct | Array | Sequence | Mapping | Serialized


def arrow_type(node: Node) -> pa.DataType:
    """The Arrow type of a value of ``node`` kept whole (inside a list or struct column)."""
    match node:
        case Scalar(type=typ):
            return typ
        case Struct(fields=fields):
            return pa.struct([pa.field(name, arrow_type(child)) for name, _, child in fields])
        case Array(item=item, size=size):
            return pa.list_(arrow_type(item), size)
        case Sequence(item=item):
            return pa.list_(arrow_type(item))
        case Mapping(key=key, value=value):
            return pa.map_(arrow_type(key), arrow_type(value))
        case Serialized():
            return pa.binary()
    raise TypeError(node)


def _is_numeric(node: Node) -> bool:
    """True for number and bool scalars (kept as numpy arrays by rosbags)."""
    return isinstance(node, Scalar) and (
        pa.types.is_integer(node.type) or pa.types.is_floating(node.type) or pa.types.is_boolean(node.type)
    )


def python_value(node: Node) -> Callable[[Any], Any]:
    """A function turning a decoded value of ``node`` into plain Python for :func:`pyarrow.array`."""
    match node:
        case Scalar():
            return lambda value: value.item() if isinstance(value, np.generic) else value
        case Struct(fields=fields):
            parts = [(name, operator.attrgetter(attr), python_value(child)) for name, attr, child in fields]
            return lambda value: {name: convert(get(value)) for name, get, convert in parts}
        case Array(item=item) | Sequence(item=item):
            if _is_numeric(item):
                return lambda value: value.tolist() if isinstance(value, np.ndarray) else list(value)
            convert_item = python_value(item)
            return lambda value: [convert_item(x) for x in value]
        case Mapping(key=key, value=value_node):
            convert_key, convert_value = python_value(key), python_value(value_node)
            return lambda value: [(convert_key(k), convert_value(v)) for k, v in value.items()]
        case Serialized():
            return lambda value: value.SerializeToString()
    raise TypeError(node)


# -------------------------------------------------------------------------------------------- layout


@dataclass(frozen=True)
class _Column:
    """How one column (or, for a split fixed numeric array, ``size`` columns) is taken from a message.

    ``kind`` is ``scalar`` (one value per row), ``split`` (a fixed numeric array per row, one column per
    element) or ``whole`` (a list / map / struct value per row, one column).
    """

    name: str
    get: Callable[[Any], Any]
    kind: str
    node: Node
    size: int = 0


Step = str | int
"""One step from a message to a field: an attribute name or an index into a fixed-size array."""


def _getter(steps: tuple[Step, ...]) -> Callable[[Any], Any]:
    """A function following ``steps``; runs of attribute names become one dotted ``attrgetter``."""
    parts: list[Callable[[Any], Any]] = []
    names: list[str] = []
    for step in steps:
        if isinstance(step, str):
            names.append(step)
            continue
        if names:
            parts.append(operator.attrgetter(".".join(names)))
            names = []
        parts.append(operator.itemgetter(step))
    if names:
        parts.append(operator.attrgetter(".".join(names)))
    if len(parts) == 1:
        return parts[0]

    def follow(value: Any) -> Any:
        for part in parts:
            value = part(value)
        return value

    return follow


def _compile(node: Struct, prefix: str, steps: tuple[Step, ...]) -> list[_Column]:
    """The columns of a message at path ``prefix``; ``steps`` lead to that message from the root."""
    columns: list[_Column] = []
    for name, attr, child in node.fields:
        columns.extend(_compile_node(child, f"{prefix}{name}", (*steps, attr)))
    return columns


def _compile_node(node: Node, path: str, steps: tuple[Step, ...]) -> list[_Column]:
    match node:
        case Scalar():
            return [_Column(path, _getter(steps), "scalar", node)]
        case Struct():
            return _compile(node, f"{path}.", steps)
        case Array(item=item, size=size):
            if _is_numeric(item) and size > MAX_SPLIT_ITEMS:
                return [_Column(path, _getter(steps), "whole", node)]
            if _is_numeric(item):
                return [_Column(path, _getter(steps), "split", item, size)]
            columns: list[_Column] = []
            for index in range(size):
                columns.extend(_compile_node(item, f"{path}.{index}", (*steps, index)))
            return columns
        case Sequence() | Mapping() | Serialized():
            return [_Column(path, _getter(steps), "whole", node)]
    raise TypeError(node)


@dataclass(frozen=True)
class Layout:
    """The columns of one message type, compiled once from its type tree."""

    root: Struct
    columns: tuple[_Column, ...]

    @staticmethod
    def of(root: Struct) -> Layout:
        return Layout(root, tuple(_compile(root, "", ())))


class RawMessage(NamedTuple):
    """A message kept undecoded."""

    data: bytes
    schema_name: str
    message_encoding: str


RAW_ROOT = Struct(
    (
        ("data", "data", Scalar(pa.binary())),
        ("schema_name", "schema_name", Scalar(pa.string())),
        ("message_encoding", "message_encoding", Scalar(pa.string())),
    )
)


def stream_name(topic: str) -> str:
    """Stream of a topic: no leading ``/``, ``/`` replaced by ``.`` (``/imu/data`` -> ``imu.data``)."""
    name = topic[1:] if topic.startswith("/") else topic
    return name.replace("/", ".") or "_"


def _field(name: str, typ: pa.DataType, topic: str, unit: str = "") -> pa.Field:
    return pa.field(
        name, typ, metadata={UNIT_KEY: unit.encode(), SOURCE_CHANNEL_KEY: f"{topic}/{name}".encode()}
    )


def _time_array(values: list[int], name: str) -> pa.Array:
    try:
        return pa.array(values, type=pa.int64())
    except (pa.ArrowInvalid, OverflowError) as exc:
        raise ValueError(f"{name} beyond the int64 nanosecond range: {exc}") from exc


def _list_column(values: list[Any], column: _Column) -> pa.Array:
    """A list column; numeric items are concatenated with numpy instead of converted one by one."""
    node = column.node
    if isinstance(node, Sequence) and _is_numeric(node.item):
        item_type = arrow_type(node.item)
        dtype = item_type.to_pandas_dtype()
        parts = [np.asarray(v, dtype=dtype) for v in values]
        offsets = np.zeros(len(parts) + 1, dtype=np.int32)
        np.cumsum([len(p) for p in parts], out=offsets[1:])
        flat = np.concatenate(parts) if parts else np.empty(0, dtype=dtype)
        return pa.ListArray.from_arrays(pa.array(offsets), pa.array(flat, type=item_type))
    convert = python_value(node)
    return pa.array([convert(v) for v in values], type=arrow_type(node))


class _Rows:
    """Rows of one stream of a fixed message type, built into Arrow tables."""

    def __init__(self, name: str, topic: str, layout: Layout, extras: tuple[str, ...]) -> None:
        self.name = name
        self.topic = topic
        self.nbytes = 0
        self.layout = layout
        self.extras = extras
        self.times: list[int] = []
        self.extra_values: list[list[int]] = [[] for _ in extras]
        self.values: list[list[Any]] = [[] for _ in layout.columns]
        self.getters = [column.get for column in layout.columns]

    def __len__(self) -> int:
        return len(self.times)

    def add(self, time_ns: int, extras: tuple[int, ...], message: Any) -> None:
        # Extract first so that a message whose fields do not fit leaves no partial row.
        row = [get(message) for get in self.getters]
        self.times.append(time_ns)
        for values, value in zip(self.extra_values, extras, strict=True):
            values.append(value)
        for values, value in zip(self.values, row, strict=True):
            values.append(value)

    def build(self) -> pa.Table:
        fields = [_field(TIME_COLUMN, pa.int64(), self.topic, "ns")]
        arrays = [_time_array(self.times, TIME_COLUMN)]
        for name, values in zip(self.extras, self.extra_values, strict=True):
            fields.append(_field(name, pa.int64(), self.topic, "ns"))
            arrays.append(_time_array(values, name))
        for column, values in zip(self.layout.columns, self.values, strict=True):
            if column.kind == "scalar":
                assert isinstance(column.node, Scalar)
                fields.append(_field(column.name, column.node.type, self.topic))
                arrays.append(pa.array(values, type=column.node.type))
            elif column.kind == "split":
                assert isinstance(column.node, Scalar)
                typ = column.node.type
                block = (
                    np.asarray(values, dtype=typ.to_pandas_dtype()).reshape(len(values), column.size)
                    if values
                    else np.empty((0, column.size), dtype=typ.to_pandas_dtype())
                )
                for index in range(column.size):
                    fields.append(_field(f"{column.name}.{index}", typ, self.topic))
                    arrays.append(pa.array(np.ascontiguousarray(block[:, index]), type=typ))
            else:
                fields.append(_field(column.name, arrow_type(column.node), self.topic))
                arrays.append(_list_column(values, column))
        self.times, self.extra_values, self.nbytes = [], [[] for _ in self.extras], 0
        self.values = [[] for _ in self.layout.columns]
        return pa.Table.from_arrays(
            arrays, schema=pa.schema(fields, metadata={TIME_REFERENCE_KEY: TIME_UNIX})
        )


def flatten_json(value: Any, prefix: str = "", out: dict[str, Any] | None = None) -> dict[str, Any]:
    """A parsed JSON message as ``{key.path: value}``: objects are walked, arrays kept as lists."""
    out = {} if out is None else out
    if isinstance(value, dict) and (value or not prefix):
        for key, item in value.items():
            flatten_json(item, f"{prefix}.{key}" if prefix else str(key), out)
    else:
        out[prefix or "value"] = value
    return out


def _json_column(values: list[Any]) -> pa.Array:
    """Arrow infers the type; values of mixed kinds (or beyond 64-bit ints) are kept as JSON text."""
    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError, pa.ArrowNotImplementedError, OverflowError):
        return pa.array([None if v is None else json.dumps(v) for v in values], type=pa.string())


class _JsonRows:
    """Rows of a JSON stream: columns are the union of the key paths, so it is built once per file."""

    def __init__(self, name: str, topic: str, extras: tuple[str, ...]) -> None:
        self.name = name
        self.topic = topic
        self.nbytes = 0
        self.extras = extras
        self.times: list[int] = []
        self.extra_values: list[list[int]] = [[] for _ in extras]
        self.rows: list[dict[str, Any]] = []

    def __len__(self) -> int:
        return len(self.times)

    def add(self, time_ns: int, extras: tuple[int, ...], message: Any) -> None:
        self.rows.append(flatten_json(message))
        self.times.append(time_ns)
        for values, value in zip(self.extra_values, extras, strict=True):
            values.append(value)

    def build(self) -> pa.Table:
        keys = list(dict.fromkeys(key for row in self.rows for key in row))
        fields = [_field(TIME_COLUMN, pa.int64(), self.topic, "ns")]
        arrays = [_time_array(self.times, TIME_COLUMN)]
        for name, values in zip(self.extras, self.extra_values, strict=True):
            fields.append(_field(name, pa.int64(), self.topic, "ns"))
            arrays.append(_time_array(values, name))
        for key in keys:
            if key in (TIME_COLUMN, *self.extras):
                continue
            array = _json_column([row.get(key) for row in self.rows])
            fields.append(_field(key, array.type, self.topic))
            arrays.append(array)
        self.times, self.extra_values, self.rows, self.nbytes = [], [[] for _ in self.extras], [], 0
        return pa.Table.from_arrays(
            arrays, schema=pa.schema(fields, metadata={TIME_REFERENCE_KEY: TIME_UNIX})
        )


def _sorted_by_time(table: pa.Table) -> pa.Table:
    """Rows in log-time order (files may hold messages out of order); stable for equal times."""
    times = table.column(TIME_COLUMN).to_numpy()
    if times.size < 2 or bool(np.all(times[1:] >= times[:-1])):
        return table
    return table.take(pc.sort_indices(table, sort_keys=[(TIME_COLUMN, "ascending")]))


# ---------------------------------------------------------------------------------------- decodings


@dataclass(frozen=True)
class Decoding:
    """One way to decode a channel's messages.

    Attributes:
        label: where the definition comes from, for notices (``ros2msg definition in the file``).
        decode: raw message bytes -> decoded message (raises on data that does not fit).
        root: type tree of the decoded message; ``None`` for JSON (flattened by key path).
    """

    label: str
    decode: Callable[[bytes], Any]
    root: Struct | None


MAX_DAMAGE_LISTED = 3
"""Damaged places named in one notice at most (the rest are counted)."""


@dataclass(frozen=True)
class Announced:
    """The message counts a file (or bag) announces for itself, to check what was read against.

    Attributes:
        source: where the counts come from, for notices (``"its Statistics record"``); ``""`` when
            the file announces no count.
        by_topic: messages per topic; empty when only the total is announced.
        total: messages of the whole file when only that is announced.
        unattributed: announced messages of channels the file never declares (no topic known).
    """

    source: str = ""
    by_topic: dict[str, int] = field(default_factory=dict)
    total: int | None = None
    unattributed: int = 0

    @property
    def known(self) -> bool:
        """True when the file announces a count (per topic or in total)."""
        return bool(self.by_topic) or self.total is not None

    def expected_total(self) -> int | None:
        """All messages announced; None when nothing is."""
        if self.by_topic:
            return sum(self.by_topic.values()) + self.unattributed
        return self.total


@dataclass
class _Channel:
    """One channel / connection of the file: its topic, candidate decodings and counts."""

    topic: str
    schema_name: str
    message_encoding: str
    candidates: tuple[Decoding, ...]
    why_raw: str
    chosen: Decoding | None = None
    rows: _Rows | _JsonRows | None = None
    raw_rows: _Rows | None = None
    rejected: set[str] = field(default_factory=set)
    messages: int = 0
    raw_count: int = 0
    first_error: str = ""
    last_time: int | None = None


class Streams:
    """Rows of every topic of one file (or bag), cut into :class:`Chunk` objects.

    Args:
        path: the file or bag folder (for notices and errors).
        reader: reader name (for notices and errors).
        ctx: the read context (``chunk_rows`` and ``notices``).
        extras: int64 nanosecond columns every row carries after ``time_ns`` (``publish_time_ns``).
    """

    def __init__(self, path: Path, reader: str, ctx: ReadContext, extras: tuple[str, ...] = ()) -> None:
        self.path = path
        self.reader = reader
        self.ctx = ctx
        self.extras = extras
        self.chunk_rows = max(1, min(ctx.chunk_rows, MAX_CHUNK_ROWS))
        self.channels: dict[Any, _Channel] = {}
        self.streams: dict[str, tuple[Struct | None, _Rows | _JsonRows]] = {}
        self.message_count = 0
        self.first_time: int | None = None
        self.last_time: int | None = None

    def add_channel(
        self,
        key: Any,
        topic: str,
        schema_name: str,
        message_encoding: str,
        candidates: tuple[Decoding, ...],
        why_raw: str = "",
    ) -> None:
        """Declare a channel; ``candidates`` are tried in order, ``why_raw`` says why there are none."""
        self.channels[key] = _Channel(topic, schema_name, message_encoding, candidates, why_raw)

    def has_channel(self, key: Any) -> bool:
        return key in self.channels

    def add(self, key: Any, time_ns: int, data: bytes, extras: tuple[int, ...] = ()) -> Chunk | None:
        """Add one message of channel ``key``; returns a chunk when its stream has a full one."""
        channel = self.channels[key]
        channel.messages += 1
        self.message_count += 1
        if channel.last_time is None or time_ns > channel.last_time:
            channel.last_time = time_ns
        if self.first_time is None or time_ns < self.first_time:
            self.first_time = time_ns
        if self.last_time is None or time_ns > self.last_time:
            self.last_time = time_ns
        if channel.chosen is not None:
            assert channel.rows is not None
            try:
                channel.rows.add(time_ns, extras, channel.chosen.decode(data))
            except Exception as exc:  # any library error on bad data: the message is kept raw
                return self._add_raw(channel, time_ns, data, extras, str(exc))
            return self._full(channel.rows, len(data))
        for candidate in channel.candidates:
            try:
                message = candidate.decode(data)
                rows = self._rows_for(channel, candidate.root)
                rows.add(time_ns, extras, message)
            except Exception as exc:  # the definition does not fit the data: try the next one
                channel.rejected.add(candidate.label)
                channel.first_error = channel.first_error or f"{candidate.label}: {exc}"
                continue
            channel.chosen, channel.rows = candidate, rows
            return self._full(rows, len(data))
        return self._add_raw(channel, time_ns, data, extras, channel.why_raw or channel.first_error)

    def _add_raw(
        self, channel: _Channel, time_ns: int, data: bytes, extras: tuple[int, ...], reason: str
    ) -> Chunk | None:
        channel.raw_count += 1
        channel.first_error = channel.first_error or reason
        if channel.raw_rows is None:
            rows = self._rows_for(channel, RAW_ROOT)
            assert isinstance(rows, _Rows)
            channel.raw_rows = rows
        channel.raw_rows.add(
            time_ns, extras, RawMessage(bytes(data), channel.schema_name, channel.message_encoding)
        )
        return self._full(channel.raw_rows, len(data))

    def _rows_for(self, channel: _Channel, root: Struct | None) -> _Rows | _JsonRows:
        """The rows of the channel's stream for type ``root``; topics sharing a type share a stream."""
        base = stream_name(channel.topic)
        alternatives = (f"{base}.raw" if root is RAW_ROOT else f"{base}.2",)
        alternatives += tuple(f"{base}.{n}" for n in range(3, len(self.streams) + 4))
        for name in (base, *alternatives):
            have = self.streams.get(name)
            if have is None:
                rows: _Rows | _JsonRows = (
                    _JsonRows(name, channel.topic, self.extras)
                    if root is None
                    else _Rows(name, channel.topic, Layout.of(root), self.extras)
                )
                self.streams[name] = (root, rows)
                return rows
            if have[0] == root and have[1].topic == channel.topic:
                return have[1]
        raise AssertionError("more stream names than streams")

    def _full(self, rows: _Rows | _JsonRows, nbytes: int) -> Chunk | None:
        rows.nbytes += nbytes
        if isinstance(rows, _JsonRows) or (len(rows) < self.chunk_rows and rows.nbytes < MAX_CHUNK_BYTES):
            return None
        return self._chunk(rows)

    def _chunk(self, rows: _Rows | _JsonRows) -> Chunk:
        try:
            table = rows.build()
        except ValueError as exc:
            raise CorruptRecord(self.path, self.reader, f"topic {rows.topic!r}: {exc}") from exc
        return Chunk(rows.name, _sorted_by_time(table))

    def finish(self) -> Iterator[Chunk]:
        """The remaining rows of every stream, and notices for messages kept raw."""
        for rows in [r for _, r in self.streams.values()]:
            if len(rows):
                yield self._chunk(rows)
        for channel in self.channels.values():
            if channel.raw_count == 0 and not channel.rejected:
                continue
            if channel.raw_count == 0:
                decoded_with = channel.chosen.label if channel.chosen else ""
                self._notice(
                    f"topic {channel.topic!r} ({channel.schema_name}): {channel.first_error}; "
                    f"decoded with the {decoded_with} instead"
                )
            elif channel.raw_count == channel.messages and channel.chosen is None:
                self._notice(
                    f"topic {channel.topic!r}: {channel.raw_count} messages kept undecoded (raw bytes) "
                    f"because {channel.first_error or 'no definition decodes them'}"
                )
            else:
                raw_stream = channel.raw_rows.name if channel.raw_rows else ""
                self._notice(
                    f"topic {channel.topic!r}: {channel.raw_count} of {channel.messages} messages do not "
                    f"decode ({channel.first_error}) and are kept as raw bytes in stream {raw_stream!r}"
                )

    def kept_by_topic(self) -> Counter[str]:
        """Messages read per topic (decoded or kept raw), over every channel of the topic."""
        kept: Counter[str] = Counter()
        for channel in self.channels.values():
            kept[channel.topic] += channel.messages
        return kept

    def _last_time(self, topic: str) -> int | None:
        times = [c.last_time for c in self.channels.values() if c.topic == topic and c.last_time is not None]
        return max(times) if times else None

    def settle(
        self, damage: list[IngestError], announced: Announced | None = None, lossy: bool = True
    ) -> None:
        """Check what was read against what the file announces and add the notices.

        One notice with a :class:`~ingest.model.Loss` per stream whose messages fall short of the
        announced count; where the file announces no count and ``lossy`` damage was found, one per
        stream read with the count unknown. Without loss, one informative notice per damage, and one
        for topics holding more messages than announced.

        Args:
            damage: what the scan found wrong, in file order.
            announced: the counts the file announces for itself; None: it announces none.
            lossy: whether some of the damage may have cost messages (a cut, a skipped chunk); damage
                that cannot (a missing footer after the whole data section) is only reported.

        Raises:
            IngestError: the first damage, when no message could be read and some were announced
                (or none are and the damage may have cost some).
        """
        announced = announced or Announced()
        nothing_was_due = announced.known and announced.expected_total() == 0 and not lossy
        if damage and self.message_count == 0 and not nothing_was_due:
            raise damage[0]
        losses = self._losses(announced, unknown=lossy and bool(damage))
        prefix = self._damage_text(damage)
        for loss, detail in losses:
            self._notice(f"{prefix}{loss.describe()}{detail}", loss)
        if not losses:
            for error in damage:
                self._notice(f"{error.reason}{_where(error)}; {self.message_count} messages read")
        self._surplus(announced)

    def _losses(self, announced: Announced, unknown: bool) -> list[tuple[Loss, str]]:
        """The losses against the announced counts (``unknown``: also where nothing is announced)."""
        source = f" (counts announced by {announced.source})"
        if announced.by_topic:
            kept = self.kept_by_topic()
            out = [
                (Loss("messages", kept[topic], expected, stream_name(topic)), source)
                for topic, expected in sorted(announced.by_topic.items())
                if kept[topic] < expected
            ]
            if announced.unattributed:
                detail = f" of channels the file never declares{source}"
                out.append((Loss("messages", 0, announced.unattributed), detail))
            return out
        if announced.total is not None:
            if self.message_count < announced.total:
                return [(Loss("messages", self.message_count, announced.total), source)]
            return []
        if not unknown:
            return []
        out = []
        for topic, kept in sorted(self.kept_by_topic().items()):
            last = self._last_time(topic)
            detail = " (no message count of the file is left to check against"
            detail += f"; last message read at {last} ns)" if last is not None else ")"
            out.append((Loss("messages", kept, None, stream_name(topic)), detail))
        return out

    def _damage_text(self, damage: list[IngestError]) -> str:
        if not damage:
            return f"{self.message_count} messages read, fewer than announced: "
        parts = [f"{error.reason}{_where(error)}" for error in damage[:MAX_DAMAGE_LISTED]]
        if len(damage) > MAX_DAMAGE_LISTED:
            parts.append(f"and {len(damage) - MAX_DAMAGE_LISTED} more damaged places")
        return "; ".join(parts) + f"; {self.message_count} messages read: "

    def _surplus(self, announced: Announced) -> None:
        """An informative notice for topics holding more messages than announced (kept as read)."""
        kept = self.kept_by_topic()
        more = [
            f"{topic}: {kept[topic]} read, {expected} announced"
            for topic, expected in sorted(announced.by_topic.items())
            if kept[topic] > expected
        ]
        more += [
            f"{topic}: {n} read, none announced"
            for topic, n in sorted(kept.items())
            if announced.by_topic and topic not in announced.by_topic and n
        ]
        if more:
            self._notice(
                f"more messages than {announced.source} announces (all are kept): " + "; ".join(more)
            )

    def _notice(self, message: str, loss: Loss | None = None) -> None:
        self.ctx.notices.append(Notice(self.path, self.reader, message, loss))


def _where(error: IngestError) -> str:
    return f" at byte {error.offset}" if error.offset is not None else ""


# --------------------------------------------------------------------------------- ROS definitions

_ROS_BASE_TYPES: dict[str, pa.DataType] = {
    "bool": pa.bool_(),
    "byte": pa.uint8(),
    "char": pa.uint8(),
    "octet": pa.uint8(),
    "int8": pa.int8(),
    "uint8": pa.uint8(),
    "int16": pa.int16(),
    "uint16": pa.uint16(),
    "int32": pa.int32(),
    "uint32": pa.uint32(),
    "int64": pa.int64(),
    "uint64": pa.uint64(),
    "float32": pa.float32(),
    "float64": pa.float64(),
    "string": pa.string(),
    "wstring": pa.string(),
}

_SEPARATOR = "=" * 80
_SECTION_SPLIT = re.compile(r"^=+[ \t]*$", re.MULTILINE)
_SERVICE_SPLIT = re.compile(r"^---[ \t]*$", re.MULTILINE)
_SERVICE_EVENT = re.compile(r"^(?P<package>[^/]+)/srv/(?P<service>[^/]+)_Event$")
_SERVICE_EVENT_INFO = "service_msgs/msg/ServiceEventInfo"


def ros_root(store: Typestore, typename: str) -> Struct:
    """Type tree of ROS message ``typename`` from the field definitions of ``store``.

    Raises:
        ValueError: a field type is not supported, or the type's fixed-size arrays of strings or
            messages hold more than :data:`MAX_UNROLLED_FIELDS` fields in all (the definition comes
            from the file; rosbags would generate code for each of them).
    """
    root = _ros_struct(store, typename)
    fields = _unrolled_fields(root)
    if fields > MAX_UNROLLED_FIELDS:
        raise ValueError(
            f"{typename} has {fields} fields once its fixed-size arrays are unrolled "
            f"(at most {MAX_UNROLLED_FIELDS} are decoded)"
        )
    return root


def _ros_struct(store: Typestore, typename: str) -> Struct:
    return Struct(
        tuple(
            (name, normalize_fieldname(name), _ros_node(store, desc))
            for name, desc in store.fielddefs[typename][1]
        )
    )


def _unrolled_fields(node: Node) -> int:
    """Fields of ``node`` counting each element of a fixed-size array of non-numeric items."""
    match node:
        case Struct(fields=fields):
            return max(1, sum(_unrolled_fields(child) for _, _, child in fields))
        case Array(item=item, size=size) if not _is_numeric(item):
            return size * _unrolled_fields(item)
        case Sequence(item=item):
            return _unrolled_fields(item)
    return 1


def _holds_bytes(node: Node) -> bool:
    """False for a message type that serializes to no bytes at all (a ROS 1 ``std_msgs/Empty``)."""
    match node:
        case Struct(fields=fields):
            return any(_holds_bytes(child) for _, _, child in fields)
        case Array(item=item, size=size):
            return size > 0 and _holds_bytes(item)
    return True


def _ros_node(store: Typestore, desc: Any) -> Node:
    kind, rest = desc
    if kind == Nodetype.BASE:
        base = rest[0]
        if base not in _ROS_BASE_TYPES:
            raise ValueError(f"ROS base type {base!r} is not supported")
        return Scalar(_ROS_BASE_TYPES[base])
    if kind == Nodetype.NAME:
        return _ros_struct(store, rest)
    if kind == Nodetype.ARRAY:
        return Array(_ros_node(store, rest[0]), int(rest[1]))
    if kind == Nodetype.SEQUENCE:
        item = _ros_node(store, rest[0])
        if not _holds_bytes(item):
            raise ValueError(
                "a sequence of a message type without fields is not supported (its length is unbounded)"
            )
        return Sequence(item)
    raise ValueError(f"ROS field kind {kind!r} is not supported")


def _types_from_msg(text: str, typename: str) -> dict[str, Any]:
    """rosbags types of a ``msg`` text (with its ``MSG:`` sections), the main type under ``typename``."""
    parts = typename.split("/")
    placeholder = normalize_msgtype(f"{parts[0]}/{parts[-1]}")
    types = dict(get_types_from_msg(text, placeholder))
    if placeholder != typename:
        types[typename] = types.pop(placeholder)
    return types


def _service_event_types(typename: str, text: str) -> dict[str, Any] | None:
    """Types of a ROS 2 service event (``pkg/srv/Name_Event``) whose schema is the ``.srv`` text.

    rosbag2 stores the service definition (request ``---`` response) for service event topics; the
    event message is ``service_msgs/ServiceEventInfo info``, ``Request[<=1] request``,
    ``Response[<=1] response``.
    """
    match = _SERVICE_EVENT.match(typename)
    sections = _SECTION_SPLIT.split(text)
    halves = _SERVICE_SPLIT.split(sections[0])
    if match is None or len(halves) != 2:
        return None
    dependencies = "".join(f"\n{_SEPARATOR}\n{section.strip()}\n" for section in sections[1:])
    base = f"{match['package']}/srv/{match['service']}"
    types: dict[str, Any] = {}
    for half, suffix in zip(halves, ("_Request", "_Response"), strict=True):
        types.update(_types_from_msg(half.strip() + "\n" + dependencies, base + suffix))
    if _SERVICE_EVENT_INFO not in types:
        latest = default_typestore(ros1=False)
        types[_SERVICE_EVENT_INFO] = latest.fielddefs[_SERVICE_EVENT_INFO]
    types[typename] = (
        [],
        [
            ("info", (Nodetype.NAME, _SERVICE_EVENT_INFO)),
            ("request", (Nodetype.SEQUENCE, ((Nodetype.NAME, base + "_Request"), 1))),
            ("response", (Nodetype.SEQUENCE, ((Nodetype.NAME, base + "_Response"), 1))),
        ],
    )
    return types


def ros_typestore(typename: str, encoding: str, text: str) -> Typestore:
    """A rosbags type store holding ``typename`` from its embedded definition.

    Args:
        typename: ROS type name (``sensor_msgs/msg/Imu``; ROS 1 ``sensor_msgs/Imu`` is normalised).
        encoding: ``ros2msg``, ``ros1msg`` (the ``msg`` text with ``MSG:`` sections) or ``ros2idl``.
        text: the definition.

    Raises:
        ValueError: the definition cannot be parsed or does not define ``typename``.
    """
    try:
        if encoding == "ros2idl":
            types: dict[str, Any] = {}
            sep = _SEPARATOR + "\n"
            if text.startswith(f"{sep}IDL: "):
                for section in text.split(sep)[1:]:
                    types.update(get_types_from_idl(section.split("\n", 1)[1]))
            else:
                types.update(get_types_from_idl(text))
        else:
            types = _service_event_types(typename, text) or _types_from_msg(text, typename)
        store = get_typestore(Stores.EMPTY)
        store.register(types)
        if typename not in store.fielddefs:
            raise ValueError(f"the definition does not define {typename}")
        ros_root(store, typename)
    except ValueError:
        raise
    except Exception as exc:  # rosbags parse errors (TypesysError, grammar errors, KeyError on unknown types)
        raise ValueError(f"{encoding} definition of {typename} cannot be parsed: {exc}") from exc
    return store


@cache
def default_typestore(ros1: bool) -> Typestore:
    """rosbags' built-in types: ROS 1 Noetic, or the latest ROS 2 distribution."""
    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.LATEST)


def ros_decodings(typename: str, encoding: str, text: str, ros1: bool) -> tuple[tuple[Decoding, ...], str]:
    """Ways to decode ROS messages of ``typename``: the embedded definition, then rosbags' default one.

    Returns the candidates and, when there is none, why.
    """
    name = normalize_msgtype(typename) if ros1 else typename
    candidates: list[Decoding] = []
    reasons: list[str] = []
    stores: list[tuple[str, Typestore]] = []
    if text.strip():
        try:
            stores.append((f"{encoding} definition in the file", ros_typestore(name, encoding, text)))
        except ValueError as exc:
            reasons.append(str(exc))
    default = default_typestore(ros1)
    if name in default.fielddefs:
        stores.append((f"rosbags default {'ROS 1' if ros1 else 'ROS 2'} definition", default))
    elif not text.strip():
        reasons.append(f"the file has no definition of {typename} and rosbags does not know it")
    for label, store in stores:
        try:
            root = ros_root(store, name)
        except ValueError as exc:
            reasons.append(str(exc))
            continue
        if ros1:
            decode = _bind(store.deserialize_ros1, name)
        else:
            decode = _bind(store.deserialize_cdr, name)
        candidates.append(Decoding(label, decode, root))
    return tuple(candidates), "; ".join(reasons)


def _bind(deserialize: Callable[[bytes, str], Any], typename: str) -> Callable[[bytes], Any]:
    return lambda data: deserialize(data, typename)


# ---------------------------------------------------------------------------------------- protobuf

_PROTO_SCALARS: dict[int, pa.DataType] = {
    FieldDescriptor.TYPE_DOUBLE: pa.float64(),
    FieldDescriptor.TYPE_FLOAT: pa.float32(),
    FieldDescriptor.TYPE_INT64: pa.int64(),
    FieldDescriptor.TYPE_SINT64: pa.int64(),
    FieldDescriptor.TYPE_SFIXED64: pa.int64(),
    FieldDescriptor.TYPE_UINT64: pa.uint64(),
    FieldDescriptor.TYPE_FIXED64: pa.uint64(),
    FieldDescriptor.TYPE_INT32: pa.int32(),
    FieldDescriptor.TYPE_SINT32: pa.int32(),
    FieldDescriptor.TYPE_SFIXED32: pa.int32(),
    FieldDescriptor.TYPE_UINT32: pa.uint32(),
    FieldDescriptor.TYPE_FIXED32: pa.uint32(),
    FieldDescriptor.TYPE_BOOL: pa.bool_(),
    FieldDescriptor.TYPE_STRING: pa.string(),
    FieldDescriptor.TYPE_BYTES: pa.binary(),
    FieldDescriptor.TYPE_ENUM: pa.int32(),
}


def protobuf_root(descriptor: Descriptor, within: tuple[str, ...] = ()) -> Struct:
    """Type tree of a protobuf message (enums as int32, maps as map columns, recursion as bytes)."""
    within = (*within, descriptor.full_name)
    fields: list[tuple[str, str, Node]] = []
    for fd in descriptor.fields:
        node: Node
        if fd.type == FieldDescriptor.TYPE_MESSAGE and fd.message_type.GetOptions().map_entry:
            entry = fd.message_type.fields_by_name
            node = Mapping(_protobuf_item(entry["key"], within), _protobuf_item(entry["value"], within))
        else:
            node = _protobuf_item(fd, within)
            if fd.is_repeated:
                node = Sequence(node)
        fields.append((fd.name, fd.name, node))
    return Struct(tuple(fields))


def _protobuf_item(fd: FieldDescriptor, within: tuple[str, ...]) -> Node:
    if fd.type in (FieldDescriptor.TYPE_MESSAGE, FieldDescriptor.TYPE_GROUP):
        if fd.message_type.full_name in within:
            return Serialized()
        return protobuf_root(fd.message_type, within)
    return Scalar(_PROTO_SCALARS[fd.type])
