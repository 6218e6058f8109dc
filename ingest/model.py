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
class Notice:
    """Something a user should know about a file that was still ingested (e.g. recovered data)."""

    path: Path
    reader: str
    message: str


@dataclass
class ReadContext:
    """What a reader may use besides the file itself.

    Attributes:
        dbc_paths: DBC files to decode CAN frames with (those of the run folder and the config).
        chunk_rows: target rows per chunk for readers that stream large files.
        options: per-format options from the configuration (e.g. ``{"csv": {"sample_rate_hz": 1000}}``).
        notices: readers append a :class:`Notice` for data they recovered or skipped.
    """

    dbc_paths: tuple[Path, ...] = ()
    chunk_rows: int = 1_000_000
    options: dict[str, dict[str, Any]] = field(default_factory=dict)
    notices: list[Notice] = field(default_factory=list)
    _cache: dict[str, Any] = field(default_factory=dict, repr=False)

    def cached(self, key: str, build: Callable[[], Any]) -> Any:
        """A per-run object built once (e.g. the compiled DBC decoder)."""
        if key not in self._cache:
            self._cache[key] = build()
        return self._cache[key]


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
