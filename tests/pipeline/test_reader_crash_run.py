"""``tirepipe run`` over a log folder where one file crashes its reader (a real segfault in native
code): under every executor the crash is one failed file named with its reader and signal, its
run is quarantined, the other runs complete, and a rerun does not read the file again."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from crash_reader import assert_crash_quarantined, crash_log_folder, crash_reader_environment
from real_files import REAL

REPO = Path(__file__).resolve().parents[2]
TDMS = REAL / "tdms" / "npTDMS"


def tirepipe(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pipeline", *args],
        cwd=REPO,
        env=crash_reader_environment(),
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.parametrize("workers", ["1", "2"])
def test_a_reader_crash_is_one_failed_file(tmp_path: Path, workers: str) -> None:
    logs, out = crash_log_folder(tmp_path, TDMS), tmp_path / "out"
    first = tirepipe("run", str(logs), "--out", str(out), "--workers", workers)
    status = tirepipe("status", str(out))
    assert status.returncode == 1
    assert_crash_quarantined(first, out, status.stdout)
    again = tirepipe("run", str(logs), "--out", str(out), "--workers", workers)
    assert again.returncode == 1
    assert "quarantined" in again.stdout and "failed now" not in again.stdout  # not read again
