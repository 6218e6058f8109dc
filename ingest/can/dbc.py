"""Vectorised decoding of CAN frames with DBC files.

:class:`DbcDecoder` loads one or more DBC files with cantools, compiles every message into a plan of
bit fields, and decodes a whole ``can_raw`` table (:data:`ingest.model.CAN_RAW_SCHEMA`) at once: the
frames are grouped by arbitration id, each message's payloads are copied into a 2-D byte matrix and
every signal is extracted for all its frames in one pass (see :mod:`ingest.can.bits`).

Matching rules:

* Standard and extended ids are distinct: an extended DBC message matches only ``is_extended`` frames.
* J1939 messages (cantools ``protocol == "j1939"``, i.e. ``VFrameFormat`` J1939PG; or, for a message
  whose frame format the DBC leaves undefined, a database ``ProtocolType`` of J1939) also match any
  extended frame of the same parameter group number, whatever its priority and source address, and for
  PDU1 groups (PF < 240) whatever its destination address. An exact id match takes precedence.
* When several DBCs (or several messages of one DBC) define the same id, the first one given wins.
* A message whose name an earlier message already has is streamed as ``<name>_<hex id>``.
* Matching ignores the frames' ``bus``: every decoded row carries the ``bus`` of its frame, so one
  message stream holds the rows of all buses, told apart by ``bus``. Remote and error frames are not
  decoded.

With a :class:`~ingest.can.accounting.DecodingTally`, :meth:`DbcDecoder.decode` also counts per bus the
frames each DBC decoded and the ids none did; :class:`LogDecoding` does both for one log file.

Values are physical (``raw * scale + offset``, float64), choices are not applied. A signal is null in a
frame whose multiplexer does not select it, or that is too short to carry all of its bits. Multiplexer
selection uses the multiplexer's raw value (signed where the signal is), as DBC ``mNN`` values are raw.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from ingest.can import bits
from ingest.can.accounting import EXTENDED_FLAG, DecodingTally
from ingest.errors import DbcError
from ingest.model import (
    SOURCE_CHANNEL_KEY,
    TIME_COLUMN,
    TIME_REFERENCE_KEY,
    TIME_UNIX,
    UNIT_KEY,
    CanDecoding,
    Chunk,
    ReadContext,
)

if TYPE_CHECKING:  # cantools (and the python-can it imports) is loaded only when a DBC is read
    from cantools.database.can import Database, Message, Signal

READER_NAME = "dbc"
BUS_COLUMN = "bus"
_PGN_MASK = 0x3FFFF
_PDU2_FIRST_PF = 240
_FLOAT_LENGTHS = (16, 32, 64)
_INT64_SAFE = 1 << 62


@dataclass(frozen=True)
class _SignalPlan:
    """One signal compiled for decoding.

    Attributes:
        name: signal name (column name).
        start: DBC start bit.
        length: bits, 1..64.
        big_endian: Motorola byte order.
        signed: two's complement integer.
        is_float: IEEE float of ``length`` bits.
        scale, offset: physical = raw * scale + offset.
        exact_integer: scale and offset are integers and the result fits int64, so it is computed
            exactly in integers before the single conversion to float64.
        bits_needed: payload bits a frame needs to carry the whole signal.
        multiplexer: name of the multiplexer signal selecting this one, or None.
        multiplexer_ids: raw multiplexer values selecting it (None with a multiplexer: never selected).
        is_multiplexer: this signal selects others.
    """

    name: str
    start: int
    length: int
    big_endian: bool
    signed: bool
    is_float: bool
    scale: float | int
    offset: float | int
    exact_integer: bool
    bits_needed: int
    multiplexer: str | None
    multiplexer_ids: np.ndarray | None
    is_multiplexer: bool


@dataclass(frozen=True)
class _MessagePlan:
    """One message compiled for decoding.

    Attributes:
        name: message name (stream name).
        frame_id: arbitration id (without cantools' extended flag).
        is_extended: 29-bit id.
        j1939: matched by parameter group number.
        dbc: index of the DBC file (in the order the files were given).
        width: bytes of the payload matrix (covers every signal, plus room for an 8-byte view).
        signals: in an order where every multiplexer comes before the signals it selects.
        schema: output schema without the schema metadata ``time_reference``.
    """

    name: str
    frame_id: int
    is_extended: bool
    j1939: bool
    dbc: int
    width: int
    signals: tuple[_SignalPlan, ...]
    schema: pa.Schema


def _read_text(path: Path) -> str:
    """The DBC text: UTF-8 when the bytes are valid UTF-8, else cp1252 (the DBC editors' default)."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise DbcError(path, READER_NAME, f"cannot read the file: {exc.strerror or exc}") from exc
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return raw.decode("cp1252", errors="replace")


def _load(path: Path) -> Database:
    import cantools
    from cantools.database.can import Database

    text = _read_text(path)
    try:
        db = cantools.database.load_string(text, database_format="dbc", strict=False)
    except cantools.database.errors.Error as exc:
        reason = str(exc).replace("\n", " ")
        raise DbcError(path, READER_NAME, f"not a valid DBC: {reason}") from exc
    if not isinstance(db, Database):
        raise DbcError(path, READER_NAME, "not a CAN database")
    return db


def _frame_format(db: Database, message: Message) -> str | None:
    """The message's ``VFrameFormat`` (its own attribute, else the DBC default), or None."""
    if db.dbc is None:
        return None
    definition = db.dbc.attribute_definitions.get("VFrameFormat")
    if definition is None:
        return None
    attribute = message.dbc.attributes.get("VFrameFormat") if message.dbc is not None else None
    if attribute is not None:
        choices = definition.choices or []
        index = attribute.value
        if isinstance(index, int) and 0 <= index < len(choices):
            return str(choices[index])
        return str(index)
    return None if definition.default_value is None else str(definition.default_value)


def _protocol_type(db: Database) -> str:
    """The database attribute ``ProtocolType`` (explicit, else its default), or ""."""
    if db.dbc is None:
        return ""
    attribute = db.dbc.attributes.get("ProtocolType")
    if attribute is not None:
        return str(attribute.value)
    definition = db.dbc.attribute_definitions.get("ProtocolType")
    return "" if definition is None or definition.default_value is None else str(definition.default_value)


def _is_j1939(db: Database, message: Message) -> bool:
    if not message.is_extended_frame:
        return False
    if message.protocol == "j1939":
        return True
    return _frame_format(db, message) in (None, "") and _protocol_type(db).upper() == "J1939"


def pgn_key(frame_id: int) -> int:
    """The J1939 parameter group number of a 29-bit id (destination address cleared for PDU1)."""
    pgn = (frame_id >> 8) & _PGN_MASK
    if (pgn >> 8) & 0xFF < _PDU2_FIRST_PF:
        pgn &= ~0xFF
    return pgn


def _is_integer(value: float | int) -> bool:
    return float(value).is_integer()


def _compile_signal(path: Path, message: Message, signal: Signal) -> _SignalPlan:
    where = f"signal {message.name}.{signal.name}"
    if not 1 <= signal.length <= 64:
        raise DbcError(path, READER_NAME, f"{where} has {signal.length} bits (1..64 supported)")
    conversion = signal.conversion
    if conversion.is_float and signal.length not in _FLOAT_LENGTHS:
        raise DbcError(path, READER_NAME, f"{where} is a float of {signal.length} bits")
    big_endian = signal.byte_order == "big_endian"
    scale, offset = conversion.scale, conversion.offset
    exact = False
    if not conversion.is_float and _is_integer(scale) and _is_integer(offset):
        scale, offset = int(scale), int(offset)
        exact = abs(scale) * (1 << signal.length) + abs(offset) < _INT64_SAFE
    ids = None if signal.multiplexer_ids is None else np.asarray(sorted(signal.multiplexer_ids), np.int64)
    return _SignalPlan(
        name=signal.name,
        start=signal.start,
        length=signal.length,
        big_endian=big_endian,
        signed=signal.is_signed,
        is_float=conversion.is_float,
        scale=scale,
        offset=offset,
        exact_integer=exact,
        bits_needed=bits.bits_needed(signal.start, signal.length, big_endian),
        multiplexer=signal.multiplexer_signal,
        multiplexer_ids=ids,
        is_multiplexer=signal.is_multiplexer,
    )


def _mux_order(path: Path, message: Message, plans: list[_SignalPlan]) -> tuple[_SignalPlan, ...]:
    """The plans ordered by multiplexing depth (parents first); raises on a multiplexer cycle."""
    by_name = {plan.name: plan for plan in plans}
    depth: dict[str, int] = {}
    for plan in plans:
        chain = [plan.name]
        parent = plan.multiplexer
        while parent is not None and parent in by_name and parent not in depth:
            if parent in chain:
                raise DbcError(path, READER_NAME, f"message {message.name} has a multiplexer cycle")
            chain.append(parent)
            parent = by_name[parent].multiplexer
        base = depth.get(parent, -1) if parent is not None else -1
        for level, name in enumerate(reversed(chain)):
            depth[name] = base + 1 + level
    return tuple(sorted(plans, key=lambda plan: depth[plan.name]))


def _compile_message(path: Path, db: Database, message: Message, dbc: int) -> _MessagePlan:
    names = [signal.name for signal in message.signals]
    duplicated = sorted({name for name in names if names.count(name) > 1})
    if duplicated:
        raise DbcError(path, READER_NAME, f"message {message.name} defines {', '.join(duplicated)} twice")
    plans = [_compile_signal(path, message, signal) for signal in message.signals]
    extent = max([message.length] + [(plan.bits_needed + 7) // 8 for plan in plans])
    fields = [
        pa.field(TIME_COLUMN, pa.int64(), metadata={UNIT_KEY: b"ns", SOURCE_CHANNEL_KEY: b"time_ns"}),
        pa.field(BUS_COLUMN, pa.int32(), metadata={UNIT_KEY: b"", SOURCE_CHANNEL_KEY: b"bus"}),
    ]
    fields += [
        pa.field(
            signal.name,
            pa.float64(),
            metadata={
                UNIT_KEY: (signal.unit or "").encode(),
                SOURCE_CHANNEL_KEY: f"{message.name}.{signal.name}".encode(),
            },
        )
        for signal in message.signals
    ]
    return _MessagePlan(
        name=message.name,
        frame_id=message.frame_id & ~EXTENDED_FLAG,
        is_extended=message.is_extended_frame,
        j1939=_is_j1939(db, message),
        dbc=dbc,
        width=extent + bits.WORD_BYTES,
        signals=_mux_order(path, message, plans),
        schema=pa.schema(
            fields, metadata={b"dbc": path.name.encode(), b"frame_id": hex(message.frame_id).encode()}
        ),
    )


def _unique_name(plan: _MessagePlan, taken: set[str]) -> str:
    """The message's stream name: its own, or ``<name>_<hex id>`` when an earlier message has that name.

    Two DBCs may each define a ``Message1`` with different signals; one stream cannot hold both schemas.
    """
    if plan.name not in taken:
        return plan.name
    name = f"{plan.name}_{plan.frame_id:#x}"
    suffix = 2
    while name in taken:
        name = f"{plan.name}_{plan.frame_id:#x}_{suffix}"
        suffix += 1
    return name


def _bool_column(frames: pa.Table, name: str) -> np.ndarray:
    if name not in frames.column_names:
        return np.zeros(frames.num_rows, dtype=bool)
    return np.asarray(pc.fill_null(frames.column(name), False).to_numpy(zero_copy_only=False), dtype=bool)


def _physical(plan: _SignalPlan, raw: np.ndarray) -> np.ndarray:
    """Float64 physical values of raw (uint64) field values."""
    if plan.is_float:
        value = bits.to_float(raw, plan.length)
        if plan.scale == 1 and plan.offset == 0:
            return value
        return value * plan.scale + plan.offset
    integer = bits.to_signed(raw, plan.length) if plan.signed else raw
    if plan.exact_integer:
        if plan.scale == 1 and plan.offset == 0:
            return integer.astype(np.float64)
        as_int = integer.astype(np.int64)
        return (as_int * plan.scale + plan.offset).astype(np.float64)
    return integer.astype(np.float64) * plan.scale + plan.offset


def _mux_value(plan: _SignalPlan, raw: np.ndarray) -> np.ndarray:
    """The multiplexer's raw value as int64 (two's complement where the signal is signed)."""
    if plan.signed:
        return bits.to_signed(raw, plan.length)
    return raw.astype(np.int64)


class DbcDecoder:
    """Decodes ``can_raw`` tables with the messages of one or more DBC files.

    Build it with :meth:`from_files`; :meth:`decode` returns one chunk per message that has frames.
    The first DBC given wins where several define the same id. ``DbcDecoder([], ())`` decodes nothing
    and only counts (a run without DBC).
    """

    def __init__(self, plans: Sequence[_MessagePlan], dbc_names: Sequence[str] = ()) -> None:
        self._plans = tuple(plans)
        self._dbc_names = tuple(dbc_names)
        self._exact: dict[int, int] = {}
        self._by_pgn: dict[int, int] = {}
        for index, plan in enumerate(self._plans):
            key = plan.frame_id | (EXTENDED_FLAG if plan.is_extended else 0)
            self._exact.setdefault(key, index)
            if plan.j1939:
                self._by_pgn.setdefault(pgn_key(plan.frame_id), index)

    @classmethod
    def from_files(cls, paths: Sequence[Path]) -> DbcDecoder:
        """Load and compile DBC files (UTF-8 or cp1252); raises :class:`DbcError` for an unreadable one."""
        plans: list[_MessagePlan] = []
        taken: set[str] = set()
        paths = [Path(path) for path in paths]
        for index, path in enumerate(paths):
            db = _load(path)
            for message in db.messages:
                plan = _compile_message(path, db, message, index)
                name = _unique_name(plan, taken)
                taken.add(name)
                plans.append(plan if name == plan.name else replace(plan, name=name))
        return cls(plans, tuple(path.name for path in paths))

    @property
    def dbc_names(self) -> tuple[str, ...]:
        """File names of the DBCs, in the order given."""
        return self._dbc_names

    def tally(self) -> DecodingTally:
        """A fresh :class:`DecodingTally` for the frames of one log decoded with this decoder."""
        return DecodingTally(self._dbc_names, self.message_names, [plan.dbc for plan in self._plans])

    @property
    def message_names(self) -> tuple[str, ...]:
        """Stream names of every message of the DBCs, in the order given (see :func:`_unique_name`)."""
        return tuple(plan.name for plan in self._plans)

    def _plan_index(self, key: int) -> int:
        """Index of the message matching a frame key (id | EXTENDED_FLAG for extended ids), or -1."""
        index = self._exact.get(key)
        if index is not None:
            return index
        if key & EXTENDED_FLAG and self._by_pgn:
            return self._by_pgn.get(pgn_key(key & ~EXTENDED_FLAG), -1)
        return -1

    def decode(self, frames: pa.Table, tally: DecodingTally | None = None) -> list[Chunk]:
        """Decode every data frame of a ``can_raw`` table; one :class:`Chunk` per message with frames.

        Each chunk's table has ``time_ns`` (int64 ns, as in ``frames``), ``bus`` (int32, the frame's
        bus) then one float64 column per signal of the message (physical value; null where the frame
        does not carry the signal), and the same schema on every call: field metadata ``unit`` and
        ``source_channel`` (``Message.Signal``), schema metadata ``time_reference`` (copied from
        ``frames``, ``unix`` if absent), ``dbc`` (file name) and ``frame_id`` (hex). Rows keep the order
        of ``frames``. ``tally``, when given, counts what was decoded (see :class:`DecodingTally`).
        """
        if frames.num_rows == 0 or (not self._plans and tally is None):
            return []
        metadata = frames.schema.metadata or {}
        time_reference = metadata.get(TIME_REFERENCE_KEY, TIME_UNIX)
        ids = np.asarray(frames.column("arbitration_id").to_numpy(zero_copy_only=False), dtype=np.uint64)
        extended = _bool_column(frames, "is_extended")
        data_frame = ~(_bool_column(frames, "is_remote") | _bool_column(frames, "is_error"))
        keys = (ids & np.uint64(0x1FFFFFFF)) | np.where(extended, np.uint64(EXTENDED_FLAG), np.uint64(0))
        inverse, unique_keys = pd.factorize(keys)
        # int16 plan indices let the stable argsort run as a radix sort
        index_type = np.int16 if len(self._plans) < np.iinfo(np.int16).max else np.int32
        plan_of_key = np.fromiter(
            (self._plan_index(int(key)) for key in unique_keys), index_type, len(unique_keys)
        )
        plan_of_frame = np.where(data_frame, plan_of_key[inverse], -1).astype(index_type)
        times = frames.column(TIME_COLUMN).combine_chunks().cast(pa.int64())
        bus = frames.column(BUS_COLUMN).combine_chunks().cast(pa.int32())
        if tally is not None:
            bus_values = np.asarray(bus.fill_null(0).to_numpy(zero_copy_only=False))
            tally.add(bus_values, keys, data_frame, plan_of_frame, times.to_numpy(), time_reference.decode())
        if not self._plans:
            return []
        order = np.argsort(plan_of_frame, kind="stable")
        sorted_plans = plan_of_frame[order]
        bounds = np.flatnonzero(np.diff(sorted_plans)) + 1
        starts, lengths, values = bits.binary_parts(frames.column("data"))
        padded = bits.padded_values(values, max(plan.width for plan in self._plans))
        chunks = []
        for rows in np.split(order, bounds):
            index = int(plan_of_frame[rows[0]])
            if index < 0:
                continue
            plan = self._plans[index]
            copy_bytes = plan.width - bits.WORD_BYTES
            matrix = bits.payload_matrix(starts[rows], lengths[rows], padded, copy_bytes, plan.width)
            schema = plan.schema.with_metadata({**plan.schema.metadata, TIME_REFERENCE_KEY: time_reference})
            taken = pa.array(rows)
            table = _decode_message(
                plan, matrix, lengths[rows] * 8, times.take(taken), bus.take(taken), schema
            )
            chunks.append(Chunk(plan.name, table))
        return chunks


def _decode_message(
    plan: _MessagePlan,
    matrix: np.ndarray,
    bit_count: np.ndarray,
    times: pa.Array,
    bus: pa.Array,
    schema: pa.Schema,
) -> pa.Table:
    """Decode every signal of one message for all rows of its payload matrix.

    ``bit_count`` is each frame's payload length in bits; ``times`` its ``time_ns`` (int64), ``bus``
    its bus (int32).
    """
    rows = matrix.shape[0]
    raws: dict[str, np.ndarray] = {}
    valid: dict[str, np.ndarray] = {}
    columns: dict[str, pa.Array] = {}
    by_name = {signal.name: signal for signal in plan.signals}
    for signal in plan.signals:
        present = bit_count >= signal.bits_needed
        if signal.multiplexer is not None:
            parent = by_name.get(signal.multiplexer)
            if parent is None or not parent.is_multiplexer or signal.multiplexer_ids is None:
                present = np.zeros(rows, dtype=bool)
            else:
                selected = np.isin(_mux_value(parent, raws[parent.name]), signal.multiplexer_ids)
                present &= valid[parent.name] & selected
        raw = bits.extract_unsigned(matrix, signal.start, signal.length, signal.big_endian)
        raws[signal.name] = raw
        valid[signal.name] = present
        physical = _physical(signal, raw)
        columns[signal.name] = pa.array(physical, pa.float64(), mask=None if present.all() else ~present)
    arrays = [times, bus, *(columns[field.name] for field in list(schema)[2:])]
    return pa.Table.from_arrays(arrays, schema=schema)


class LogDecoding:
    """The DBC decoding of one CAN log: its decoded message chunks and the accounting of its frames.

    Uses the run's compiled decoder (built once per run, cached in ``ctx``); without DBC files it only
    counts. Call :meth:`decode` on every ``can_raw`` chunk of the log in order, then :meth:`finish`.
    """

    def __init__(self, ctx: ReadContext) -> None:
        self._ctx = ctx
        if ctx.dbc_paths:
            self._decoder: DbcDecoder = ctx.cached("dbc", lambda: DbcDecoder.from_files(ctx.dbc_paths))
        else:
            self._decoder = DbcDecoder([], ())
        self._tally = self._decoder.tally()

    def decode(self, frames: pa.Table) -> list[Chunk]:
        """The decoded message chunks of one ``can_raw`` chunk (counted in the log's accounting)."""
        return self._decoder.decode(frames, self._tally)

    def finish(self, path: Path) -> CanDecoding:
        """The accounting of every chunk decoded, appended to ``ctx.can_decoding`` and returned."""
        result = self._tally.result(path.name)
        self._ctx.can_decoding.append(result)
        return result
