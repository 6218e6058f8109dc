"""The canonical dataset writer and the roles / clock-alignment step, on hand-made streams."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from ingest.calibration import CLOCK_STREAM, RoleSpec, build_roles
from ingest.errors import IngestError
from ingest.model import Chunk
from ingest.writer import SourceInfo, SourceWriter, publish_run, staging_folder, stream_name

START_NS = 1_497_450_000_000_000_000
OFFSET_S = 0.0234


def _table(times_ns: np.ndarray, **columns: np.ndarray) -> pa.Table:
    fields = [pa.field("time_ns", pa.int64(), metadata={"unit": "ns"})]
    fields += [pa.field(k, pa.float64(), metadata={"unit": "V", "source_channel": k}) for k in columns]
    return pa.Table.from_arrays(
        [pa.array(times_ns), *[pa.array(v) for v in columns.values()]], schema=pa.schema(fields)
    )


def _write(staging: Path, name: str, chunks: list[Chunk]) -> dict[str, int]:
    writer = SourceWriter(staging, SourceInfo(staging / name, name, "0" * 64, "test", "1"), "run1")
    for chunk in chunks:
        writer.write(chunk)
    return writer.commit()


@pytest.mark.parametrize(
    ("raw", "canonical"),
    [
        ("/imu/data", "imu.data"),
        ("DAQ", "DAQ"),
        ("Group 1: Äpfel", "Group_1___pfel"),
        ("a/b", "a_b"),
    ],
)
def test_stream_names(raw, canonical):
    assert stream_name(raw) == canonical


def test_writer_stamps_provenance_and_aborts_cleanly(tmp_path: Path):
    staging = staging_folder(tmp_path / "ingested", "run1")
    times = START_NS + np.arange(10) * 1_000_000
    rows = _write(
        staging,
        "daq.tdms",
        [
            Chunk("DAQ", _table(times[:5], a=np.arange(5.0))),
            Chunk("DAQ", _table(times[5:], a=np.arange(5.0, 10.0))),
        ],
    )
    assert rows == {"DAQ": 10}
    table = pq.read_table(staging / "stream=DAQ" / "daq.tdms.parquet")
    assert table.column("a").to_pylist() == list(np.arange(10.0))
    meta = table.schema.field("a").metadata
    assert meta[b"unit"] == b"V" and meta[b"source_file"] == b"daq.tdms" and meta[b"reader"] == b"test"
    assert table.schema.metadata[b"time_reference"] == b"unix"

    writer = SourceWriter(staging, SourceInfo(staging / "x.blf", "x.blf", "1" * 64, "test", "1"), "run1")
    writer.write(Chunk("Msg", _table(times, s=np.ones(10))))
    with pytest.raises(IngestError, match="changed its columns"):
        writer.write(Chunk("Msg", _table(times, other=np.ones(10))))
    writer.abort()
    assert not (staging / "stream=Msg").exists() or not list((staging / "stream=Msg").iterdir())

    final = publish_run(staging, tmp_path / "ingested", "run1")
    assert final.name == "run=run1" and not staging.exists()
    again = staging_folder(tmp_path / "ingested", "run1")
    _write(again, "daq.tdms", [Chunk("DAQ", _table(times, a=np.arange(10.0)))])
    publish_run(again, tmp_path / "ingested", "run1")
    assert [p.name for p in (tmp_path / "ingested").iterdir()] == ["run=run1"]
    assert pq.read_table(final / "stream=DAQ" / "daq.tdms.parquet").num_rows == 10


def _campaign_like_run(staging: Path, relative_daq: bool = False) -> None:
    rng = np.random.default_rng(2)
    fs = 1000.0
    t = np.arange(0, 12, 1 / fs)
    fluctuation = np.convolve(rng.standard_normal(t.size), np.hanning(60), mode="same") * 0.02
    omega = 42.0 + 0.5 * np.sin(2 * np.pi * 0.2 * t) + fluctuation
    angle = np.cumsum(omega) / fs
    saw = 5.0 * ((angle / (2 * np.pi)) % 1.0)
    daq_times = (0 if relative_daq else START_NS) + np.round(t * 1e9).astype(np.int64)
    daq = _table(daq_times, FR_Enc=saw, FR_Acc_Z=np.full(t.size, -0.6))
    if relative_daq:
        daq = daq.replace_schema_metadata({b"time_reference": b"relative"})
    _write(staging, "daq.tdms", [Chunk("DAQ", daq)])
    t_can = np.arange(0.004, 12, 0.01)
    ws = np.interp(t_can, t, omega) * 0.3075 * 3.6
    can_times = START_NS + np.round((t_can + OFFSET_S) * 1e9).astype(np.int64)
    _write(staging, "can.blf", [Chunk("WheelSpeeds", _table(can_times, WS_FR=ws))])
    _write(staging, "other.csv", [Chunk("other", _table(can_times, FR_Acc_Z=ws))])


SPECS = (
    RoleSpec("FR.encoder", "FR_Enc"),
    RoleSpec("FR.acc_radial", "DAQ/FR_Acc_Z", scale=-981.0, unit="m/s^2"),
    RoleSpec("FR.wheel_speed", "WheelSpeeds.WS_FR", unit="km/h", radius_m=0.3075),
)


@pytest.mark.parametrize("relative_daq", [False, True])
def test_roles_are_scaled_and_aligned_to_the_daq_clock(tmp_path: Path, relative_daq: bool):
    staging = staging_folder(tmp_path, "run1")
    _campaign_like_run(staging, relative_daq)
    result = build_roles(staging, SPECS)
    assert not result.errors
    assert result.resolved["FR.acc_radial"] == "DAQ/FR_Acc_Z"
    assert result.reference == "daq.tdms"
    daq = pq.read_table(staging / "stream=roles.DAQ" / "roles.parquet")
    assert daq.schema.field("FR.acc_radial").metadata[b"unit"] == b"m/s^2"
    np.testing.assert_allclose(daq.column("FR.acc_radial").to_numpy(), 588.6)
    offsets = pq.read_table(staging / f"stream={CLOCK_STREAM}" / "clock_offsets.parquet").to_pylist()
    can = next(o for o in offsets if o["source_file"] == "can.blf")
    expected_ns = OFFSET_S * 1e9 + (START_NS if relative_daq else 0)
    assert can["applied"] and abs(can["offset_ns"] - expected_ns) < 1e6  # within one sample at 1 kHz
    wheel = pq.read_table(staging / "stream=roles.WheelSpeeds" / "roles.parquet")
    first_can = (0.004 * 1e9) + (0 if relative_daq else START_NS)
    assert abs(wheel.column("time_ns")[0].as_py() - first_can) < 1e6
    assert wheel.column("FR.wheel_speed").to_numpy().mean() == pytest.approx(42.0, rel=0.01)  # rad/s


def test_ambiguous_and_missing_channels_are_configuration_errors(tmp_path: Path):
    staging = staging_folder(tmp_path, "run1")
    _campaign_like_run(staging)
    result = build_roles(staging, (RoleSpec("FR.acc_lat", "FR_Acc_Z"), RoleSpec("FR.acc_circ", "FR_Acc_X")))
    reasons = [e.reason for e in result.errors]
    assert any(
        "FR.acc_lat" in r and "ambiguous" in r and "DAQ/FR_Acc_Z" in r and "other/FR_Acc_Z" in r
        for r in reasons
    )
    assert any("FR.acc_circ" in r and "FR_Acc_Z" in r for r in reasons)  # the closest candidate is named
