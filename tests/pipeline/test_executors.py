"""The executor side of ``run_campaign``: any ``concurrent.futures`` executor runs the tasks, and a
worker whose stage code differs from the client's refuses them without recording anything."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from pipeline import manifest as mf
from pipeline import versions
from pipeline.executors import SerialExecutor, available_cores, open_executor, slots
from pipeline.run_stage import run_campaign
from pipeline.tasks import CodeMismatch, ingest_task

SMOKE_RUNS = ("braking_30mph", "sine_med_30mph", "standstill_noise", "straight_30mph_30psi")


@pytest.fixture(scope="module")
def logdir(smoke_campaign) -> Path:
    return smoke_campaign(9)


def _parquet(out: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(out)): p.read_bytes()
        for p in sorted(out.rglob("*.parquet"))
        if not any(part.startswith(".") for part in p.relative_to(out).parts)
    }


def test_serial_executor_hands_exceptions_to_the_future():
    future = SerialExecutor().submit(int, "not a number")
    with pytest.raises(ValueError):
        future.result()
    assert SerialExecutor().submit(sum, [1, 2, 3]).result() == 6
    assert available_cores() >= 1


def test_bad_worker_count_is_a_usage_error():
    from pipeline.errors import UsageError

    with pytest.raises(UsageError, match="at least 1"), open_executor(0):
        pass


def test_worker_with_other_code_refuses_and_nothing_is_recorded(logdir, tmp_path, monkeypatch):
    run_dir = logdir / "braking_30mph"
    with pytest.raises(CodeMismatch, match="install the same tirepipe"):
        ingest_task(run_dir, tmp_path / "direct", None, expected_version="0" * 64)
    assert not (tmp_path / "direct").exists()

    out = tmp_path / "out"
    real = versions.stage_code_versions()
    monkeypatch.setattr(versions, "loaded_code_versions", lambda: {**real, "ingest": "f" * 64})
    with ThreadPoolExecutor(max_workers=1) as executor:  # not serial: the client checks the workers' code
        summary = run_campaign(logdir, out, executor=executor)
    failed = {(s.run, s.stage) for s in summary.failed}
    assert failed == {(run, "ingest") for run in SMOKE_RUNS}
    assert all("CodeMismatch" in s.error and "retried by the next run" in s.error for s in summary.failed)
    assert not (out / "ingested").exists() or not list((out / "ingested").glob("run=*"))
    with mf.open_manifest(out) as manifest:
        assert manifest.status() == []  # a refused task is not a failed run: nothing quarantined

    monkeypatch.setattr(versions, "loaded_code_versions", lambda: real)
    with ThreadPoolExecutor(max_workers=1) as executor:
        again = run_campaign(logdir, out, executor=executor)
    assert not again.failed and all(s.action == "ran" for s in again.stages)

    serial = tmp_path / "serial"
    assert not run_campaign(logdir, serial, executor=SerialExecutor()).failed
    assert _parquet(out) == _parquet(serial) and _parquet(out)


def test_worker_modules_import():
    """The fork server preloads these (and skips a name that does not import, silently): each must exist."""
    import importlib

    from pipeline.executors import WORKER_MODULES

    for name in WORKER_MODULES:
        assert importlib.import_module(name).__name__ == name


def test_local_cluster_workers_start_from_the_fork_server(logdir, tmp_path):
    """With ``--workers 2`` the workers are forked from the fork server (started with
    OPENBLAS_NUM_THREADS=1, so numpy's BLAS runs one thread in each) and produce the serial run's bytes."""
    import os

    out = tmp_path / "out"
    with open_executor(2) as executor:
        executor.wait_started()
        client = executor._client
        parents = client.run(
            os.getppid
        )  # spawned workers are this process's children; forked ones the server's
        assert len(parents) == 2 and os.getpid() not in parents.values() and len(set(parents.values())) == 1
        blas = client.run(lambda: os.environ.get("OPENBLAS_NUM_THREADS"))
        assert set(blas.values()) == {"1"}
        summary = run_campaign(logdir, out, executor=executor)
    assert not summary.failed
    serial = tmp_path / "serial"
    assert not run_campaign(logdir, serial, executor=SerialExecutor()).failed
    assert _parquet(out) == _parquet(serial)


def test_a_cluster_that_cannot_start_leaves_the_tasks_in_this_process():
    """While (and if) the LocalCluster does not come up, tasks run in a thread of this process."""
    import os

    from pipeline.executors import StartingCluster

    executor = StartingCluster(2, {"distributed.worker.multiprocessing-method": "no-such-method"})
    try:
        assert executor.submit(os.getpid).result(timeout=60) == os.getpid()
        with pytest.raises(Exception, match="failed to start"):  # the nanny cannot spawn its worker
            executor.wait_started()
        assert slots(executor) == 1
        assert executor.submit(sum, [1, 2]).result(timeout=60) == 3
    finally:
        executor.shutdown()
