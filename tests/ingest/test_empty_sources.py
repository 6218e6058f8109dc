"""A file that yields no row: failed (named, exit 1, nothing kept) when its reader recorded a loss,
ingested with 0 rows and a notice when the file holds no data (real MCAP and ROS 1 files without
messages)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

from ingest.errors import IngestError
from ingest.model import Notice
from ingest.reader_process import refuse_empty
from ingest.run import ingest_run_files
from pipeline.cli import main

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real"
DIGITAL_INPUT = REAL / "tdms" / "npTDMS" / "Digital_Input.tdms"
NO_MESSAGES = (
    REAL / "mcap" / "conformance" / "NoData" / "NoData.mcap",
    REAL / "ros1bag" / "rosbag.js" / "no-messages.bag",
)
needs_real = pytest.mark.skipif(not DIGITAL_INPUT.is_file(), reason=f"real data folder {REAL} is absent")


def daq_tdms(path: Path, rows: int = 200) -> Path:
    """One segment, three waveform channels of ``rows`` float64 samples."""
    props = {"wf_increment": 0.001, "unit_string": "V"}
    channels = [ChannelObject("DAQ", f"c{i}", np.arange(rows, dtype=np.float64) + i, props) for i in range(3)]
    with TdmsWriter(path) as writer:
        writer.write_segment([RootObject(), GroupObject("DAQ"), *channels])
    return path


def run_folder(tmp_path: Path) -> tuple[Path, Path]:
    """LOGDIR/r1 with an intact TDMS file and a copy cut inside the first channel's first value."""
    run = tmp_path / "logs" / "r1"
    run.mkdir(parents=True)
    intact = daq_tdms(run / "good.tdms")
    data = intact.read_bytes()
    cut = run / "cut.tdms"
    cut.write_bytes(data[: len(data) - 3 * 200 * 8 + 5])
    return run, cut


def test_cut_file_with_no_whole_value_fails_and_leaves_nothing(tmp_path: Path) -> None:
    run, cut = run_folder(tmp_path)
    staging = tmp_path / "staging"
    staging.mkdir()
    result = ingest_run_files(run, "r1", staging)
    status = {s.relative_name: s for s in result.sources}
    assert status["good.tdms"].status == "ingested" and dict(status["good.tdms"].rows) == {"DAQ": 200}
    failed = status["cut.tdms"]
    assert failed.status == "failed" and failed.reader == "tdms"
    assert failed.error.startswith(
        f"{cut} (tdms reader): no rows could be read: segment 1 of 1 incomplete (5 of"
    )
    assert "0 of 200 rows of DAQ/c0, DAQ/c1, DAQ/c2" in failed.error
    assert [p.name for p in staging.rglob("*") if p.is_file()] == ["good.tdms.parquet"]


def test_ingest_command_exits_1_naming_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run, cut = run_folder(tmp_path)
    out = tmp_path / "out"
    assert main(["ingest", str(run.parent), "--out", str(out)]) == 1
    captured = capsys.readouterr()
    assert f"{cut} (tdms reader): no rows could be read" in captured.err
    files = sorted(p.name for p in (out / "ingested" / "run=r1").rglob("*.parquet"))
    assert files == ["good.tdms.parquet"]


@needs_real
def test_a_loss_the_reader_noted_makes_an_empty_file_fail(tmp_path: Path) -> None:
    """Digital_Input.tdms with the tag of its first data segment damaged: only the three
    metadata segments before it are readable, so nothing but the reader's notice remains."""
    data = bytearray(DIGITAL_INPUT.read_bytes())
    assert data[1045:1049] == b"TDSm"
    data[1045] = ord("X")
    run = tmp_path / "r"
    run.mkdir()
    (run / "di.tdms").write_bytes(bytes(data))
    (run / "ok.tdms").write_bytes(DIGITAL_INPUT.read_bytes())
    result = ingest_run_files(run, "r", tmp_path)
    status = {s.relative_name: s for s in result.sources}
    assert status["ok.tdms"].status == "ingested"
    assert status["di.tdms"].status == "failed"
    assert status["di.tdms"].error == (
        f"{run / 'di.tdms'} (tdms reader): no rows could be read: segment lead-in at byte 1045 has a bad "
        "tag: kept the 3 segments before it, lost the last 22774 bytes of the file (counted from the "
        "segments after it)"
    )
    assert not [n for n in result.notices if n.path.name == "di.tdms"]


@needs_real
def test_real_files_without_messages_are_ingested_with_0_rows(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    (logs / "empty").mkdir(parents=True)
    for path in NO_MESSAGES:
        shutil.copy(path, logs / "empty" / path.name)
    result = ingest_run_files(logs / "empty", "empty", tmp_path)
    assert [(s.relative_name, s.status, s.rows) for s in result.sources] == [
        ("NoData.mcap", "ingested", ()),
        ("no-messages.bag", "ingested", ()),
    ]
    assert [(n.path.name, n.message) for n in result.notices] == [
        ("NoData.mcap", "the file holds no data: ingested with 0 rows"),
        ("no-messages.bag", "the file holds no data: ingested with 0 rows"),
    ]
    assert main(["ingest", str(logs), "--out", str(tmp_path / "out")]) == 0


def test_refuse_empty_looks_only_at_the_file_s_own_notices(tmp_path: Path) -> None:
    log, dbc = tmp_path / "bus.blf", tmp_path / "car.dbc"
    earlier = Notice(tmp_path / "earlier.tdms", "tdms", "old")
    notices = [earlier, Notice(dbc, "dbc", "message X has no signals")]
    refuse_empty(log, "blf", {}, notices, 1)
    assert notices[-1] == Notice(log, "blf", "the file holds no data: ingested with 0 rows")

    lost = [earlier, Notice(log, "blf", "2 frames cut short")]
    refuse_empty(log, "blf", {"can_raw": 3}, lost, 1)
    assert len(lost) == 2
    lost += [Notice(dbc, "dbc", "message X has no signals"), Notice(log, "blf", "file ends inside an object")]
    with pytest.raises(IngestError) as info:
        refuse_empty(log, "blf", {"can_raw": 0}, lost, 1)
    assert str(info.value) == (
        f"{log} (blf reader): no rows could be read: 2 frames cut short; file ends inside an object"
    )
    assert lost == [earlier, Notice(dbc, "dbc", "message X has no signals")]
