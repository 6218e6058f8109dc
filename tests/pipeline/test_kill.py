"""A ``tirepipe run`` killed with SIGKILL at any moment leaves the previous good outputs or none, and
the next ``tirepipe run`` completes to the same bytes as an uninterrupted run.

The kill points are found by watching OUT from the test (the pipeline has no hooks for it): the child
(``--workers 1``, one process) is killed the first moment a path that exists only at that step of a
run is seen. A child that ends before its kill point is seen fails the test.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from pipeline.cli import main
from reports import recording as rec

ROOT = Path(__file__).resolve().parents[2]
SEED = 7
POLL_S = 0.002
TIMEOUT_S = 180.0
ENV = {**os.environ, "MPLBACKEND": "Agg", "RERUN_TELEMETRY_ENABLED": "false"}
TOP_LEVEL = {"campaign.toml", "features", "ingested", "recordings", "reports", "sources.json"}
LOCK = ".tirepipe.lock"
RUNS = 4  # the smoke campaign


@dataclass(frozen=True)
class Reference:
    logs: Path  # the generated smoke campaign (never modified)
    out: Path  # OUT of one uninterrupted `tirepipe run --workers 1`


def _tirepipe(*args: str) -> list[str]:
    return [sys.executable, "-m", "pipeline", *args]


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        _tirepipe(*args), cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=TIMEOUT_S, check=False
    )


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Reference:
    """The smoke campaign and its OUT from one run that was not interrupted."""
    root = tmp_path_factory.mktemp("kill")
    logs, out = root / "logs", root / "ref"
    assert main(["generate", "--campaign", "smoke", "--seed", str(SEED), str(logs)]) == 0
    result = _run("run", str(logs), "--out", str(out), "--workers", "1")
    assert result.returncode == 0, result.stderr
    assert len(list((out / "ingested").glob("run=*"))) == RUNS
    assert len(list((out / "recordings").glob("*.rrd"))) == RUNS
    return Reference(logs, out)


def _hidden(path: Path, root: Path) -> bool:
    return any(part.startswith(".") for part in path.relative_to(root).parts)


def _units(out: Path) -> dict[str, Path]:
    """The folders that are each published by one rename: ingested/run=*, features/<table>/run=*."""
    folders = [*out.glob("ingested/run=*"), *out.glob("features/*/run=*")]
    return {p.relative_to(out).as_posix(): p for p in folders if p.is_dir() and not _hidden(p, out)}


def _report_files(out: Path) -> dict[str, bytes]:
    """The report's files (each published by one rename), hidden temporary files left out."""
    root = out / "reports"
    if not root.is_dir():
        return {}
    return {name: data for name, data in _tree(root).items() if not _hidden(root / name, root)}


def _tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (hidden ones included) -> its bytes."""
    files = sorted(p for p in folder.rglob("*") if p.is_file())
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in files}


def _assert_same(files: dict[str, bytes], expected: dict[str, bytes], what: str) -> None:
    assert sorted(files) == sorted(expected), what
    assert [name for name in expected if files[name] != expected[name]] == [], what


def _comparable(out: Path) -> dict[str, bytes]:
    """The byte-deterministic outputs: every non-hidden file but the manifest, sources.json and the
    recordings."""
    files = {}
    for path in sorted(out.rglob("*")):
        name = path.relative_to(out).as_posix()
        if not path.is_file() or _hidden(path, out) or path.suffix == ".rrd":
            continue
        if name.startswith("manifest.sqlite") or name == "sources.json":
            continue
        files[name] = path.read_bytes()
    return files


def _recordings(out: Path) -> list[Path]:
    return sorted(p for p in (out / "recordings").glob("*.rrd") if not p.name.startswith("."))


def _verify_recordings(paths: list[Path]) -> None:
    """Each recording is complete: ``rerun rrd verify`` reads it to its footer."""
    if not paths:
        return
    exe = rec.view_command(Path("x"))[0]
    result = subprocess.run(
        [exe, "rrd", "verify", *map(str, paths)],
        capture_output=True,
        text=True,
        env=rec.rerun_env(ENV),
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr


def _kill_at(args: tuple[str, ...], out: Path, pattern: str, log: Path) -> None:
    """Run ``tirepipe *args`` and SIGKILL it the first moment ``out.glob(pattern)`` finds a path."""
    with log.open("wb") as sink:
        child = subprocess.Popen(_tirepipe(*args), cwd=ROOT, env=ENV, stdout=sink, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + TIMEOUT_S
        while next(out.glob(pattern), None) is None:
            if child.poll() is not None:
                pytest.fail(
                    f"tirepipe {' '.join(args)} ended (exit {child.returncode}) before {pattern} was seen:\n"
                    + log.read_text()
                )
            if time.monotonic() > deadline:
                pytest.fail(f"{pattern} not seen within {TIMEOUT_S} s")
            time.sleep(POLL_S)
        os.kill(child.pid, signal.SIGKILL)
    finally:
        if child.poll() is None:
            child.kill()
        child.wait(timeout=60)
    assert child.returncode == -signal.SIGKILL, f"not killed at {pattern}:\n{log.read_text()}"


def _check_previous_or_none(out: Path, ref: Reference) -> None:
    """What a killed run left: each output complete (the same bytes as the reference) or absent."""
    assert {p.name for p in out.iterdir() if not p.name.startswith(".")} - TOP_LEVEL <= {
        "manifest.sqlite",
        "manifest.sqlite-wal",
        "manifest.sqlite-shm",
    }
    expected = _units(ref.out)
    for name, folder in _units(out).items():
        assert name in expected, name
        _assert_same(_tree(folder), _tree(expected[name]), name)
    for path in out.rglob("*.parquet"):
        if not _hidden(path, out):
            pq.read_table(path)  # raises on a truncated or half-written file
    reports, expected_reports = _report_files(out), _report_files(ref.out)
    assert set(reports) <= set(expected_reports)
    assert [name for name, data in reports.items() if data != expected_reports[name]] == []
    recordings = _recordings(out)
    assert {p.name for p in recordings} <= {p.name for p in _recordings(ref.out)}
    _verify_recordings(recordings)
    if (out / "campaign.toml").exists():
        assert (out / "campaign.toml").read_bytes() == (ref.out / "campaign.toml").read_bytes()
    if (out / "sources.json").exists():
        assert json.loads((out / "sources.json").read_text())["logdir"] == str(ref.logs.resolve())


def _check_complete(out: Path, ref: Reference, capsys) -> None:
    """After the rerun: the reference's bytes, every recording, no leftovers, nothing stale."""
    _assert_same(_comparable(out), _comparable(ref.out), "outputs")
    recordings = _recordings(out)
    assert [p.name for p in recordings] == [p.name for p in _recordings(ref.out)]
    assert all(p.stat().st_size > 0 for p in recordings)
    _verify_recordings(recordings)
    leftovers = [
        p for p in out.rglob("*") if (p.name.startswith(".") or p.name.endswith(".tmp")) and p.name != LOCK
    ]
    assert leftovers == []
    capsys.readouterr()
    assert main(["status", str(out)]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.strip()]
    assert len(lines) == 3 * RUNS + 1 and all(line.endswith("up to date") for line in lines), lines
    assert main(["run", str(ref.logs), "--out", str(out), "--workers", "1"]) == 0
    assert "nothing to do" in capsys.readouterr().out


@pytest.mark.parametrize(
    "pattern",
    [
        pytest.param("ingested/.staging-*", id="ingest-staging"),
        pytest.param("ingested/run=*", id="first-run-ingested"),
        pytest.param("features/*/run=*", id="first-features-table"),
        pytest.param("recordings/.*.tmp*", id="recording-half-written"),
        pytest.param("reports/runs/*.html", id="first-run-page"),
        pytest.param("reports/index.html", id="index-written"),  # the campaign report's last file
    ],
)
def test_kill_fresh_run_then_rerun(reference, tmp_path, capsys, pattern):
    """Killed on its way from an empty OUT; the rerun reaches the uninterrupted run's bytes."""
    out = tmp_path / "out"
    args = ("run", str(reference.logs), "--out", str(out), "--workers", "1")
    _kill_at(args, out, pattern, tmp_path / "killed.log")
    _check_previous_or_none(out, reference)
    rerun = _run(*args)
    assert rerun.returncode == 0, rerun.stderr
    _check_complete(out, reference, capsys)


@pytest.mark.parametrize(
    ("options", "pattern"),
    [
        # braking_30mph is re-published (new mtimes, same bytes) before the manifest records it
        pytest.param(("--all",), "ingested/.staging-run=sine_med_30mph-*", id="reingest"),
        pytest.param(("--stage", "report", "--all"), "recordings/.*.tmp*", id="report-rebuild"),
    ],
)
def test_kill_over_previous_outputs(reference, tmp_path, capsys, options, pattern):
    """Killed while redoing a complete OUT (``tirepipe reprocess --all``): the previous outputs stay,
    each intact (or, mid-swap, set aside whole), and the next run brings OUT back up to date."""
    out = tmp_path / "out"
    shutil.copytree(reference.out, out)
    assert main(["status", str(out)]) == 0  # the copy is up to date: its mtimes came along
    lines = [line for line in capsys.readouterr().out.splitlines() if line.strip()]
    assert len(lines) == 3 * RUNS + 1 and all(line.endswith("up to date") for line in lines), lines
    args = ("reprocess", str(out), *options, "--workers", "1")
    _kill_at(args, out, pattern, tmp_path / "killed.log")
    _check_previous_or_none(out, reference)
    for name in _units(reference.out):
        folder = out / name
        assert folder.is_dir() or list(folder.parent.glob(f".old-{folder.name}-*")), name
    assert [p.name for p in _recordings(out)] == [p.name for p in _recordings(reference.out)]
    rerun = _run("run", str(reference.logs), "--out", str(out), "--workers", "1")
    assert rerun.returncode == 0, rerun.stderr
    _check_complete(out, reference, capsys)
