"""The lock of an OUT folder: two runs that write into the same OUT never overlap.

``OUT/.tirepipe.lock`` is held with ``flock`` for as long as a command writes into OUT; the kernel
releases it when the process ends, however it ends (kill -9 included), so a stale lock never blocks
the next run. The file records who holds it, for the message the second run prints.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from pipeline.errors import OutFolderError, PipelineError

LOCK_FILE = ".tirepipe.lock"


class OutLocked(PipelineError):
    """Another tirepipe process writes into this OUT folder (exit code 1)."""


def _holder(path: Path) -> str:
    try:
        info = json.loads(path.read_text() or "{}")
    except (OSError, ValueError):
        return "another process"
    started = time.strftime("%Y-%m-%d %H:%M:%S %Z", time.localtime(info.get("started", 0)))
    return f"pid {info.get('pid')} on {info.get('host')} ('{info.get('command', '')}', started {started})"


def out_problem(out: Path, exc: OSError) -> OutFolderError:
    """The one-line error of an OUT folder that the OS refused: what ``out`` is and what is wrong."""
    if out.exists() and not out.is_dir():
        return OutFolderError(f"OUT {out} is a file, not a folder: give a folder (new or earlier OUT)")
    blocker = next((p for p in out.parents if p.exists() and not p.is_dir()), None)
    if blocker is not None and not out.exists():
        return OutFolderError(f"OUT {out} cannot be created: {blocker} is a file, not a folder")
    reason = exc.strerror or type(exc).__name__
    where = f" ({exc.filename})" if exc.filename and Path(exc.filename) != out else ""
    return OutFolderError(f"OUT {out} cannot be written: {reason}{where}")


def _open_lock_file(out: Path, path: Path) -> int:
    """``out`` created if needed and its lock file opened for writing (a file descriptor)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        return os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise out_problem(out, exc) from None


@contextmanager
def out_lock(out: Path, command: str = "") -> Iterator[Path]:
    """Hold the lock of ``out`` (created if needed) or raise :class:`OutLocked` at once;
    :class:`OutFolderError` when ``out`` cannot be created or written (a file, read-only, no access)."""
    path = out / LOCK_FILE
    handle = _open_lock_file(out, path)
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutLocked(
                f"{out} is locked by {_holder(path)}: another tirepipe run is writing into it; "
                "nothing was done (try again when it has finished)"
            ) from None
        info = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "command": command or " ".join(sys.argv),
            "started": time.time(),
        }
        os.ftruncate(handle, 0)
        os.pwrite(handle, json.dumps(info).encode(), 0)
        yield path
    finally:
        os.close(handle)  # releases the flock
