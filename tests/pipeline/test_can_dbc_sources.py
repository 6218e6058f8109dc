"""Where DBCs come from (a run's own, the top of LOGDIR, ``[can] dbc``), what they decode, the ingest
fingerprint they are part of, and the ``tirepipe ingest`` summary of the decoding.

The logs are the two-bus recording of CSS Electronics' converters (candump, buses can0 / can1); the
DBCs are written with cantools.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import cantools
import pyarrow.parquet as pq
import pytest
from cantools.database.can import Database, Message, Signal

from pipeline.cli import main
from pipeline.ingest_stage import campaign_config, logdir_dbc_files, run_folders
from pipeline.run_stage import Selection, run_campaign

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real"
TWO_BUS_CANDUMP = REAL / "candump" / "css-mdf4-converters" / "multiple_CAN.log"
pytestmark = [
    pytest.mark.skipif(not TWO_BUS_CANDUMP.is_file(), reason=f"real log folder {REAL} is absent"),
    pytest.mark.usefixtures("pinned_code_versions"),
]
INGEST_ONLY = Selection(stages=("ingest",))


def _dbc(path: Path, messages: list[Message]) -> Path:
    cantools.database.dump_file(Database(messages), path, database_format="dbc")
    return path


def _std(name: str = "Std", signal: str = "A") -> Message:
    return Message(0x123, name, 8, [Signal(signal, 0, 8), Signal("B", 8, 16)])


def _ext() -> Message:
    return Message(0x12345678, "Ext", 8, [Signal("X", 0, 12)], is_extended_frame=True)


def _logdir(tmp_path: Path) -> Path:
    """Run ``a`` without a DBC, run ``b`` with its own DBC for 0x123; ``top.dbc`` beside them."""
    logdir = tmp_path / "logs"
    for run in ("a", "b"):
        (logdir / run).mkdir(parents=True)
        shutil.copy(TWO_BUS_CANDUMP, logdir / run / "two_bus.log")
    _dbc(logdir / "b" / "own.dbc", [_std("Own", "OwnA")])
    _dbc(logdir / "top.dbc", [_std(), _ext()])
    return logdir


def _stream(out: Path, run: str, stream: str):
    return pq.read_table(out / "ingested" / f"run={run}" / f"stream={stream}" / "two_bus.log.parquet")


def test_top_level_dbc_decodes_every_run_and_is_in_the_fingerprint(tmp_path: Path) -> None:
    logdir = _logdir(tmp_path)
    out = tmp_path / "out"
    assert logdir_dbc_files(logdir) == ((logdir / "top.dbc").resolve(),)
    first = run_campaign(logdir, out, selection=INGEST_ONLY)
    assert not first.failed and {s.run for s in first.stages if s.action == "ran"} == {"a", "b"}
    a_std = _stream(out, "a", "Std")
    assert a_std.num_rows == 82 and set(a_std.column("bus").to_pylist()) == {0, 1}
    assert _stream(out, "a", "Ext").num_rows == 82
    # the run's own DBC wins for 0x123; the top-level one still decodes the extended id
    assert _stream(out, "b", "Own").num_rows == 82
    assert not (out / "ingested" / "run=b" / "stream=Std").exists()
    assert _stream(out, "b", "Ext").num_rows == 82
    accounting = _stream(out, "b", "can_decoding.dbc").to_pylist()
    assert [(r["bus"], r["dbc"], r["frames_decoded"], r["messages"]) for r in accounting] == [
        (0, "own.dbc", 41, 1),
        (0, "top.dbc", 41, 1),
        (1, "own.dbc", 41, 1),
        (1, "top.dbc", 41, 1),
    ]
    assert _stream(out, "a", "can_decoding.unmatched").num_rows == 0

    assert not run_campaign(logdir, out, selection=INGEST_ONLY).did_work
    _dbc(logdir / "top.dbc", [_std(signal="Renamed"), _ext()])
    again = run_campaign(logdir, out, selection=INGEST_ONLY)
    for run in ("a", "b"):
        result = again.get(run, "ingest")
        assert result.action == "ran" and "top.dbc" in result.reason, result
    assert "Renamed" in _stream(out, "a", "Std").column_names


def test_loose_logdir_dbc_is_the_run_s_own_and_counted_once(tmp_path: Path) -> None:
    logdir = tmp_path / "loose"
    logdir.mkdir()
    shutil.copy(TWO_BUS_CANDUMP, logdir / "two_bus.log")
    _dbc(logdir / "top.dbc", [_std()])
    assert run_folders(logdir) == [logdir] and logdir_dbc_files(logdir) == ()
    assert campaign_config(logdir, None).dbc_files == ()
    out = tmp_path / "out"
    assert not run_campaign(logdir, out, selection=INGEST_ONLY).failed
    assert _stream(out, "loose", "Std").num_rows == 82


def test_ingest_summary_counts_every_dbc_and_tells_what_each_decoded(tmp_path: Path, capsys) -> None:
    logdir = _logdir(tmp_path)
    (tmp_path / "dbc").mkdir()
    _dbc(tmp_path / "dbc" / "extra.dbc", [Message(0x7FF, "Unused", 8, [Signal("U", 0, 8)])])
    (logdir / "campaign.toml").write_text('[can]\ndbc = ["../dbc/extra.dbc", "top.dbc"]\n')
    config = campaign_config(logdir, None)
    assert [p.name for p in config.dbc_files] == ["top.dbc", "extra.dbc"]  # LOGDIR's first, once
    assert main(["ingest", str(logdir), "--out", str(tmp_path / "out")]) == 0
    lines = [line.strip() for line in capsys.readouterr().out.splitlines()]
    run_a = next(i for i, line in enumerate(lines) if line.startswith("a "))
    run_b = next(i for i, line in enumerate(lines) if line.startswith("b "))
    assert lines[run_a].endswith("1 files ingested (328 rows), 0 failed, 0 skipped, 2 DBC")
    assert lines[run_b].endswith(", 3 DBC")
    assert lines[run_a + 1 : run_a + 3] == [
        "CAN top.dbc: 164 of 164 frames decoded (bus 0: 82 of 82, bus 1: 82 of 82), 2 messages",
        "CAN extra.dbc: 0 of 164 frames decoded (bus 0: 0 of 82, bus 1: 0 of 82), 0 messages",
    ]
    assert (
        lines[run_b + 1]
        == "CAN own.dbc: 82 of 164 frames decoded (bus 0: 41 of 82, bus 1: 41 of 82), 1 messages"
    )
    logdir_a = tmp_path / "only_a"
    shutil.copytree(logdir / "a", logdir_a / "a")
    assert main(["ingest", str(logdir_a), "--out", str(tmp_path / "out_a")]) == 0
    lines = [line.strip() for line in capsys.readouterr().out.splitlines()]
    run_a = next(i for i, line in enumerate(lines) if line.startswith("a "))
    assert lines[run_a].endswith(", 0 DBC")
    assert lines[run_a + 1 : run_a + 3] == [
        "CAN no DBC: 0 of 164 frames decoded (bus 0: 0 of 82, bus 1: 0 of 82), 0 messages",
        "CAN ids no DBC decodes (4 ids, 164 frames): 0x123 (bus 0) 41, 0x12345678 (bus 0) 41, "
        "0x123 (bus 1) 41, 0x12345678 (bus 1) 41",
    ]
