"""A reader that crashes its process (segfault, abort, exit) fails one file, with a message naming
the file, the reader and the signal; the other files of the run still ingest, nothing of the
crashed file is left, and the next file gets a fresh reader process."""

from __future__ import annotations

import shutil
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from real_files import REAL

from ingest.errors import ReaderPluginError
from ingest.reader_process import MEMORY_FLOOR_BYTES, ReaderProcess, ReadRequest, memory_limit_bytes
from ingest.registry import READERS_ENV, reader_named
from ingest.run import ingest_run_files

TDMS = REAL / "tdms" / "npTDMS" / "Digital_Input.tdms"


@pytest.fixture(autouse=True)
def crash_reader(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(READERS_ENV, "crash_reader:READER")


def _run_folder(tmp_path: Path, crashes: dict[str, bytes]) -> Path:
    run = tmp_path / "logs" / "run1"
    run.mkdir(parents=True)
    shutil.copy2(TDMS, run / "a_daq.tdms")
    for name, content in crashes.items():
        (run / name).write_bytes(content)
    return run


@pytest.mark.parametrize(
    ("content", "how"),
    [
        (b"CRASH-SEGV", "killed by signal SIGSEGV"),
        (b"CRASH-ABORT", "killed by signal SIGABRT"),
        (b"CRASH-EXIT", "exited with code 3"),
    ],
)
def test_a_crashing_reader_fails_its_file_only(tmp_path: Path, content: bytes, how: str) -> None:
    run = _run_folder(tmp_path, {"b_bad.crash": content, "c_good.crash": b"CRASH-none"})
    staging = tmp_path / "staging"
    staging.mkdir()
    result = ingest_run_files(run, "run1", staging)
    by_name = {s.relative_name: s for s in result.sources}
    assert by_name["a_daq.tdms"].status == "ingested"
    bad = by_name["b_bad.crash"]
    assert bad.status == "failed"
    assert str(run / "b_bad.crash") in bad.error
    assert "(crash reader)" in bad.error
    assert how in bad.error
    if "signal" in how:  # faulthandler names the Python frame that was running
        assert "crash_reader.py line" in bad.error and "in _crash" in bad.error
    assert by_name["c_good.crash"].status == "ingested"  # a fresh reader process after the crash
    written = sorted(p.relative_to(staging).as_posix() for p in staging.rglob("*") if p.is_file())
    assert "stream=crash_test/c_good.crash.parquet" in written
    assert not [w for w in written if "b_bad" in w or w.endswith(".tmp")], written
    assert pq.read_table(staging / "stream=crash_test" / "c_good.crash.parquet").num_rows == 1


def test_the_reader_process_is_reused_while_it_lives(tmp_path: Path) -> None:
    run = _run_folder(tmp_path, {"b.crash": b"CRASH-none"})
    staging = tmp_path / "staging"
    staging.mkdir()
    process = ReaderProcess()
    try:
        for name, relative in ((run / "b.crash", "b.crash"), (run / "a_daq.tdms", "a_daq.tdms")):
            reader = "crash" if name.suffix == ".crash" else "tdms"
            request = ReadRequest(
                name, relative, reader, "0" * 64, "run1", staging, (), {}, 1000, "crash_reader:READER"
            )
            result = process.read(request, None)
            assert not result.error and sum(result.rows.values()) > 0
        assert process._process.poll() is None  # one child served both files
    finally:
        process.close()
    assert process._process.returncode == 0


def test_an_unknown_plugin_reader_is_a_clear_error() -> None:
    with pytest.raises(ReaderPluginError, match="no_such_module"):
        reader_named("crash", "no_such_module:READER")
    with pytest.raises(ReaderPluginError, match=r"not an ingest\.model\.Reader"):
        reader_named("crash", "crash_reader:PREFIX")


def test_a_size_field_asking_for_gigabytes_is_a_clean_error(tmp_path: Path) -> None:
    """One flipped byte of a real CSS Electronics MF4 bus log makes asammdf ask numpy for 22 GiB
    (without a limit the machine swaps until the kernel kills the process): the reader process's
    memory limit turns it into one failed file, in seconds."""
    source = REAL / "mf4_bus" / "css-api-examples" / "17BD1DB7" / "00000006" / "00000170.MF4"
    data = bytearray(source.read_bytes())
    data[8827] = 106
    run = tmp_path / "run1"
    run.mkdir()
    (run / "bus.MF4").write_bytes(bytes(data))
    staging = tmp_path / "staging"
    staging.mkdir()
    (result,) = ingest_run_files(run, "run1", staging).sources
    assert result.status == "failed"
    assert result.error.startswith(f"{run / 'bus.MF4'} (mdf reader): ")
    assert "crashed" not in result.error
    assert memory_limit_bytes(run / "bus.MF4") == MEMORY_FLOOR_BYTES
