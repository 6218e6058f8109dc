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
import shutil
import subprocess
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
TESTS = Path(__file__).resolve().parent
CRASH_MESSAGE = "bad.crash (crash reader): the reader crashed: its process was killed by signal SIGSEGV"


def crash_log_folder(root: Path, tdms_folder: Path) -> Path:
    """Three runs of real TDMS files (from ``tdms_folder``); ``run_b`` also holds ``bad.crash``,
    which segfaults its reader."""
    logs = root / "logs"
    for run, name in (("run_a", "Digital_Input.tdms"), ("run_b", "raw1.tdms"), ("run_c", "raw1.tdms")):
        (logs / run).mkdir(parents=True)
        shutil.copy2(tdms_folder / name, logs / run / name)
    (logs / "run_b" / "bad.crash").write_bytes(b"CRASH-SEGV")
    return logs


def crash_reader_environment() -> dict[str, str]:
    """This environment with ``tests/`` on the path and this reader named in TIREPIPE_READERS."""
    path = os.pathsep.join(filter(None, (str(TESTS), os.environ.get("PYTHONPATH"))))
    return dict(os.environ, PYTHONPATH=path, TIREPIPE_READERS="crash_reader:READER")


def assert_crash_quarantined(result: subprocess.CompletedProcess, out: Path, status: str) -> None:
    """Exit 1 with the crash named once as the run's failure; the other runs went through."""
    assert result.returncode == 1, result.stderr
    assert CRASH_MESSAGE in result.stdout
    assert "crash_reader.py line" in result.stdout  # the Python frame that was running
    assert "Traceback" not in result.stderr + result.stdout
    for run in ("run_a", "run_c"):
        assert (out / "ingested" / f"run={run}").is_dir()
        assert (out / "reports" / "runs" / f"{run}.html").is_file()
    run_b = out / "ingested" / "run=run_b"  # the run's good file is kept, nothing of the crashed one
    assert [p.name for p in run_b.glob("stream=*")] and not list(run_b.glob("stream=crash_test"))
    line = next(line for line in status.splitlines() if "run_b" in line and "ingest" in line)
    assert "quarantined" in line and "SIGSEGV" in line
