"""What the DBCs made of one CAN log: frames per bus, frames and messages each DBC decoded, and the
arbitration ids no DBC knows, counted chunk by chunk as the log is decoded.

:class:`DecodingTally` is fed by :meth:`ingest.can.dbc.DbcDecoder.decode` with the match of every
frame of a ``can_raw`` chunk; :meth:`DecodingTally.result` gives the
:class:`~ingest.model.CanDecoding` of the file, and :func:`dbc_table` / :func:`unmatched_table` its
two derived streams (``can_decoding.dbc``, ``can_decoding.unmatched``; schemas below). All counting is
vectorised over the chunk; Python loops run over buses and (bus, id) pairs only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pyarrow as pa

from ingest.model import TIME_REFERENCE_KEY, TIME_UNIX, UNIT_KEY, CanDecoding, DbcUse, UnmatchedId

EXTENDED_FLAG = 0x80000000
_BUS_SHIFT = np.uint64(33)  # (bus code << 33) | frame key: the key holds the id and the extended flag
_KEY_MASK = np.uint64((1 << 33) - 1)
_NO_TIME_LOW = np.iinfo(np.int64).max
_NO_TIME_HIGH = np.iinfo(np.int64).min
_DIRECT_BUSES = 64  # bus numbers 0..63 are their own group codes (no hashing)


def _field(name: str, type_: pa.DataType, unit: str) -> pa.Field:
    return pa.field(name, type_, metadata={UNIT_KEY: unit.encode()})


DBC_SCHEMA = pa.schema(
    [
        _field("t_first_ns", pa.int64(), "ns"),
        _field("t_last_ns", pa.int64(), "ns"),
        _field("source_file", pa.string(), ""),
        _field("bus", pa.int32(), ""),
        _field("dbc", pa.string(), ""),
        _field("frames", pa.int64(), "1"),
        _field("frames_decoded", pa.int64(), "1"),
        _field("messages", pa.int64(), "1"),
    ]
)
UNMATCHED_SCHEMA = pa.schema(
    [
        _field("t_first_ns", pa.int64(), "ns"),
        _field("t_last_ns", pa.int64(), "ns"),
        _field("source_file", pa.string(), ""),
        _field("bus", pa.int32(), ""),
        _field("arbitration_id", pa.uint32(), ""),
        _field("is_extended", pa.bool_(), ""),
        _field("frames", pa.int64(), "1"),
    ]
)


@dataclass
class _Span:
    """Frames counted and the earliest / latest time seen, ns."""

    frames: int = 0
    first: int = int(_NO_TIME_LOW)
    last: int = int(_NO_TIME_HIGH)

    def add(self, frames: int, first: int, last: int) -> None:
        self.frames += frames
        self.first = min(self.first, first)
        self.last = max(self.last, last)


def _bus_codes(bus: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A group code per frame and the bus of each code (some codes may have no frame)."""
    low, high = int(bus.min()), int(bus.max())
    if low >= 0 and high < _DIRECT_BUSES:
        return bus, np.arange(high + 1, dtype=np.int64)
    codes, buses = pd.factorize(bus)
    return codes, np.asarray(buses, dtype=np.int64)


def _group_spans(codes: np.ndarray, groups: int, times: np.ndarray) -> tuple[np.ndarray, ...]:
    """Rows, earliest and latest of ``times`` per group code ``0..groups-1`` (int64 arrays)."""
    count = np.bincount(codes, minlength=groups)
    first = np.full(groups, _NO_TIME_LOW, dtype=np.int64)
    last = np.full(groups, _NO_TIME_HIGH, dtype=np.int64)
    np.minimum.at(first, codes, times)
    np.maximum.at(last, codes, times)
    return count, first, last


class DecodingTally:
    """Accumulates, over the ``can_raw`` chunks of one log, what the DBCs decoded.

    Args:
        dbc_names: file names of the DBCs, in the order given (empty: the run has no DBC).
        message_names: stream name of every message plan of the decoder, by plan index.
        dbc_of_message: index into ``dbc_names`` of every message plan.
    """

    def __init__(
        self, dbc_names: Sequence[str], message_names: Sequence[str], dbc_of_message: Sequence[int]
    ) -> None:
        self._dbc_names = tuple(dbc_names)
        self._message_names = tuple(message_names)
        self._dbc_of_message = np.asarray(dbc_of_message, dtype=np.int64)
        self._buses: dict[int, _Span] = {}
        self._data_frames: dict[int, int] = {}
        self._decoded: dict[tuple[int, int], int] = {}
        self._unmatched: dict[tuple[int, int], _Span] = {}
        self._time_reference = TIME_UNIX.decode()

    def add(
        self,
        bus: np.ndarray,
        keys: np.ndarray,
        data_frame: np.ndarray,
        message_of_frame: np.ndarray,
        times: np.ndarray,
        time_reference: str,
    ) -> None:
        """Count one chunk of frames.

        Args:
            bus: bus of each frame.
            keys: arbitration id of each frame, ``| 0x80000000`` for extended ids (uint64).
            data_frame: not a remote or error frame.
            message_of_frame: plan index of the message that decoded the frame, -1 for none.
            times: ``time_ns`` of each frame, ns.
            time_reference: ``unix`` or ``relative`` (the chunk's schema metadata).
        """
        if not len(bus):
            return
        self._time_reference = time_reference
        bus_code, buses = _bus_codes(np.asarray(bus, dtype=np.int64))
        times = np.asarray(times, dtype=np.int64)
        count, first, last = _group_spans(bus_code, len(buses), times)
        data = np.bincount(bus_code[data_frame], minlength=len(buses))
        for k, value in enumerate(buses.tolist()):
            if not count[k]:
                continue
            self._buses.setdefault(value, _Span()).add(int(count[k]), int(first[k]), int(last[k]))
            self._data_frames[value] = self._data_frames.get(value, 0) + int(data[k])
        self._add_decoded(bus_code, buses, message_of_frame)
        self._add_unmatched(bus_code, buses, keys, data_frame & (message_of_frame < 0), times)

    def _add_decoded(self, bus_code: np.ndarray, buses: np.ndarray, message_of_frame: np.ndarray) -> None:
        plans = len(self._message_names)
        decoded = message_of_frame >= 0
        if not plans or not decoded.any():
            return
        pair = bus_code[decoded].astype(np.int64) * plans + message_of_frame[decoded]
        counts = np.bincount(pair, minlength=len(buses) * plans)
        for code in np.flatnonzero(counts).tolist():
            key = (int(buses[code // plans]), code % plans)
            self._decoded[key] = self._decoded.get(key, 0) + int(counts[code])

    def _add_unmatched(
        self,
        bus_code: np.ndarray,
        buses: np.ndarray,
        keys: np.ndarray,
        undecoded: np.ndarray,
        times: np.ndarray,
    ) -> None:
        if not undecoded.any():
            return
        combined = (bus_code[undecoded].astype(np.uint64) << _BUS_SHIFT) | np.asarray(
            keys[undecoded], dtype=np.uint64
        )
        code, unique = pd.factorize(combined)
        count, first, last = _group_spans(code, len(unique), times[undecoded])
        bus_of = (unique >> _BUS_SHIFT).astype(np.int64)
        key_of = (unique & _KEY_MASK).astype(np.int64)
        for k in range(len(unique)):
            where = (int(buses[bus_of[k]]), int(key_of[k]))
            self._unmatched.setdefault(where, _Span()).add(int(count[k]), int(first[k]), int(last[k]))

    def _dbc_rows(self, bus: int, span: _Span) -> list[DbcUse]:
        frames = self._data_frames[bus]
        if not self._dbc_names:
            return [DbcUse(bus, "", span.first, span.last, frames, 0)]
        rows = []
        for index, name in enumerate(self._dbc_names):
            plans = np.flatnonzero(self._dbc_of_message == index).tolist()
            seen = [plan for plan in plans if (bus, plan) in self._decoded]
            decoded = sum(self._decoded[(bus, plan)] for plan in seen)
            names = tuple(sorted(self._message_names[plan] for plan in seen))
            rows.append(DbcUse(bus, name, span.first, span.last, frames, decoded, names))
        return rows

    def result(self, source_file: str) -> CanDecoding:
        """The accounting of every chunk added so far (rows ordered as :class:`CanDecoding` says)."""
        dbc_rows = [row for bus in sorted(self._buses) for row in self._dbc_rows(bus, self._buses[bus])]
        unmatched = [
            UnmatchedId(
                bus, key & ~EXTENDED_FLAG, bool(key & EXTENDED_FLAG), span.first, span.last, span.frames
            )
            for (bus, key), span in self._unmatched.items()
        ]
        unmatched.sort(key=lambda row: (row.bus, row.is_extended, row.arbitration_id))
        return CanDecoding(source_file, self._time_reference, tuple(dbc_rows), tuple(unmatched))


def _with_time_reference(schema: pa.Schema, decoding: CanDecoding) -> pa.Schema:
    return schema.with_metadata({TIME_REFERENCE_KEY: decoding.time_reference.encode()})


def dbc_table(decoding: CanDecoding) -> pa.Table:
    """The ``can_decoding.dbc`` rows of one log (:data:`DBC_SCHEMA`, ``time_reference`` of the log)."""
    rows = decoding.dbc
    columns = {
        "t_first_ns": [r.t_first_ns for r in rows],
        "t_last_ns": [r.t_last_ns for r in rows],
        "source_file": [decoding.source_file] * len(rows),
        "bus": [r.bus for r in rows],
        "dbc": [r.dbc for r in rows],
        "frames": [r.frames for r in rows],
        "frames_decoded": [r.frames_decoded for r in rows],
        "messages": [r.messages for r in rows],
    }
    return pa.table(columns, schema=_with_time_reference(DBC_SCHEMA, decoding))


def unmatched_table(decoding: CanDecoding) -> pa.Table:
    """The ``can_decoding.unmatched`` rows of one log (:data:`UNMATCHED_SCHEMA`)."""
    rows = decoding.unmatched
    columns = {
        "t_first_ns": [r.t_first_ns for r in rows],
        "t_last_ns": [r.t_last_ns for r in rows],
        "source_file": [decoding.source_file] * len(rows),
        "bus": [r.bus for r in rows],
        "arbitration_id": [r.arbitration_id for r in rows],
        "is_extended": [r.is_extended for r in rows],
        "frames": [r.frames for r in rows],
    }
    return pa.table(columns, schema=_with_time_reference(UNMATCHED_SCHEMA, decoding))


def _id_text(bus: int, arbitration_id: int, is_extended: bool) -> str:
    """``0x123 (bus 1)``; extended ids with all 8 hex digits: ``0x18FEF100 (bus 1)``."""
    digits = 8 if is_extended else 3
    return f"0x{arbitration_id:0{digits}X} (bus {bus})"


def summary_lines(decodings: Sequence[CanDecoding], top: int = 5) -> list[str]:
    """What the DBCs decoded in the CAN logs of a run, as text lines (empty without CAN logs).

    One line per DBC: frames decoded of the data frames of every log (per bus when the run has
    several) and the distinct messages seen; then one line with the ids no DBC decoded, the ``top``
    most frequent first with their frame counts, then ``... and N more``.
    """
    rows = [row for decoding in decodings for row in decoding.dbc]
    if not rows:
        return []
    buses: dict[int, int] = {}
    for decoding in decodings:
        for bus, frames in {row.bus: row.frames for row in decoding.dbc}.items():
            buses[bus] = buses.get(bus, 0) + frames
    total = sum(buses.values())
    lines = []
    for dbc in dict.fromkeys(row.dbc for row in rows):
        used = [row for row in rows if row.dbc == dbc]
        decoded = sum(row.frames_decoded for row in used)
        messages = {name for row in used for name in row.message_names}
        per_bus = ""
        if len(buses) > 1:
            by_bus = {bus: sum(r.frames_decoded for r in used if r.bus == bus) for bus in sorted(buses)}
            per_bus = " (" + ", ".join(f"bus {b}: {n} of {buses[b]}" for b, n in by_bus.items()) + ")"
        name = dbc or "no DBC"
        lines.append(f"{name}: {decoded} of {total} frames decoded{per_bus}, {len(messages)} messages")
    unmatched: dict[tuple[int, int, bool], int] = {}
    for decoding in decodings:
        for row in decoding.unmatched:
            key = (row.bus, row.arbitration_id, row.is_extended)
            unmatched[key] = unmatched.get(key, 0) + row.frames
    if unmatched:
        ranked = sorted(unmatched.items(), key=lambda item: (-item[1], item[0]))
        shown = ", ".join(f"{_id_text(*key)} {frames}" for key, frames in ranked[:top])
        more = f", ... and {len(ranked) - top} more" if len(ranked) > top else ""
        frames = sum(unmatched.values())
        lines.append(f"ids no DBC decodes ({len(ranked)} ids, {frames} frames): {shown}{more}")
    return lines
