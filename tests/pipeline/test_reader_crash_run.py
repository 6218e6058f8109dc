"""``tirepipe run`` over a log folder where one file crashes its reader (a real segfault in native
code): under every executor the crash is one failed file named with its reader and signal, its
run is quarantined, the other runs complete, and a rerun does not read the file again."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from real_files import REAL

from ingest.registry import READERS_ENV

REPO = Path(__file__).resolve().parents[2]
TESTS = REPO / "tests"
TDMS = REAL / "tdms" / "npTDMS"
CRASH_MESSAGE = "bad.crash (crash reader): the reader crashed: its process was killed by signal SIGSEGV"


def crash_log_folder(root: Path) -> Path:
    """Three runs of real TDMS files; ``run_b`` also holds ``bad.crash``, which segfaults its reader."""
    logs = root / "logs"
    for run, name in (("run_a", "Digital_Input.tdms"), ("run_b", "raw1.tdms"), ("run_c", "raw1.tdms")):
        (logs / run).mkdir(parents=True)
        shutil.copy2(TDMS / name, logs / run / name)
    (logs / "run_b" / "bad.crash").write_bytes(b"CRASH-SEGV")
    return logs


def crash_reader_environment() -> dict[str, str]:
    """This environment with ``tests/`` on the path and the crash reader named in TIREPIPE_READERS."""
    path = os.pathsep.join(filter(None, (str(TESTS), os.environ.get("PYTHONPATH"))))
    return dict(os.environ, PYTHONPATH=path, **{READERS_ENV: "crash_reader:READER"})


def tirepipe(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pipeline", *args],
        cwd=REPO,
        env=crash_reader_environment(),
        capture_output=True,
        text=True,
        timeout=300,
    )


def assert_crash_quarantined(result: subprocess.CompletedProcess, out: Path) -> None:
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
    status = tirepipe("status", str(out))
    assert status.returncode == 1
    line = next(line for line in status.stdout.splitlines() if "run_b" in line and "ingest" in line)
    assert "quarantined" in line and "SIGSEGV" in line


@pytest.mark.parametrize("workers", ["1", "2"])
def test_a_reader_crash_is_one_failed_file(tmp_path: Path, workers: str) -> None:
    logs, out = crash_log_folder(tmp_path), tmp_path / "out"
    first = tirepipe("run", str(logs), "--out", str(out), "--workers", workers)
    assert_crash_quarantined(first, out)
    again = tirepipe("run", str(logs), "--out", str(out), "--workers", workers)
    assert again.returncode == 1
    assert "quarantined" in again.stdout and "failed now" not in again.stdout  # not read again
