"""The OUT lock, ``tirepipe reprocess``, ``status`` after a corrupt input and the progress lines."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

from pipeline import manifest as mf
from pipeline.cli import main
from pipeline.errors import UsageError
from pipeline.lock import LOCK_FILE, OutLocked
from pipeline.reprocess import parse_since, runs_modified_since
from pipeline.run_stage import run_campaign

REPO = Path(__file__).resolve().parents[2]
SEED = 13
RUNS = ("braking_30mph", "sine_med_30mph", "standstill_noise", "straight_30mph_30psi")
EDITED_RUN = "braking_30mph"  # the run with a daq.csv
CORRUPT_RUN = "straight_30mph_30psi"
CORRUPT_FILE = "daq.tdms"
PROGRESS_LINE = re.compile(r"^\[(ingest|features|report) (\d+)/(\d+)\] (.+?): ")
HOLDER = """
import sys, time
from pathlib import Path
from pipeline.lock import out_lock
with out_lock(Path(sys.argv[1]), "test holder"):
    print("holding", flush=True)
    time.sleep(300)
"""


pytestmark = pytest.mark.usefixtures("pinned_code_versions")


@pytest.fixture(scope="module")
def logdir(smoke_campaign) -> Path:
    """The smoke campaign, generated once; tests that change logs work on a copy."""
    return smoke_campaign(SEED)


def _edit_csv(path: Path) -> None:
    """Change the last character of the first data row (as in test_run_stage)."""
    text = path.read_text()
    line_end = text.index("\n", text.index("\n") + 1)
    row = text[:line_end]
    last = row[-1]
    path.write_text(row[:-1] + ("1" if last != "1" else "2") + text[line_end:])


def _parquet_bytes(out: Path) -> dict[str, bytes]:
    files = sorted([*(out / "ingested").rglob("*.parquet"), *(out / "features").rglob("*.parquet")])
    return {str(p.relative_to(out)): p.read_bytes() for p in files if not p.name.startswith(".")}


def _ended(out: Path) -> dict[tuple[str, str], float]:
    """When each stage of each run last ended, from the manifest."""
    keys = [(run, stage) for run in RUNS for stage in ("ingest", "features", "report")]
    keys.append((mf.CAMPAIGN, "report"))
    with mf.open_manifest(out) as manifest:
        rows = {key: manifest.row(*key) for key in keys}
    assert all(row is not None and row.status == "ok" for row in rows.values()), rows
    return {key: row.ended_at for key, row in rows.items()}


def _redone(before: dict, after: dict) -> set[tuple[str, str]]:
    assert before.keys() == after.keys()
    assert all(after[key] >= before[key] for key in before)
    return {key for key in before if after[key] > before[key]}


def _every(*stages: str, runs=RUNS) -> set[tuple[str, str]]:
    return {(run, stage) for run in runs for stage in stages}


def _cli(capsys, *args: str) -> tuple[int, str, str]:
    capsys.readouterr()
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _states(capsys, out: Path) -> tuple[int, dict[tuple[str, str], str]]:
    code, text, _ = _cli(capsys, "status", out)
    rows = [line.split(maxsplit=2) for line in text.splitlines() if line.strip()]
    return code, {(run, stage): state for run, stage, state in rows}


def test_locked_out(logdir, tmp_path, capsys):
    """While another process holds OUT's lock, a run exits 1 at once and writes nothing; once that
    process is killed with SIGKILL the kernel has released the lock and a run succeeds."""
    out = tmp_path / "out"
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(out)], cwd=REPO, stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "holding"
        started = time.perf_counter()
        code, _, err = _cli(capsys, "run", logdir, "--out", out, "--workers", "1")
        assert time.perf_counter() - started < 5
        assert code == 1
        assert "locked" in err and f"pid {holder.pid} " in err and "test holder" in err
        assert [p.name for p in out.iterdir()] == [LOCK_FILE]
        with pytest.raises(OutLocked, match=f"pid {holder.pid} "):
            run_campaign(logdir, out)
        assert [p.name for p in out.iterdir()] == [LOCK_FILE]
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait(timeout=30)
        holder.stdout.close()
    assert holder.returncode == -signal.SIGKILL
    code, text, err = _cli(capsys, "run", logdir, "--out", out, "--workers", "1", "--until", "ingest")
    assert code == 0, err
    assert "did work" in text
    assert sorted(p.name for p in (out / "ingested").iterdir()) == [f"run={run}" for run in RUNS]


def test_reprocess(logdir, tmp_path, capsys):
    """``reprocess`` redoes what is stale, ``--stage``/``--all`` force stages, ``--since`` picks runs."""
    logs, out = tmp_path / "logs", tmp_path / "out"
    shutil.copytree(logdir, logs)
    assert not run_campaign(logs, out).failed
    first, parquet = _ended(out), _parquet_bytes(out)
    assert parquet

    code, text, err = _cli(capsys, "reprocess", out, "--workers", "1")
    assert code == 0, err
    assert "nothing to do" in text
    assert _redone(first, _ended(out)) == set()

    code, text, err = _cli(capsys, "reprocess", out, "--stage", "features", "--all", "--workers", "1")
    assert code == 0, err
    assert re.search(r"^\s+features\s+4 ran$", text, re.M), text
    assert re.search(r"^\s+ingest\s+4 not selected$", text, re.M), text
    forced = _ended(out)
    assert _redone(first, forced) == _every("features", "report") | {(mf.CAMPAIGN, "report")}
    assert _parquet_bytes(out) == parquet

    code, text, err = _cli(capsys, "reprocess", out, "--all", "--workers", "1")
    assert code == 0, err
    assert re.search(r"^\s+ingest\s+4 ran$", text, re.M), text
    everything = _ended(out)
    assert _redone(forced, everything) == _every("ingest", "features", "report") | {(mf.CAMPAIGN, "report")}
    assert _parquet_bytes(out) == parquet

    daq = logs / EDITED_RUN / "daq.csv"
    _edit_csv(daq)
    code, text, err = _cli(capsys, "reprocess", out, "--workers", "1")
    assert code == 0, err
    assert re.search(r"^\s+ingest\s+1 ran, 3 up to date$", text, re.M), text
    edited = _ended(out)
    assert _redone(everything, edited) == _every("ingest", "features", "report", runs=[EDITED_RUN]) | {
        (mf.CAMPAIGN, "report")
    }

    # --since: every log file ten days old, then one edited and a truth file (not an input) touched
    old = time.time() - 10 * 86400
    for path in logs.rglob("*"):
        os.utime(path, (old, old))
    _edit_csv(daq)
    (logs / "sine_med_30mph" / "truth" / "revolutions.parquet").touch()
    after_edit = datetime.fromtimestamp(daq.stat().st_mtime + 1).astimezone()
    assert runs_modified_since(logs, parse_since("2d")) == {EDITED_RUN}
    assert runs_modified_since(logs, parse_since("1h")) == {EDITED_RUN}
    assert runs_modified_since(logs, parse_since("11d")) == set(RUNS)
    assert runs_modified_since(logs, after_edit) == frozenset()

    since = after_edit.isoformat(timespec="seconds")
    code, text, err = _cli(capsys, "reprocess", out, "--since", since, "--workers", "1")
    assert code == 0, err
    assert f"0 runs with logs modified since {since}" in text
    assert "nothing to do" in text
    assert _redone(edited, _ended(out)) == set()
    assert _states(capsys, out)[1][(EDITED_RUN, "ingest")] == "stale (input changed: daq.csv)"

    code, text, err = _cli(capsys, "reprocess", out, "--since", "2d", "--workers", "1")
    assert code == 0, err
    assert "1 runs with logs modified since 2d" in text
    assert _redone(edited, _ended(out)) == _every("ingest", "features", "report", runs=[EDITED_RUN]) | {
        (mf.CAMPAIGN, "report")
    }
    code, states = _states(capsys, out)
    assert code == 0 and len(states) == 3 * len(RUNS) + 1 and set(states.values()) == {"up to date"}

    code, _, err = _cli(capsys, "reprocess", out, "--since", "yesterday")
    assert code == 2 and "--since 'yesterday'" in err


def test_parse_since():
    """ISO dates and date-times (local unless zoned) and ages in minutes, hours, days, weeks."""
    now = datetime(2026, 12, 10, 12, 0, tzinfo=UTC)
    assert parse_since("36h", now) == now - timedelta(hours=36)
    assert parse_since("7d", now) == now - timedelta(days=7)
    assert parse_since("2w", now) == now - timedelta(weeks=2)
    assert parse_since("90m", now) == now - timedelta(minutes=90)
    assert parse_since("2026-12-01") == datetime(2026, 12, 1).astimezone()
    assert parse_since("2026-12-01T18:00") == datetime(2026, 12, 1, 18, 0).astimezone()
    assert parse_since("2026-12-01T18:00+02:00") == datetime(2026, 12, 1, 16, 0, tzinfo=UTC)
    assert parse_since("2026-12-01").tzinfo is not None
    for bad in ("yesterday", "7", "3y", "", "2026-13-01"):
        with pytest.raises(UsageError):
            parse_since(bad, now)


def test_reprocess_needs_sources(tmp_path, capsys):
    """A folder that no ``tirepipe run`` wrote into has no sources.json: exit 2."""
    code, _, err = _cli(capsys, "reprocess", tmp_path, "--workers", "1")
    assert code == 2
    assert "sources.json" in err


@pytest.fixture(scope="module")
def corrupt(logdir, tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    """``tirepipe run`` (a real process, stderr a pipe) on the logs with one run's TDMS file garbage."""
    root = tmp_path_factory.mktemp("corrupt")
    logs, out = root / "logs", root / "out"
    shutil.copytree(logdir, logs)
    (logs / CORRUPT_RUN / CORRUPT_FILE).write_bytes(b"this is not a log file" * 100)
    result = subprocess.run(
        [sys.executable, "-m", "pipeline", "run", str(logs), "--out", str(out), "--workers", "1"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=180,
    )
    return out, result


def test_status_after_corrupt_input(corrupt, capsys):
    """The corrupt run fails and is quarantined, its features wait for it, the others are done."""
    out, result = corrupt
    assert result.returncode == 1, result.stderr
    assert f"tirepipe: error: {CORRUPT_RUN} ingest:" in result.stderr and CORRUPT_FILE in result.stderr
    code, states = _states(capsys, out)
    assert code == 1
    ingest = states[(CORRUPT_RUN, "ingest")]
    assert ingest.startswith("failed (") and "quarantined" in ingest and CORRUPT_FILE in ingest
    assert states[(CORRUPT_RUN, "features")] == "quarantined (ingest failed)"
    assert states[(CORRUPT_RUN, "report")] == "quarantined (ingest failed)"
    others = {key: state for key, state in states.items() if key[0] != CORRUPT_RUN}
    assert len(others) == 3 * (len(RUNS) - 1) + 1 and set(others.values()) == {"up to date"}


def test_progress_lines(corrupt):
    """With stderr not a terminal, every finished item prints ``[stage i/n] item: what``."""
    _, result = corrupt
    finished = [line for line in result.stderr.splitlines() if not line.endswith("%")]  # not "file NN%"
    lines = [m for m in map(PROGRESS_LINE.match, finished) if m]
    for stage in ("ingest", "features"):
        found = [m for m in lines if m.group(1) == stage]
        assert sorted(m.group(4) for m in found) == list(RUNS)
        assert [(int(m.group(2)), int(m.group(3))) for m in found] == [(i, len(RUNS)) for i in (1, 2, 3, 4)]
    report = [m for m in lines if m.group(1) == "report"]
    assert sorted(m.group(4) for m in report) == sorted([*RUNS, mf.CAMPAIGN])  # each run's page, the campaign
    assert [(int(m.group(2)), int(m.group(3))) for m in report] == [(i, len(RUNS) + 1) for i in range(1, 6)]
