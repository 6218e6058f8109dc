"""``tirepipe run --scheduler ADDR`` on a real Dask cluster and ``--workers N`` on a LocalCluster.

A ``dask scheduler`` and two ``dask worker`` processes are started on localhost; the run sends its
tasks to them and its outputs must equal, byte for byte, those of a serial run of the same logs.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from crash_reader import assert_crash_quarantined, crash_log_folder, crash_reader_environment
from real_files import REAL

from pipeline.cli import main
from pipeline.executors import CONNECT_TIMEOUT_S, SerialExecutor
from pipeline.run_stage import run_campaign

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
SEED = 11
RUNS = ("braking_30mph", "sine_med_30mph", "standstill_noise", "straight_30mph_30psi")
UNREACHABLE = "tcp://127.0.0.1:1"
SCHEDULER_OPTIONS = ("--host", "127.0.0.1", "--port", "0", "--no-dashboard")
WORKER_OPTIONS = ("--nthreads", "1", "--nworkers", "1", "--no-dashboard", "--local-directory")
NOT_COMPARED = (".tirepipe.lock", "sources.json")  # plus manifest.sqlite* and the *.rrd recordings


@dataclass(frozen=True)
class Reference:
    logs: Path
    out: Path  # OUT of a serial run of ``logs``


@dataclass(frozen=True)
class Cluster:
    address: str
    client: object  # a distributed.Client of the test, besides the one of the tirepipe process
    workers: frozenset[str]  # the addresses of the two worker processes


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Reference:
    """The smoke campaign and the OUT of a serial run of it."""
    root = tmp_path_factory.mktemp("dask_reference")
    logs, out = root / "logs", root / "out"
    assert main(["generate", "--campaign", "smoke", "--seed", str(SEED), str(logs)]) == 0
    summary = run_campaign(logs, out, executor=SerialExecutor())
    assert not summary.failed, summary.failed
    return Reference(logs, out)


@dataclass
class Attempt:
    process: subprocess.Popen
    thread: threading.Thread
    started: float
    out: Path
    ended: float | None = None  # the monotonic time the process ended, once it has
    stderr: str = ""


@pytest.fixture(scope="module", autouse=True)
def unreachable_attempt(tmp_path_factory) -> Iterator[Attempt]:
    """``tirepipe run --scheduler`` with nothing listening at the address, started before the other
    tests: it only waits for the connect timeout, so it waits while they run."""
    root = tmp_path_factory.mktemp("dask_unreachable")
    logs, out = root / "logs", root / "out"
    logs.mkdir()
    started = time.monotonic()
    process = subprocess.Popen(
        [sys.executable, "-m", "pipeline", "run", str(logs), "--out", str(out), "--scheduler", UNREACHABLE],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )

    def wait() -> None:
        _, attempt.stderr = process.communicate()
        attempt.ended = time.monotonic()

    attempt = Attempt(process, threading.Thread(target=wait, daemon=True), started, out)
    attempt.thread.start()
    try:
        yield attempt
    finally:
        if process.poll() is None:
            process.kill()
        attempt.thread.join(timeout=10)


def _stop(processes: list[subprocess.Popen]) -> None:
    """Terminate each process with its process group (a worker's nanny and its child), then kill
    what is still alive."""
    for process in processes:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGTERM)
    for process in processes:
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=10)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory) -> Iterator[Cluster]:
    """A ``dask scheduler`` and two single-threaded ``dask worker`` processes on localhost."""
    from distributed import Client

    root = tmp_path_factory.mktemp("dask_cluster")
    scheduler_file = root / "scheduler.json"
    processes: list[subprocess.Popen] = []

    def start(log: str, *args: str) -> None:
        with open(root / log, "w") as stream:
            processes.append(
                subprocess.Popen(
                    [str(BIN / "dask"), *args],
                    cwd=REPO,
                    stdout=stream,
                    stderr=subprocess.STDOUT,
                    start_new_session=True,
                    env=crash_reader_environment(),  # the workers know the test's crashing reader
                )
            )

    client = None
    try:
        start("scheduler.log", "scheduler", *SCHEDULER_OPTIONS, "--scheduler-file", str(scheduler_file))
        deadline = time.monotonic() + 60
        while not scheduler_file.is_file():
            assert processes[0].poll() is None, (root / "scheduler.log").read_text()
            assert time.monotonic() < deadline, "the scheduler wrote no scheduler file in 60 s"
            time.sleep(0.1)
        for i in range(2):
            scratch = str(root / f"worker{i}")
            start(
                f"worker{i}.log", "worker", "--scheduler-file", str(scheduler_file), *WORKER_OPTIONS, scratch
            )
        client = Client(scheduler_file=str(scheduler_file), timeout=60)
        client.wait_for_workers(2, timeout=60)
        client.get_task_stream()  # installs the scheduler's task-stream plugin: it records from now on
        workers = frozenset(client.scheduler_info()["workers"])
        assert len(workers) == 2
        yield Cluster(client.scheduler.address, client, workers)
    finally:
        if client is not None:
            client.close()
        _stop(processes)


def _tirepipe(*args: str, cwd: Path = REPO, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pipeline", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _compared(out: Path) -> dict[str, bytes]:
    """Every non-hidden file of OUT that is byte-deterministic, by path relative to OUT."""
    files = {}
    for path in sorted(out.rglob("*")):
        relative = path.relative_to(out)
        if not path.is_file() or any(part.startswith(".") for part in relative.parts):
            continue
        if path.name in NOT_COMPARED or path.name.startswith("manifest.sqlite") or path.suffix == ".rrd":
            continue
        files[relative.as_posix()] = path.read_bytes()
    return files


def _assert_same_outputs(out: Path, reference: Path) -> None:
    got, expected = _compared(out), _compared(reference)
    assert sorted(got) == sorted(expected)
    assert any(name.startswith("ingested/") for name in expected)
    assert any(name.startswith("features/") for name in expected)
    assert "reports/index.html" in expected
    assert [name for name in expected if got[name] != expected[name]] == []
    for run in RUNS:
        recording = out / "recordings" / f"{run}.rrd"
        assert recording.is_file() and recording.stat().st_size > 0, recording


def _task_prefix(key) -> str:
    key = key[0] if isinstance(key, tuple) else key
    return str(key).rsplit("-", 5)[0]


def _status_states(out: Path, capsys) -> list[str]:
    capsys.readouterr()
    assert main(["status", str(out)]) == 0
    return [line.split(maxsplit=2)[2] for line in capsys.readouterr().out.splitlines() if line.strip()]


def test_scheduler_run_equals_serial(reference, cluster, tmp_path, capsys):
    """A run on the cluster gives the serial run's bytes, and its tasks ran on the two workers.

    Where a task ran is read from the scheduler's task stream: the scheduler itself records, for
    every task a worker finished, the worker's address. A task run in the tirepipe process (the
    client) never reaches the scheduler, so it would be missing from the stream; the addresses tie
    each recorded task to one of the two ``dask worker`` processes started here. The manifest
    cannot tell (the client alone writes it, whoever ran the task).
    """
    out = tmp_path / "out"
    since = time.time()
    result = _tirepipe("run", str(reference.logs), "--out", str(out), "--scheduler", cluster.address)
    assert result.returncode == 0, result.stderr
    _assert_same_outputs(out, reference.out)

    stream = cluster.client.get_task_stream(start=since)
    assert stream
    assert {entry["worker"] for entry in stream} == cluster.workers  # both workers, and only them
    assert all(entry["status"] == "OK" for entry in stream)
    kinds = Counter(_task_prefix(entry["key"]) for entry in stream)
    assert kinds["ingest_task"] == len(RUNS) and kinds["features_task"] == len(RUNS)
    assert kinds["run_report_task"] == len(RUNS) and kinds["campaign_report_task"] == 1

    since = time.time()
    again = _tirepipe("run", str(reference.logs), "--out", str(out), "--scheduler", cluster.address)
    assert again.returncode == 0, again.stderr
    assert "nothing to do" in again.stdout
    assert len(cluster.client.get_task_stream(start=since)) == 0
    states = _status_states(out, capsys)
    assert len(states) == 3 * len(RUNS) + 1 and set(states) == {"up to date"}


def test_relative_paths_reach_the_workers(reference, cluster, tmp_path):
    """Relative LOGDIR and OUT work on a cluster whose workers have another working directory
    (the workers here run in the repository, the client in ``tmp_path``)."""
    logs = os.path.relpath(reference.logs, tmp_path)
    result = _tirepipe(
        "run", logs, "--out", "out", "--until", "features", "--scheduler", cluster.address, cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr
    stages = ("ingested/", "features/")
    got = {k: v for k, v in _compared(tmp_path / "out").items() if k.startswith(stages)}
    expected = {k: v for k, v in _compared(reference.out).items() if k.startswith(stages)}
    assert sorted(got) == sorted(expected) and expected
    assert [name for name in expected if got[name] != expected[name]] == []


def test_a_reader_crash_on_a_worker_is_one_failed_file(cluster, tmp_path):
    """A segfault in a reader on a ``dask worker`` fails that file, not the worker: the run is
    quarantined, the other runs complete on the cluster, both workers stay up."""
    logs, out = crash_log_folder(tmp_path, REAL / "tdms" / "npTDMS"), tmp_path / "out"
    result = _tirepipe("run", str(logs), "--out", str(out), "--scheduler", cluster.address)
    status = _tirepipe("status", str(out))
    assert status.returncode == 1
    assert_crash_quarantined(result, out, status.stdout)
    assert frozenset(cluster.client.scheduler_info()["workers"]) == cluster.workers


def test_local_cluster_equals_serial(reference, tmp_path):
    """``--workers 2`` (a LocalCluster of two processes) gives the serial run's bytes."""
    out = tmp_path / "out"
    result = _tirepipe("run", str(reference.logs), "--out", str(out), "--workers", "2")
    assert result.returncode == 0, result.stderr
    assert "did work" in result.stdout
    _assert_same_outputs(out, reference.out)


def test_unreachable_scheduler(unreachable_attempt):
    """Nothing listening at the address: exit 2 naming it, within the connect timeout, OUT untouched."""
    attempt = unreachable_attempt
    attempt.thread.join(timeout=60)
    assert attempt.ended is not None, "the run with an unreachable scheduler did not end in 60 s"
    assert attempt.ended - attempt.started < CONNECT_TIMEOUT_S + 30  # + starting Python, busy machine
    assert attempt.process.returncode == 2, attempt.stderr
    assert UNREACHABLE in attempt.stderr
    assert not attempt.out.exists()
