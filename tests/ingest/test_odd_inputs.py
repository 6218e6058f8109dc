"""Clear messages for odd inputs: an empty run folder, a readme, an empty or random ``daq.csv``, an
empty ``can.asc``, CSV rows that are not UTF-8."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import pytest
from real_files import REAL

from ingest.registry import reader_for
from ingest.run import NO_LOG_FILES, ingest_run_files
from pipeline.cli import main

CSV = "time_s,a,b\n" + "".join(f"{k / 1000:.3f},{k},{2 * k}\n" for k in range(20))


def _ingest(folder: Path, tmp_path: Path):
    return ingest_run_files(folder, folder.name, tmp_path / "staging")


def _run_folder(tmp_path: Path, files: dict[str, bytes]) -> Path:
    folder = tmp_path / "logs" / "r1"
    folder.mkdir(parents=True)
    for name, data in files.items():
        (folder / name).write_bytes(data)
    return folder


def test_empty_run_folder_says_no_log_files(tmp_path, capsys):
    folder = _run_folder(tmp_path, {})
    result = _ingest(folder, tmp_path)
    assert [n.message for n in result.notices] == [NO_LOG_FILES]
    assert main(["ingest", str(folder.parent), "--out", str(tmp_path / "out")]) == 0
    assert "no log files" in capsys.readouterr().out


def test_readme_is_skipped_not_read_as_csv(tmp_path):
    folder = _run_folder(
        tmp_path, {"readme.txt": b"Test day 3, driver B.\nTyres: new set\n", "daq.csv": CSV.encode()}
    )
    assert reader_for(folder / "readme.txt") is None
    result = _ingest(folder, tmp_path)
    status = {s.relative_name: s.status for s in result.sources}
    assert status == {"daq.csv": "ingested", "readme.txt": "skipped"}


def test_numeric_txt_table_is_still_read(tmp_path):
    folder = _run_folder(tmp_path, {"daq.txt": CSV.encode()})
    assert reader_for(folder / "daq.txt").name == "csv"


@pytest.mark.parametrize("data", [b"", bytes(range(256)) * 4], ids=["empty", "random"])
def test_empty_or_random_daq_csv_is_not_a_can_csv(tmp_path, data):
    folder = _run_folder(tmp_path, {"daq.csv": data})
    result = _ingest(folder, tmp_path)
    (source,) = result.sources
    assert source.status == "failed"
    assert source.reader == "csv"
    assert "can_csv" not in source.error


def test_real_can_csv_still_goes_to_the_can_csv_reader():
    real = sorted((REAL / "csv").rglob("*.csv"))
    names = {reader_for(p).name for p in real}
    assert "can_csv" in names


@pytest.mark.parametrize(
    "data, reason",
    [
        (b"", "the file is empty (0 bytes)"),
        (b"date Mon Jan 1 00:00:00 2024\nbase hex  timestamps absolute\n", "a header only"),
    ],
    ids=["zero_bytes", "header_only"],
)
@pytest.mark.parametrize("command", ["ingest", "run"])
def test_empty_asc_is_a_failed_file_exit_1(tmp_path, capsys, data, reason, command):
    folder = _run_folder(tmp_path, {"can.asc": data})
    assert main([command, str(folder.parent), "--out", str(tmp_path / "out")]) == 1
    captured = capsys.readouterr()
    assert reason in captured.out + captured.err
    assert "(asc reader)" in captured.out + captured.err


def test_real_asc_still_ingests(tmp_path):
    source = sorted((REAL / "asc").rglob("*.asc"))[0]
    folder = tmp_path / "logs" / "r1"
    folder.mkdir(parents=True)
    shutil.copy2(source, folder / source.name)
    (result,) = _ingest(folder, tmp_path).sources
    assert result.status == "ingested", result.error
    assert dict(result.rows)["can_raw"] > 0


def test_row_that_is_not_utf8_is_one_skipped_row_with_a_note(tmp_path):
    lines = CSV.encode().splitlines(keepends=True)
    lines[5] = b"0.004,\xff\xfe,8\n"  # line 6 of the file
    folder = _run_folder(tmp_path, {"daq.csv": b"".join(lines)})
    result = _ingest(folder, tmp_path)
    (source,) = result.sources
    assert source.status == "ingested", source.error
    assert dict(source.rows)["daq"] == 19
    (note,) = [n.message for n in result.notices]
    assert note.startswith("skipped 1 rows that are not UTF-8 text")
    assert "line 6" in note


def test_utf8_text_is_the_fast_path(tmp_path):
    folder = _run_folder(tmp_path, {"daq.csv": ("time_s,temp_°C\n" + "0.0,1\n0.1,2\n").encode()})
    result = _ingest(folder, tmp_path)
    assert result.sources[0].status == "ingested", result.sources[0].error
    assert not result.notices


@pytest.mark.parametrize("family", sorted(p.name for p in REAL.iterdir() if p.is_dir()))
def test_real_files_ingest_without_runtime_warnings(tmp_path, family):
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # numpy / scipy RuntimeWarnings fail the test
        result = ingest_run_files(REAL / family, family, tmp_path / "staging")
    assert any(s.status == "ingested" for s in result.sources) or family == "dbc"
