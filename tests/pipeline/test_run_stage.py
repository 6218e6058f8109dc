"""Incremental ``run_campaign``: no-change reruns, changed inputs, reproducible bytes, quarantine."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import pytest

from pipeline import manifest as mf
from pipeline import versions as code_versions
from pipeline.run_stage import run_campaign
from pipeline.status import states_by_stage, status

CHANGED_RUN = "braking_30mph"  # its daq.csv gets one value edited
BROKEN_RUN = "sine_med_30mph"
RUNS = ("braking_30mph", "sine_med_30mph", "standstill_noise", "straight_30mph_30psi")


pytestmark = pytest.mark.usefixtures("pinned_code_versions")


@pytest.fixture(scope="module")
def logdir(smoke_campaign) -> Path:
    return smoke_campaign(5)


def _parquet_bytes(out: Path) -> dict[str, bytes]:
    files = sorted([*(out / "ingested").rglob("*.parquet"), *(out / "features").rglob("*.parquet")])
    return {str(p.relative_to(out)): p.read_bytes() for p in files if not p.name.startswith(".")}


def _edit_csv(path: Path) -> None:
    text = path.read_text()
    line_end = text.index("\n", text.index("\n") + 1)  # end of the first data row
    row = text[:line_end]
    last = row[-1]
    path.write_text(row[:-1] + ("1" if last != "1" else "2") + text[line_end:])


def test_incremental_and_reproducible(logdir, tmp_path):
    logs = tmp_path / "logs"
    shutil.copytree(logdir, logs)
    out = tmp_path / "out"
    first = run_campaign(logs, out)
    assert not first.failed, first.failed
    assert all(s.action == "ran" for s in first.stages)
    runs = sorted({s.run for s in first.stages} - {mf.CAMPAIGN})
    assert CHANGED_RUN in runs and len(runs) == 4
    assert (out / mf.MANIFEST_FILE).is_file()

    second = run_campaign(logs, out)
    assert not second.did_work
    assert all(s.action == "skipped" and s.reason == "up to date" for s in second.stages)
    assert second.seconds < 1.0 * len(runs)
    assert all(state == "up to date" for state in states_by_stage(status(out)).values())

    # touching a file without changing its content: rehashed, still nothing to do
    daq = logs / CHANGED_RUN / "daq.csv"
    daq.write_bytes(daq.read_bytes())
    assert not run_campaign(logs, out).did_work
    with mf.open_manifest(out) as manifest:  # the new mtime is kept: the next check hashes nothing
        assert manifest.row(CHANGED_RUN, "ingest").inputs["daq.csv"].mtime_ns == daq.stat().st_mtime_ns

    _edit_csv(daq)
    assert states_by_stage(status(out))[(CHANGED_RUN, "ingest")] == "stale (input changed: daq.csv)"
    third = run_campaign(logs, out)
    assert not third.failed
    for result in third.stages:
        if result.run in (CHANGED_RUN, mf.CAMPAIGN):
            assert result.action == "ran", result
        else:
            assert (result.action, result.reason) == ("skipped", "up to date"), result
    assert third.get(CHANGED_RUN, "ingest").reason == "input changed: daq.csv"
    assert not run_campaign(logs, out).did_work

    fresh = tmp_path / "fresh"
    assert not run_campaign(logs, fresh).failed
    incremental, clean = _parquet_bytes(out), _parquet_bytes(fresh)
    assert incremental.keys() == clean.keys() and incremental
    assert [k for k in clean if incremental[k] != clean[k]] == []

    # wall-clock times live in the manifest only
    with mf.open_manifest(out) as manifest:
        row = manifest.row(CHANGED_RUN, "ingest")
        assert row.status == "ok" and row.duration_s > 0 and row.ended_at >= row.started_at
        assert "daq.csv" in row.inputs and all(len(s.sha256) == 64 for s in row.outputs.values())


def test_failed_run_is_quarantined(logdir, tmp_path):
    logs = tmp_path / "logs"
    shutil.copytree(logdir, logs)
    broken = sorted(p for p in (logs / BROKEN_RUN).iterdir() if p.suffix in (".tdms", ".csv", ".bag"))[0]
    broken.write_bytes(b"this is not a log file" * 100)
    out = tmp_path / "out"
    summary = run_campaign(logs, out)
    assert [(s.run, s.stage) for s in summary.failed] == [(BROKEN_RUN, "ingest")]
    assert broken.name in summary.failed[0].error
    assert summary.get(BROKEN_RUN, "features").reason == "quarantined (ingest failed)"
    assert summary.get(BROKEN_RUN, "report").reason == "quarantined (ingest failed)"
    for result in summary.stages:
        if result.run != BROKEN_RUN:
            assert result.action == "ran", result
    states = states_by_stage(status(out))
    assert states[(BROKEN_RUN, "ingest")].startswith("failed (")
    assert all(v == "up to date" for (run, stage), v in states.items() if run != BROKEN_RUN)

    started = time.perf_counter()
    again = run_campaign(logs, out)  # unchanged: stays quarantined, no work
    assert time.perf_counter() - started < 4.0
    assert not again.did_work
    assert again.get(BROKEN_RUN, "ingest").reason.startswith("quarantined")

    shutil.copyfile(logdir / BROKEN_RUN / broken.name, broken)  # repaired
    repaired = run_campaign(logs, out)
    assert not repaired.failed
    assert repaired.get(BROKEN_RUN, "ingest").reason == f"input changed: {broken.name}"
    assert all(v == "up to date" for v in states_by_stage(status(out)).values())


def test_config_and_code_changes(logdir, tmp_path, monkeypatch, pinned_code_versions):
    versions = pinned_code_versions
    logs = tmp_path / "logs"
    shutil.copytree(logdir, logs)
    out = tmp_path / "out"
    assert not run_campaign(logs, out).failed

    monkeypatch.setattr(code_versions, "stage_code_versions", lambda: {**versions, "features": "new"})
    assert states_by_stage(status(out))[(CHANGED_RUN, "features")] == "stale (code changed)"
    summary = run_campaign(logs, out)
    assert {s.stage for s in summary.stages if s.action == "ran"} <= {"features", "report"}
    assert all(s.reason == "code changed" for s in summary.stages if s.stage == "features")

    toml = logs / "campaign.toml"
    toml.write_text(toml.read_text() + "\n# a comment\n")
    summary = run_campaign(logs, out)
    assert all(s.reason == "config changed" for s in summary.stages if s.stage == "ingest")
    assert all(s.action == "skipped" for s in summary.stages if s.stage == "features")  # same bytes

    shutil.rmtree(out / "reports")
    summary = run_campaign(logs, out)
    assert summary.get(mf.CAMPAIGN, "report").reason.startswith("output missing")
    assert {s.stage for s in summary.stages if s.action == "ran"} == {"report"}
    assert len([s for s in summary.stages if s.action == "ran"]) == len(RUNS) + 1  # every page, the index
