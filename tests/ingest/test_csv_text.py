"""The CSV / LabVIEW text reader: generated campaign, written files of each dialect, damage, CAN CSVs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest

from ingest.errors import IngestError, UnsupportedFile
from ingest.model import SOURCE_CHANNEL_KEY, TIME_REFERENCE_KEY, UNIT_KEY, ReadContext
from ingest.readers.csv_text import READER, looks_like_can_frames, split_unit

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real" / "csv"
CAN_CSVS = sorted(REAL.rglob("*.csv")) if REAL.is_dir() else []


def read_all(path: Path, **ctx_args: object) -> tuple[pa.Table, ReadContext]:
    """The file's single stream, concatenated (checking one schema and the stream name)."""
    ctx = ReadContext(**ctx_args)
    tables = []
    for chunk in READER.read(path, ctx):
        assert chunk.stream == path.stem
        assert chunk.table.schema.names[0] == "time_ns"
        tables.append(chunk.table)
    assert tables and all(t.schema.equals(tables[0].schema, check_metadata=True) for t in tables)
    return pa.concat_tables(tables), ctx


@pytest.fixture(scope="module")
def generated_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from pipeline.cli import main

    logdir = tmp_path_factory.mktemp("smoke")
    assert main(["generate", "--campaign", "smoke", str(logdir)]) == 0
    return next(logdir.glob("*/daq.csv"))


def test_generated_campaign_csv(generated_csv: Path) -> None:
    reference = pd.read_csv(generated_csv)
    table, ctx = read_all(generated_csv, chunk_rows=500)
    assert table.schema.names == ["time_ns", *reference.columns[1:]]
    assert table.num_rows == len(reference)
    assert table.schema.metadata[TIME_REFERENCE_KEY] == b"relative"
    expected_ns = np.rint((reference["time_s"] - reference["time_s"][0]) * 1e9).astype(np.int64)
    assert table.column("time_ns").to_numpy().tolist() == expected_ns.tolist()
    for name in reference.columns[1:]:
        np.testing.assert_array_equal(table.column(name).to_numpy(), reference[name].to_numpy())
    assert table.schema.field("time_ns").metadata[SOURCE_CHANNEL_KEY] == b"time_s"
    assert READER.can_read(generated_csv)
    assert not ctx.notices


@pytest.mark.parametrize(
    ("delimiter", "decimal"),
    [(",", "."), (";", ","), ("\t", "."), ("\t", ",")],
    ids=["comma", "semicolon-decimal-comma", "tab", "tab-decimal-comma"],
)
def test_dialects_and_units(tmp_path: Path, delimiter: str, decimal: str) -> None:
    t = np.arange(20) * 0.002
    a = np.sin(t) * 1e3
    lines = ["# exported by a DAQ", delimiter.join(["Time (s)", "Acc [m/s^2]", "Count"])]
    for k in range(20):
        row = [repr(float(t[k])), repr(float(a[k])), str(k)]
        lines.append(delimiter.join(v.replace(".", decimal) for v in row))
    path = tmp_path / "dialect.csv"
    path.write_text("\n".join(lines) + "\n")
    assert READER.can_read(path)
    table, ctx = read_all(path)
    assert table.schema.names == ["time_ns", "Acc", "Count"]
    assert table.schema.field("Acc").metadata[UNIT_KEY] == b"m/s^2"
    assert table.schema.field("Acc").metadata[SOURCE_CHANNEL_KEY] == b"Acc [m/s^2]"
    assert table.column("Count").type == pa.int64()
    np.testing.assert_array_equal(table.column("Acc").to_numpy(), a)
    assert table.column("time_ns").to_numpy().tolist() == np.rint(t * 1e9).astype(np.int64).tolist()
    assert not ctx.notices


def test_units_line_and_iso_timestamps(tmp_path: Path) -> None:
    path = tmp_path / "iso.csv"
    path.write_text(
        "timestamp,speed,label\n"
        ",km/h,\n"
        "2024-05-01T10:00:00.000000001Z,1.5,a\n"
        "2024-05-01T10:00:00.250Z,2.5,b\n"
        "2024-05-01T10:00:01Z,3.5,c\n"
    )
    table, _ = read_all(path)
    start = int(pd.Timestamp("2024-05-01T10:00:00Z").value)
    assert table.column("time_ns").to_pylist() == [start + 1, start + 250_000_000, start + 1_000_000_000]
    assert table.schema.metadata[TIME_REFERENCE_KEY] == b"unix"
    assert table.schema.field("speed").metadata[UNIT_KEY] == b"km/h"
    assert table.column("label").to_pylist() == ["a", "b", "c"]
    naive = tmp_path / "naive.csv"
    naive.write_text("time;v\n2024-05-01 10:00:00.5;1,0\n2024-05-01 10:00:01.5;2,0\n")
    table2, _ = read_all(naive)
    assert table2.column("time_ns").to_pylist() == [start + 500_000_000, start + 1_500_000_000]
    assert table2.column("v").to_pylist() == [1.0, 2.0]


def test_no_time_column_needs_a_sample_rate(tmp_path: Path) -> None:
    path = tmp_path / "plain.csv"
    path.write_text("a,b\n1,2.5\n3,4.5\n5,6.5\n")
    with pytest.raises(UnsupportedFile, match="sample_rate_hz"):
        read_all(path)
    table, _ = read_all(path, options={"csv": {"sample_rate_hz": 200.0}})
    assert table.column("time_ns").to_pylist() == [0, 5_000_000, 10_000_000]
    assert table.schema.names == ["time_ns", "a", "b"]
    headerless = tmp_path / "bare.txt"
    headerless.write_text("0.5\t1\n0.7\t2\n")
    table3, _ = read_all(headerless, options={"csv": {"sample_rate_hz": 10.0}})
    assert table3.schema.names == ["time_ns", "col_0", "col_1"]
    assert table3.column("col_0").to_pylist() == [0.5, 0.7]


LVM = """LabVIEW Measurement\t
Writer_Version\t2
Reader_Version\t2
Separator\tTab
Decimal_Separator\t.
Multi_Headings\tNo
X_Columns\tOne
Time_Pref\tRelative
Operator\ttest
Date\t2024/05/01
Time\t10:00:00.25
***End_of_Header***\t
\t
Channels\t2\t
Samples\t4\t4\t
Date\t2024/05/01\t2024/05/01\t
Time\t10:00:00.25\t10:00:00.25\t
Y_Unit_Label\tVolts\tNewtons\t
X_Dimension\tTime\tTime\t
X0\t0.0000000000000000E+0\t0.0000000000000000E+0\t
Delta_X\t0.001000\t0.001000\t
***End_of_Header***\t
X_Value\tVoltage\tForce\tComment
0.000000\t1.25\t10.5
0.001000\t1.50\t11.5
0.002000\t1.75\t12.5
0.003000\t2.00\t13.5
"""


def test_labview_lvm(tmp_path: Path) -> None:
    path = tmp_path / "run.lvm"
    path.write_text(LVM)
    assert READER.can_read(path)
    table, ctx = read_all(path)
    assert table.schema.names == ["time_ns", "Voltage", "Force"]
    assert table.schema.field("Voltage").metadata[UNIT_KEY] == b"Volts"
    assert table.schema.field("Force").metadata[UNIT_KEY] == b"Newtons"
    start = int(pd.Timestamp("2024-05-01T10:00:00.25Z").value)
    assert table.column("time_ns").to_pylist() == [start + k * 1_000_000 for k in range(4)]
    assert table.schema.metadata[TIME_REFERENCE_KEY] == b"unix"
    assert table.column("Force").to_pylist() == [10.5, 11.5, 12.5, 13.5]
    assert not ctx.notices
    no_x = tmp_path / "nox.lvm"
    no_x.write_text(
        LVM.replace("X_Columns\tOne", "X_Columns\tNo")
        .replace("X_Value\tVoltage", "Voltage")
        .replace("0.000000\t", "")
        .replace("0.001000\t1", "1")
        .replace("0.002000\t", "")
        .replace("0.003000\t", "")
    )
    table2, _ = read_all(no_x)
    assert table2.schema.names == ["time_ns", "Voltage", "Force"]
    assert table2.column("time_ns").to_pylist() == table.column("time_ns").to_pylist()


def test_truncated_last_line_keeps_the_rest(tmp_path: Path) -> None:
    rows = "\n".join(f"{k * 0.01!r},{k}.5,{k}" for k in range(100))
    path = tmp_path / "cut.csv"
    path.write_text("t,x,n\n" + rows + "\n0.99,7")
    table, ctx = read_all(path, chunk_rows=30)
    assert table.num_rows == 100
    assert table.column("x").to_pylist()[-1] == 99.5
    assert len(ctx.notices) == 1 and "wrong number of fields" in ctx.notices[0].message
    data = (tmp_path / "cut.csv").read_bytes()
    for cut in (3, 8, len(data) // 2, len(data) - 3):
        copy = tmp_path / f"c{cut}.csv"
        copy.write_bytes(data[:cut])
        try:
            table, _ = read_all(copy)
            assert 0 < table.num_rows <= 100
        except IngestError as exc:
            assert exc.path == copy and exc.reader == "csv"


def test_garbage_and_binary_raise_clear_errors(tmp_path: Path) -> None:
    prose = tmp_path / "notes.txt"
    prose.write_text("just some words\nand more words\n")
    assert not READER.can_read(prose)
    with pytest.raises(UnsupportedFile):
        read_all(prose)
    binary = tmp_path / "bin.csv"
    binary.write_bytes(bytes(range(256)) * 4)
    assert not READER.can_read(binary)
    bad_value = tmp_path / "bad.csv"
    bad_value.write_text("time,x\n2024-05-01T10:00:00,1\n2024-13-45T10:00:00,2\n")
    with pytest.raises(IngestError) as info:
        read_all(bad_value)
    assert info.value.path == bad_value and "timestamps" in info.value.reason
    strings = tmp_path / "strings.csv"
    strings.write_text("t,x\n0.0,1\n0.1,2\n0.2,oops\n")
    table, _ = read_all(strings)
    assert table.column("x").to_pylist() == ["1", "2", "oops"]


@pytest.mark.skipif(not CAN_CSVS, reason=f"real data folder {REAL} is absent")
@pytest.mark.parametrize("path", CAN_CSVS, ids=lambda p: p.name)
def test_can_frame_csvs_are_not_claimed(path: Path) -> None:
    assert READER.can_read(path) is False


def test_helpers() -> None:
    assert split_unit("Speed [km/h]") == ("Speed", "km/h")
    assert split_unit("Time (s)") == ("Time", "s")
    assert split_unit("plain") == ("plain", "")
    assert looks_like_can_frames(["Time Stamp", "ID", "Extended", "LEN", "D1"])
    assert not looks_like_can_frames(["time", "FR_Acc_Z", "ID_count"])
