"""Reproducible recordings: the recording id comes from the run's inputs, and rewriting a run from
the same inputs gives the same data (read back with rerun's own reader)."""

from __future__ import annotations

import shutil
import uuid
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest
from real_files import REAL, copy_real_files

from pipeline.ingest_stage import ingest_campaign
from pipeline.report_stage import write_run_report
from reports import recording as rec  # sets the telemetry switches before rerun is imported

# rerun 0.41 generates these in its Rust SDK (time-based TUIDs and a random blueprint store id)
UNSTABLE_COLUMNS = {"rerun.controls.RowId", "log_time"}
UNSTABLE_METADATA = {b"rerun:id"}


def _store(path: Path) -> dict[str, object]:
    """The recording id and, per store kind, the chunks of the file as (entity, stable columns,
    stable metadata), in file order."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    (recording,) = reader.recordings()
    out: dict[str, object] = {"id": recording.recording_id}
    for kind, entries in (("recording", reader.recordings()), ("blueprint", reader.blueprints())):
        chunks = []
        for chunk in reader.stream(store=entries[0]):
            batch = chunk.to_record_batch()
            stable = [n for n in batch.schema.names if n not in UNSTABLE_COLUMNS]
            meta = {k: v for k, v in (batch.schema.metadata or {}).items() if k not in UNSTABLE_METADATA}
            chunks.append((chunk.entity_path, batch.select(stable), meta))
        out[kind] = chunks
    return out


def _assert_same_data(a: dict[str, object], b: dict[str, object]) -> None:
    for kind in ("recording", "blueprint"):
        assert [c[0] for c in a[kind]] == [c[0] for c in b[kind]], kind
        for (entity, left, left_meta), (_, right, right_meta) in zip(a[kind], b[kind], strict=True):
            assert left.schema == right.schema, entity
            assert left.equals(right), entity
            assert left_meta == right_meta, entity


@pytest.fixture(scope="module")
def ingested(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("recording_id")
    logdir, out = root / "logs", root / "out"
    copy_real_files(logdir, {"tdms": ["tdms/npTDMS/raw1.tdms"]})
    ingest_campaign(logdir, out)
    return logdir, out


def test_same_run_same_id_and_data_other_input_other_id(ingested):
    logdir, out = ingested
    path = out / write_run_report(out, "tdms")[1]
    first = _store(path)
    write_run_report(out, "tdms")
    second = _store(path)
    assert uuid.UUID(str(first["id"])).version == 5
    assert first["id"] == second["id"]
    _assert_same_data(first, second)
    assert any(
        c[0] == "/__properties" and "RecordingInfo:name" in c[1].schema.names for c in first["recording"]
    )

    shutil.copy2(REAL / "tdms/npTDMS/Digital_Input.tdms", logdir / "tdms" / "Digital_Input.tdms")
    ingest_campaign(logdir, out)
    write_run_report(out, "tdms")
    assert _store(path)["id"] != first["id"]


def _inputs(scale: float) -> dict[str, object]:
    fs, n, t0 = 1000.0, 3000, 1_700_000_000_000_000_000
    t = t0 + np.arange(n, dtype=np.int64) * 1_000_000
    x = scale * np.sin(np.arange(n) / 10.0)
    return {
        "wheels": {"FL": rec.WheelData(t, x, x, x, None, None, fs)},
        "vehicle": {"speed": (t[::10], x[::10])},
        "features": pd.DataFrame(),
        "modes": pd.DataFrame(),
        "truth": None,
    }


def test_default_id_follows_the_in_memory_inputs(tmp_path):
    a = rec.write_recording(tmp_path / "a.rrd", "r", **_inputs(1.0))
    b = rec.write_recording(tmp_path / "b.rrd", "r", **_inputs(1.0))
    c = rec.write_recording(tmp_path / "c.rrd", "r", **_inputs(2.0))
    ids = [_store(s.path)["id"] for s in (a, b, c)]
    assert ids[0] == ids[1] != ids[2]
    _assert_same_data(_store(a.path), _store(b.path))
    start = [c[1] for c in _store(a.path)["recording"] if "RecordingInfo:start_time" in c[1].schema.names]
    assert start and start[0].column("RecordingInfo:start_time").flatten().cast(pa.int64()).to_pylist() == [
        1_700_000_000_000_000_000
    ]  # the run's own start, not the wall clock


def test_recording_uuid_is_name_based():
    one = rec.recording_uuid("run", ["abc", "def"])
    assert one == rec.recording_uuid("run", ["abc", "def"])
    assert one != rec.recording_uuid("run", ["abc", "deg"])
    assert one != rec.recording_uuid("other", ["abc", "def"])
