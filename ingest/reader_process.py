"""Reading a file in a child process, so that a crash of a reader's native code fails one file.

The readers run numpy, pyarrow, asammdf, npTDMS and compiled decompressors over bytes of the
file: a damaged file can make such code segfault or abort, which in the pipeline's own process
would end the whole campaign with no message. Each file is therefore read by a child process
(:class:`ReaderProcess`, one Python interpreter started once and reused for file after file); it
writes the file's streams into the staging folder itself and sends back the rows, notices and CAN
accounting. When it dies instead (a signal, an abort, the kernel's out-of-memory killer), the
parent raises :class:`~ingest.errors.ReaderCrashed` naming the file, the reader, the signal and
the innermost Python frame that was running, removes what the child left half-written, and the
next file gets a fresh child.

The protocol: length-prefixed pickles over two pipes. The parent sends a :class:`ReadRequest`; the
child answers with any number of ``("progress", fraction)`` and one ``("done", ReadResult)``.
"""

from __future__ import annotations

import os
import pickle
import re
import resource
import signal
import struct
import subprocess
import sys
import sysconfig
import tempfile
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ingest.errors import IngestError, ReaderCrashed
from ingest.model import CanDecoding, Notice, ReadContext

_LENGTH = struct.Struct("<Q")  # byte length of the pickle that follows
_CHILD_MAIN = "from ingest.reader_process import child_main; child_main()"
_CRASH_LOG_ENV = "TIREPIPE_READER_CRASH_LOG"  # the fd of the file faulthandler writes to
MEMORY_PER_FILE_BYTE = 64  # memory a reader may take per byte of its file
MEMORY_FLOOR_BYTES = 4 << 30  # ... and at least this (the libraries, a DBC, decoded tables)
MEMORY_SHARE = 0.5  # ... and at most this share of the machine's memory
_FRAME = re.compile(r'\s+File "(?P<file>[^"]+)", line (?P<line>\d+) in (?P<function>\S+)')  # faulthandler's


@dataclass(frozen=True)
class ReadRequest:
    """One file for the child to read into ``staging``.

    Attributes:
        path: the file (or bag folder).
        relative_name: its name relative to the run folder (names its output files).
        reader: name of the reader chosen for it (:func:`ingest.registry.reader_named`).
        sha256: hex digest of the file, stamped on its columns.
        run_id: the run, stamped on its columns.
        staging: the run's staging folder.
        dbc_paths, options, chunk_rows: the :class:`~ingest.model.ReadContext` of the run.
        extra_readers: the value of ``TIREPIPE_READERS`` the reader was chosen under.
        report_progress: send the fraction read as the reader reports it.
    """

    path: Path
    relative_name: str
    reader: str
    sha256: str
    run_id: str
    staging: Path
    dbc_paths: tuple[Path, ...]
    options: dict[str, dict[str, Any]]
    chunk_rows: int
    extra_readers: str = ""
    report_progress: bool = False


@dataclass(frozen=True)
class ReadResult:
    """What came of a :class:`ReadRequest`: the rows per stream written, or ``error``."""

    rows: dict[str, int] = field(default_factory=dict)
    notices: tuple[Notice, ...] = ()
    can_decoding: tuple[CanDecoding, ...] = ()
    error: str = ""


def read_source(request: ReadRequest, ctx: ReadContext) -> ReadResult:
    """Read ``request.path`` with its reader into the staging folder, in this process.

    A failure (any exception of the reader or the libraries under it) leaves nothing of the file
    in the staging folder and comes back as ``error``; the notices the reader added are returned
    either way.
    """
    from ingest.registry import reader_named
    from ingest.writer import SourceInfo, SourceWriter

    reader = reader_named(request.reader, request.extra_readers)
    source = SourceInfo(request.path, request.relative_name, request.sha256, reader.name, reader.version)
    writer = SourceWriter(request.staging, source, request.run_id)
    first_notice = len(ctx.notices)
    try:
        for chunk in reader.read(request.path, ctx):
            writer.write(chunk)
        refuse_empty(request.path, reader.name, writer.rows(), ctx.notices, first_notice)
        rows = writer.commit()
    except Exception as exc:  # one bad file must not stop the others; a library's own error is reported
        writer.abort()
        if isinstance(exc, IngestError):
            message = str(exc)
        elif isinstance(exc, MemoryError):
            limit = memory_limit_bytes(request.path) / 2**30
            message = (
                f"{request.path} ({reader.name} reader): out of memory (limit {limit:.1f} GiB for this file)"
            )
        else:
            message = f"{request.path} ({reader.name} reader): unexpected {type(exc).__name__}: {exc}"
        return ReadResult(notices=tuple(ctx.notices[first_notice:]), error=message)
    except BaseException:
        writer.abort()
        raise
    return ReadResult(rows, tuple(ctx.notices[first_notice:]), tuple(ctx.can_decoding))


def refuse_empty(path: Path, reader: str, rows: dict[str, int], notices: list[Notice], first: int) -> None:
    """Decide on a file whose streams hold no row at all (``rows``: rows per stream, before publishing).

    When its reader recorded why (notices about ``path`` from index ``first`` of ``notices``: data
    cut off, damaged or skipped), the file promised rows and yielded none: raises
    :class:`~ingest.errors.IngestError` naming the file, the reader and those reasons (moved out of
    ``notices`` into the error). Without such a notice nothing was lost, the file holds no data (an
    MCAP or bag without messages): it stays ingested with 0 rows and a notice says so.
    """
    if any(rows.values()):
        return
    own = [n for n in notices[first:] if n.path == path]
    if not own:
        notices.append(Notice(path, reader, "the file holds no data: ingested with 0 rows"))
        return
    notices[first:] = [n for n in notices[first:] if n.path != path]
    raise IngestError(path, reader, "no rows could be read: " + "; ".join(n.message for n in own))


def _send(fd: int, message: object) -> None:
    data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    view = memoryview(_LENGTH.pack(len(data)) + data)
    while view:
        view = view[os.write(fd, view) :]


def _receive(fd: int) -> Any:
    """The next message on ``fd``; raises EOFError when the other side is gone."""
    (length,) = _LENGTH.unpack(_read_exactly(fd, _LENGTH.size))
    return pickle.loads(_read_exactly(fd, length))


def _read_exactly(fd: int, size: int) -> bytes:
    parts, remaining = [], size
    while remaining:
        part = os.read(fd, min(remaining, 1 << 20))
        if not part:
            raise EOFError
        parts.append(part)
        remaining -= len(part)
    return b"".join(parts)


def memory_limit_bytes(path: Path) -> int:
    """The memory a reader may take for ``path``: :data:`MEMORY_PER_FILE_BYTE` times the file's size
    (a bag folder: its files), at least :data:`MEMORY_FLOOR_BYTES`, at most
    :data:`MEMORY_SHARE` of the machine's memory. A damaged size field that makes a library ask for
    more fails the file with :class:`MemoryError` instead of waking the kernel's out-of-memory
    killer, which could take the pipeline (or another process) with it."""
    size = (
        sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
        if path.is_dir()
        else path.stat().st_size
    )
    total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    return int(min(max(MEMORY_FLOOR_BYTES, MEMORY_PER_FILE_BYTE * size), MEMORY_SHARE * total))


def _limit_memory(limit: int) -> None:
    """Set this process's soft limit of data memory (heap and private mappings) to ``limit`` bytes."""
    _, hard = resource.getrlimit(resource.RLIMIT_DATA)
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    resource.setrlimit(resource.RLIMIT_DATA, (limit, hard))


def serve(requests_fd: int, replies_fd: int) -> None:
    """The child's loop: read each request, answer it, until the parent closes its end."""
    context: ReadContext | None = None
    context_key: tuple = ()
    while True:
        try:
            request: ReadRequest = _receive(requests_fd)
        except EOFError:
            return
        key = (request.dbc_paths, repr(request.options), request.chunk_rows)
        if context is None or key != context_key:  # the DBC decoders are kept for the run's next file
            context, context_key = ReadContext(request.dbc_paths, request.chunk_rows, request.options), key
        context.notices, context.can_decoding = [], []
        _limit_memory(memory_limit_bytes(request.path))
        context.progress = (
            (lambda fraction: _send(replies_fd, ("progress", fraction))) if request.report_progress else None
        )
        _send(replies_fd, ("done", read_source(request, context)))


class ReaderProcess:
    """One child interpreter that reads files for this process, one at a time."""

    def __init__(self) -> None:
        requests_read, self._requests = os.pipe()
        self._replies, replies_write = os.pipe()
        self._crash_log = tempfile.TemporaryFile(prefix="tirepipe-reader-")
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p or os.getcwd() for p in sys.path))
        self._process = subprocess.Popen(
            [sys.executable, "-c", _CHILD_MAIN, str(requests_read), str(replies_write)],
            pass_fds=(requests_read, replies_write, self._crash_log.fileno()),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            env=env | {_CRASH_LOG_ENV: str(self._crash_log.fileno())},
        )
        os.close(requests_read)
        os.close(replies_write)

    def read(self, request: ReadRequest, progress: Callable[[float], None] | None) -> ReadResult:
        """Have the child read ``request``; raises :class:`ReaderCrashed` when it dies doing so."""
        try:
            _send(self._requests, request)
            while True:
                kind, payload = _receive(self._replies)
                if kind == "done":
                    return payload
                if progress is not None:
                    progress(payload)
        except (EOFError, BrokenPipeError):
            raise self._crashed(request) from None

    def _crashed(self, request: ReadRequest) -> ReaderCrashed:
        code = self._process.wait()
        where = self._crashed_frame()
        self.close()
        if code < 0:
            how = f"killed by signal {_signal_name(-code)}"
            if -code == signal.SIGKILL:
                how += " (out of memory, or killed from outside)"
        else:
            how = f"exited with code {code}"
        if where:
            how += f" in {where}"
        return ReaderCrashed(request.path, request.reader, f"the reader crashed: its process was {how}")

    def _crashed_frame(self) -> str:
        """The innermost frame outside the standard library of the stack faulthandler wrote at the
        crash: ``asammdf/blocks/mdf_v4.py line 1234 in _get_scalar`` (site-packages left out)."""
        self._crash_log.seek(0)
        text = self._crash_log.read().decode("utf-8", "replace")
        stdlib = sysconfig.get_paths()["stdlib"]
        for line in text.splitlines():
            match = _FRAME.match(line)
            if match and not match["file"].startswith(stdlib):
                where = match["file"].split("site-packages/", 1)[-1]
                return f"{where} line {match['line']} in {match['function']}"
        return ""

    def close(self, kill: bool = False) -> None:
        """End the child (it exits when its request pipe closes; ``kill``: at once) and release the
        pipes."""
        if kill:
            self._process.kill()
        for fd in (self._requests, self._replies):
            try:
                os.close(fd)
            except OSError:
                pass
        self._requests = self._replies = -1
        self._process.wait()
        self._crash_log.close()


def _signal_name(number: int) -> str:
    try:
        name = signal.Signals(number).name
    except ValueError:
        return str(number)
    return f"{name} ({signal.strsignal(number)})" if signal.strsignal(number) else name


_idle: list[ReaderProcess] = []
_idle_lock = threading.Lock()


def prestart() -> None:
    """Start a child now if this process has no idle one, so that its interpreter starts (about a
    second: numpy, pyarrow and the reader libraries) while this process looks at the run's files."""
    with _idle_lock:
        if not _idle:
            _idle.append(ReaderProcess())


def read_isolated(request: ReadRequest, progress: Callable[[float], None] | None = None) -> ReadResult:
    """Read ``request`` in a child process (an idle one of this process, or a new one); a child that
    crashed is not reused. Thread-safe: each thread reading at the same time gets its own child."""
    with _idle_lock:
        child = _idle.pop() if _idle else None
    if child is None:
        child = ReaderProcess()
    try:
        result = child.read(request, progress)
    except ReaderCrashed:
        _remove_partial_output(request)
        raise
    except BaseException:
        child.close()
        raise
    with _idle_lock:
        _idle.append(child)
    return result


def _remove_partial_output(request: ReadRequest) -> None:
    """Delete the half-written stream files a crashed child left for ``request``'s file, and the
    stream folders that are left empty."""
    from ingest.writer import stream_name

    pattern = f".{stream_name(request.relative_name)}.parquet.tmp"
    for folder in request.staging.glob("stream=*"):
        (folder / pattern).unlink(missing_ok=True)
        if folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()


def child_main() -> None:
    """The child interpreter: Ctrl-C is the parent's to handle (it ends the child), a crash writes
    the stack of the crashed thread to the parent's crash log, then :func:`serve`."""
    import faulthandler

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    crash_log = os.environ.get(_CRASH_LOG_ENV)
    if crash_log is not None:
        _crash_log_file.append(os.fdopen(int(crash_log), "w"))
        faulthandler.enable(_crash_log_file[0], all_threads=False)
    serve(int(sys.argv[1]), int(sys.argv[2]))


_crash_log_file: list = []  # kept open for faulthandler as long as the child lives
