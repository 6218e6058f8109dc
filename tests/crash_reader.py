"""A reader that crashes its process for real, for the tests of crash isolation.

Named in ``TIREPIPE_READERS=crash_reader:READER`` (``tests/`` on the path), it claims files whose
content starts with ``CRASH-``: ``CRASH-SEGV`` dereferences a null pointer in native code (a
segmentation fault, as a damaged file gives inside a reader library), ``CRASH-ABORT`` calls
``abort()``, ``CRASH-EXIT`` ends the process with ``os._exit(3)``. Anything else after the prefix
reads as one stream of one row.
"""

from __future__ import annotations

import ctypes
import os
from collections.abc import Iterator
from pathlib import Path

import pyarrow as pa

from ingest.model import Chunk, ReadContext, Reader

PREFIX = b"CRASH-"


def can_read(path: Path) -> bool:
    if not path.is_file():
        return False
    with path.open("rb") as handle:
        return handle.read(len(PREFIX)) == PREFIX


def _crash(how: bytes) -> None:
    if how.startswith(b"SEGV"):
        ctypes.string_at(0)
    elif how.startswith(b"ABORT"):
        os.abort()
    elif how.startswith(b"EXIT"):
        os._exit(3)


def read(path: Path, ctx: ReadContext) -> Iterator[Chunk]:
    content = path.read_bytes()
    ctx.report_progress(0, 1)
    table = pa.table({"time_ns": pa.array([0], pa.int64()), "value": pa.array([1.0])})
    yield Chunk("crash_test", table)  # written before the crash: must not survive it
    _crash(content[len(PREFIX) :])
    ctx.report_progress(1, 1)


READER = Reader(name="crash", suffixes=(".crash",), can_read=can_read, read=read, version="1")
