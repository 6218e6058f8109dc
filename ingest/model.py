"""What readers produce and what they are given.

A reader turns one file (or bag folder) into :class:`Chunk` objects: a stream name and an Arrow
table whose first column is ``time_ns`` (int64). Chunks of one stream from one file share their
schema; a reader may interleave chunks of several streams (a TDMS file streams its groups segment
by segment). Field metadata carries ``unit`` and ``source_channel``; schema metadata carries
``time_reference`` (``unix`` for absolute time, ``relative`` for time since the first sample).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa

TIME_COLUMN = "time_ns"
TIME_REFERENCE_KEY = b"time_reference"
TIME_UNIX = b"unix"
TIME_RELATIVE = b"relative"
UNIT_KEY = b"unit"
SOURCE_CHANNEL_KEY = b"source_channel"
CAN_RAW_STREAM = "can_raw"
CAN_DECODING_PREFIX = "can_decoding."
CAN_DECODING_DBC_STREAM = CAN_DECODING_PREFIX + "dbc"
CAN_DECODING_UNMATCHED_STREAM = CAN_DECODING_PREFIX + "unmatched"

CAN_RAW_SCHEMA = pa.schema(
    [
        pa.field("time_ns", pa.int64(), metadata={"unit": "ns"}),
        pa.field("bus", pa.int32(), metadata={"unit": ""}),
        pa.field("arbitration_id", pa.uint32(), metadata={"unit": ""}),
        pa.field("is_extended", pa.bool_(), metadata={"unit": ""}),
        pa.field("is_remote", pa.bool_(), metadata={"unit": ""}),
        pa.field("is_error", pa.bool_(), metadata={"unit": ""}),
        pa.field("is_fd", pa.bool_(), metadata={"unit": ""}),
        pa.field("dlc", pa.uint8(), metadata={"unit": ""}),
        pa.field("data", pa.binary(), metadata={"unit": ""}),
    ],
    metadata={TIME_REFERENCE_KEY: TIME_UNIX},
)


@dataclass(frozen=True)
class Chunk:
    """A piece of one stream: ``table`` has ``time_ns`` first, then one column per channel."""

    stream: str
    table: pa.Table


@dataclass(frozen=True)
class Loss:
    """Data a reader could not read from a file it still ingested, counted.

    Attributes:
        unit: what is counted: ``"rows"`` (samples of a DAQ stream), ``"frames"`` (CAN frames),
            ``"messages"`` (MCAP / bag messages), ``"records"`` or ``"bytes"`` where nothing finer
            is known.
        kept: how many of them were read and ingested.
        expected: how many the file's own headers, index or summary announce; None when the
            format announces nothing (e.g. a text log cut off: how much followed is unknown).
        stream: the stream or channel the count is of; ``""`` for the whole file.
    """

    unit: str
    kept: int
    expected: int | None
    stream: str = ""

    @property
    def lost(self) -> int | None:
        """How many were announced but not read; None when the file announces no count."""
        return None if self.expected is None else max(self.expected - self.kept, 0)

    def describe(self) -> str:
        """``"kept 4796 of 10000 rows of stream daq"``, or with no announced count
        ``"kept 852 frames, how many more the file held is unknown"``."""
        of = f" of stream {self.stream}" if self.stream else ""
        if self.expected is None:
            return f"kept {self.kept} {self.unit}{of}, how many more the file held is unknown"
        return f"kept {self.kept} of {self.expected} {self.unit}{of}"


@dataclass(frozen=True)
class Notice:
    """Something a user should know about a file that was still ingested (e.g. recovered data).

    ``loss`` is set when data of the file was lost (cut off, damaged, skipped): a file with such
    a notice is "recovered with loss" in the run's status and report; a notice without it only
    informs (a time zone assumed, storage files read beyond the metadata).
    """

    path: Path
    reader: str
    message: str
    loss: Loss | None = None


@dataclass(frozen=True)
class DbcUse:
    """How one DBC fared on one bus of one CAN log (a row of ``can_decoding.dbc``).

    Attributes:
        bus: the bus (channel number as the log writes it, as in ``can_raw``).
        dbc: file name of the DBC; ``""`` when the run has no DBC at all.
        t_first_ns, t_last_ns: time of the first and last frame (of any kind) on the bus, ns, in the
            log's ``time_reference``.
        frames: data frames on the bus (remote and error frames are never decoded).
        frames_decoded: data frames on the bus this DBC decoded.
        message_names: stream names of this DBC's messages that occurred on the bus, sorted.
    """

    bus: int
    dbc: str
    t_first_ns: int
    t_last_ns: int
    frames: int
    frames_decoded: int
    message_names: tuple[str, ...] = ()

    @property
    def messages(self) -> int:
        """How many distinct messages of this DBC occurred on the bus."""
        return len(self.message_names)


@dataclass(frozen=True)
class UnmatchedId:
    """Data frames of one arbitration id on one bus that no DBC decoded (a row of
    ``can_decoding.unmatched``); ``t_first_ns`` / ``t_last_ns`` are their first and last times, ns."""

    bus: int
    arbitration_id: int
    is_extended: bool
    t_first_ns: int
    t_last_ns: int
    frames: int


@dataclass(frozen=True)
class CanDecoding:
    """The accounting of the DBC decoding of one CAN log.

    Attributes:
        source_file: the log's name relative to the run folder (readers give the file name;
            :func:`ingest.run.ingest_run_files` puts the relative name).
        time_reference: ``unix`` or ``relative``, as the log's ``can_raw`` times.
        dbc: one row per (bus, DBC), buses ascending, DBCs in the order they were given.
        unmatched: one row per (bus, id) no DBC decoded, by bus, then standard before extended, then id.
    """

    source_file: str
    time_reference: str
    dbc: tuple[DbcUse, ...]
    unmatched: tuple[UnmatchedId, ...]


@dataclass
class ReadContext:
    """What a reader may use besides the file itself.

    Attributes:
        dbc_paths: DBC files to decode CAN frames with (the run folder's, then LOGDIR's, then the
            config's; the first that defines an id wins).
        chunk_rows: target rows per chunk for readers that stream large files.
        options: per-format options from the configuration (e.g. ``{"csv": {"sample_rate_hz": 1000}}``).
        notices: readers append a :class:`Notice` for data they recovered or skipped.
        can_decoding: CAN readers append the :class:`CanDecoding` of each log they read to the end.
        progress: called by :meth:`report_progress` with the fraction (0..1) of the current file read;
            None: progress is not reported.
    """

    dbc_paths: tuple[Path, ...] = ()
    chunk_rows: int = 1_000_000
    options: dict[str, dict[str, Any]] = field(default_factory=dict)
    notices: list[Notice] = field(default_factory=list)
    can_decoding: list[CanDecoding] = field(default_factory=list)
    progress: Callable[[float], None] | None = None
    _cache: dict[str, Any] = field(default_factory=dict, repr=False)

    def cached(self, key: str, build: Callable[[], Any]) -> Any:
        """A per-run object built once (e.g. the compiled DBC decoder)."""
        if key not in self._cache:
            self._cache[key] = build()
        return self._cache[key]

    def report_progress(self, done: float, total: float) -> None:
        """Tell how far the reader is in the current file: ``done`` of ``total`` (bytes, records,
        frames: any unit, the same for both). A no-op unless a ``progress`` callable was given;
        readers call it at most every ~1 % or every few MB, and with ``done == total`` at the end."""
        if self.progress is None:
            return
        fraction = 1.0 if total <= 0 else min(max(done / total, 0.0), 1.0)
        self.progress(fraction)


@dataclass(frozen=True)
class Reader:
    """One format: how to recognise a file and how to read it.

    Attributes:
        name: short name used in errors and metadata (``"tdms"``).
        suffixes: lower-case file suffixes (``(".tdms",)``); ``()`` for folder readers.
        can_read: True when the path is of this format (by content where possible).
        read: yields the chunks of the file; raises :class:`ingest.errors.IngestError` subclasses.
        version: version string of the library (or of this reader) recorded in the metadata.
    """

    name: str
    suffixes: tuple[str, ...]
    can_read: Callable[[Path], bool]
    read: Callable[[Path, ReadContext], Iterator[Chunk]]
    version: str
