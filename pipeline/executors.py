"""Where the tasks of a run execute: in this process, on a ``LocalCluster`` or on a Dask cluster.

Every executor is a :class:`concurrent.futures.Executor`, so the pipeline submits the same task
functions whatever runs them. Tasks read and write through paths every worker sees; the manifest
is written only by the client (the process that submitted them).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import sys
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from contextlib import contextmanager

from pipeline.errors import UsageError

CONNECT_TIMEOUT_S = 10.0
ONE_BLAS_THREAD = {name: 1 for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
WORKER_MODULES = (  # what the tasks import, loaded once in the fork server
    "distributed",
    "pipeline.tasks",
    "pipeline.ingest_stage",
    "pipeline.features_stage",
    "pipeline.report_stage",
    "pipeline.recording_inputs",
    "ingest.registry",
    "ingest.readers.tdms",
    "ingest.readers.mdf",
    "ingest.readers.csv_text",
    "ingest.readers.can_logs",
    "ingest.readers.mcap_file",
    "ingest.readers.ros1",
    "ingest.readers.ros2",
    "reports.html",
    "reports.recording",
    "reports.regressions",
)


def slots(executor: Executor) -> int:
    """How many tasks ``executor`` runs at once: the threads of a Dask cluster's workers now, a pool's
    workers, 1 for :class:`SerialExecutor`."""
    if isinstance(executor, StartingCluster):
        return executor.slots()
    client = getattr(executor, "_client", None)
    if client is not None:  # distributed's ClientExecutor
        return max(1, sum(client.nthreads().values()))
    return max(1, int(getattr(executor, "_max_workers", 1)))


class StartingCluster(Executor):
    """A ``LocalCluster`` that starts in the background: until its workers are up (about 2 s, the fork
    server importing the task modules), tasks run one at a time in a thread of this process, so the
    start costs no time; after that every task goes to the cluster."""

    def __init__(self, workers: int, settings: dict) -> None:
        self._workers, self._settings = workers, settings
        self._local = ThreadPoolExecutor(max_workers=1, thread_name_prefix="tirepipe-task")
        self._local_running = 0
        self._lock = threading.Lock()
        self._ready = threading.Event()
        self._cluster = self._client = self._executor = None
        self._error: BaseException | None = None
        self._starter = threading.Thread(target=self._start, name="tirepipe-cluster-start", daemon=True)
        self._starter.start()

    def _start(self) -> None:
        import dask
        from distributed import Client, LocalCluster

        try:
            with dask.config.set(self._settings):
                self._cluster = LocalCluster(
                    n_workers=self._workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                )
                self._client = Client(self._cluster)
                self._executor = self._client.get_executor(pure=False)
        except Exception as exc:  # the tasks go on in this process; see wait_started
            self._error = exc
        finally:
            self._ready.set()

    def wait_started(self) -> None:
        self._ready.wait()
        if self._error is not None:
            raise self._error

    def slots(self) -> int:
        """The cluster's threads once it is up (plus a task still running here), else 1."""
        with self._lock:
            local = self._local_running
        if not self._ready.is_set() or self._executor is None:
            return 1
        return self._workers + local

    def submit(self, fn: Callable, /, *args, **kwargs) -> Future:
        if self._ready.is_set() and self._executor is not None:
            return self._executor.submit(fn, *args, **kwargs)
        with self._lock:
            self._local_running += 1
        future = self._local.submit(fn, *args, **kwargs)
        future.add_done_callback(self._local_done)
        return future

    def _local_done(self, _future: Future) -> None:
        with self._lock:
            self._local_running -= 1

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._local.shutdown(wait=True, cancel_futures=cancel_futures)
        self._ready.wait()
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()


class SerialExecutor(Executor):
    """Runs each task at once, in this process, when it is submitted."""

    def submit(self, fn: Callable, /, *args, **kwargs) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # handed to whoever reads the result, as a pool would
            future.set_exception(exc)
        return future


def available_cores() -> int:
    """The cores this process may run on (the default number of workers)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


@contextmanager
def open_executor(workers: int | None = None, scheduler: str | None = None) -> Iterator[Executor]:
    """The executor of ``tirepipe run``.

    Args:
        workers: processes on this machine; None: one per core. 1 runs everything in this process.
        scheduler: address of a running Dask scheduler (``tcp://host:8786``); its workers run the
            tasks and ``workers`` is ignored.
    """
    if scheduler:
        from distributed import Client

        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            raise UsageError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from exc
        try:
            yield client.get_executor(pure=False)
        finally:
            client.close()
        return
    count = available_cores() if workers is None else workers
    if count < 1:
        raise UsageError(f"--workers must be at least 1, got {count}")
    if count == 1:
        yield SerialExecutor()
        return
    settings = {
        "distributed.worker.multiprocessing-method": start_forkserver(),
        "distributed.nanny.pre-spawn-environ": ONE_BLAS_THREAD,  # Dask's MALLOC_TRIM_THRESHOLD_ left out
        # no statistical profiler sampling every thread's stack each 10 ms: the pages are plain Python
        "distributed.worker.profile.enabled": False,
    }
    executor = StartingCluster(count, settings)
    try:
        yield executor
    finally:
        executor.shutdown()
    try:
        executor.wait_started()
    except Exception as exc:  # every task ran in this process instead: slower, not wrong
        print(
            f"tirepipe: warning: the LocalCluster did not start ({exc}); the run went on serially",
            file=sys.stderr,
        )


def start_forkserver() -> str:
    """Start multiprocessing's fork server with the task modules imported, and return the start
    method for the LocalCluster's workers: ``forkserver`` (each worker is forked from that fresh,
    single-threaded process, so it starts in milliseconds with numpy, pandas, pyarrow, matplotlib
    and the readers already imported, once for all workers), or ``spawn`` where there is none."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return "spawn"
    from multiprocessing import forkserver

    saved = {name: os.environ.get(name) for name in ONE_BLAS_THREAD}
    os.environ.update({name: str(value) for name, value in ONE_BLAS_THREAD.items()})
    try:  # the server reads the environment (one BLAS thread) when it starts, here
        multiprocessing.get_context("forkserver").set_forkserver_preload(list(WORKER_MODULES))
        forkserver.ensure_running()
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
    return "forkserver"
