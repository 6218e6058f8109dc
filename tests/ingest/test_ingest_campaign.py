"""End to end: a generated campaign through ``tirepipe ingest``, good and damaged."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest
from nptdms import TdmsFile

from pipeline.cli import main

SEED = 11


@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> Path:
    logdir = tmp_path_factory.mktemp("logs")
    assert main(["generate", "--campaign", "smoke", "--seed", str(SEED), str(logdir)]) == 0
    return logdir


@pytest.fixture(scope="module")
def ingested(campaign: Path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("out")
    assert main(["ingest", str(campaign), "--out", str(out)]) == 0
    return out


def _stream(out: Path, run: str, stream: str):
    return ds.dataset(out / "ingested" / f"run={run}" / f"stream={stream}", format="parquet").to_table()


def test_every_run_and_stream_is_there(campaign: Path, ingested: Path):
    runs = sorted(p.name for p in (ingested / "ingested").iterdir())
    assert runs == sorted(f"run={p.name}" for p in campaign.iterdir() if p.is_dir())
    for run in ("straight_30mph_30psi", "sine_med_30mph", "braking_30mph"):
        streams = {p.name.split("=", 1)[1] for p in (ingested / "ingested" / f"run={run}").iterdir()}
        daq = {"straight_30mph_30psi": "DAQ", "sine_med_30mph": "DAQ", "braking_30mph": "daq"}[run]
        expected = {
            daq,
            "can_raw",
            "WheelSpeeds",
            "SteeringWheel",
            "Brake",
            "Engine",
            "VehicleMotion",
            "TPMS",
            "CCVS1",
            "imu.data",
            "vbox.velocity",
            "vbox.fix",
            "clock_offsets",
        }
        assert expected <= streams, expected - streams
        assert {s for s in streams if s.startswith("roles.")} >= {
            f"roles.{daq}",
            "roles.WheelSpeeds",
            "roles.imu.data",
            "roles.vbox.velocity",
        }


def test_daq_values_and_timing_match_the_tdms(campaign: Path, ingested: Path):
    run = "straight_30mph_30psi"
    tdms = TdmsFile.read(campaign / run / "daq.tdms")
    table = _stream(ingested, run, "DAQ")
    channel = tdms["DAQ"]["FR_Acc_Z"]
    np.testing.assert_array_equal(table.column("FR_Acc_Z").to_numpy(), channel[:])
    times = table.column("time_ns").to_numpy()
    increment_ns = channel.properties["wf_increment"] * 1e9
    assert np.all(np.abs(np.diff(times) - increment_ns) <= 1)
    revs = pq.read_table(campaign / run / "truth" / "revolutions.parquet").to_pandas()
    assert times[0] <= revs.t_start_ns.min() <= times[-1]
    assert table.schema.field("FR_Acc_Z").metadata[b"unit"] == b"V"
    assert table.schema.field("FR_Acc_Z").metadata[b"reader"] == b"tdms"
    assert len(table.schema.field("FR_Acc_Z").metadata[b"source_sha256"]) == 64


def test_roles_are_in_si_units(campaign: Path, ingested: Path):
    run = "straight_30mph_30psi"
    roles = _stream(ingested, run, "roles.DAQ")
    radial = roles.column("FR.acc_radial").to_numpy()
    omega = pq.read_table(campaign / run / "truth" / "revolutions.parquet").to_pandas().omega_rad_s.median()
    # outside the contact patch the radial axis reads omega^2 R toward the wheel centre
    assert np.median(radial) == pytest.approx(omega**2 * 0.316, rel=0.05)
    speed = _stream(ingested, run, "roles.vbox.velocity").column("vehicle.speed").to_numpy()
    assert np.median(speed) == pytest.approx(13.41, rel=0.03)
    wheel = _stream(ingested, run, "roles.WheelSpeeds").column("FR.wheel_speed").to_numpy()
    assert np.median(wheel) == pytest.approx(omega, rel=0.03)  # rad/s


def test_can_clock_offset_is_found_within_one_millisecond(campaign: Path, ingested: Path):
    checked = 0
    for run_dir in sorted(p for p in campaign.iterdir() if p.is_dir()):
        truth = json.loads((run_dir / "truth" / "clock_offsets.json").read_text())["offsets_s"]
        table = (
            _stream(ingested, run_dir.name, "clock_offsets")
            if (ingested / "ingested" / f"run={run_dir.name}" / "stream=clock_offsets").exists()
            else None
        )
        if table is None:
            continue
        for row in table.to_pylist():
            if (
                row["source_file"].startswith("can.")
                and row["applied"]
                and row["reference"].startswith("daq.")
            ):
                estimate = row["offset_ns"] / 1e9
                if row["reference"] != "daq.csv":
                    assert estimate == pytest.approx(truth["can"], abs=1e-3), run_dir.name
                    checked += 1
    assert checked >= 2


def test_same_inputs_same_bytes(campaign: Path, ingested: Path, tmp_path: Path):
    again = tmp_path / "again"
    assert main(["ingest", str(campaign), "--out", str(again)]) == 0
    first = sorted((ingested / "ingested").rglob("*.parquet"))
    second = sorted((again / "ingested").rglob("*.parquet"))
    assert [p.relative_to(ingested) for p in first] == [p.relative_to(again) for p in second]
    for a, b in zip(first, second, strict=True):
        assert a.read_bytes() == b.read_bytes(), a


def test_damaged_files_fail_alone_and_leave_nothing(campaign: Path, tmp_path: Path, capsys):
    logs = tmp_path / "logs"
    shutil.copytree(campaign, logs)
    run = logs / "straight_30mph_30psi"
    blf = (run / "can.blf").read_bytes()
    (run / "can.blf").write_bytes(blf[:64] + b"\xff" * 32 + blf[96:])  # broken first container header
    mcap = (run / "nav.mcap").read_bytes()
    (run / "nav.mcap").write_bytes(mcap[: len(mcap) // 2])  # truncated: no summary, no footer
    (run / "notes.txt.bak").write_bytes(b"\x00\x01 unknown")
    out = tmp_path / "out"
    code = main(["ingest", str(logs), "--out", str(out)])
    captured = capsys.readouterr()
    run_out = out / "ingested" / "run=straight_30mph_30psi"
    assert (run_out / "stream=DAQ").is_dir()  # the good file of the damaged run still ingests
    assert not list(out.rglob("*.tmp")) and not list(out.rglob(".staging*"))
    if code == 1:
        assert "can.blf" in captured.err
        assert not list(run_out.glob("stream=*/can.blf.parquet"))
    else:  # the reader recovered what precedes the damage and said so
        assert code == 0 and "can.blf" in captured.out
    assert (run_out / "stream=imu.data").is_dir()  # MCAP without summary: recovered up to the cut
    assert "nav.mcap" in captured.out
    assert "notes.txt.bak" in captured.out  # listed as skipped, not an error
    for other in ("sine_med_30mph", "braking_30mph"):
        assert (out / "ingested" / f"run={other}" / "stream=can_raw").is_dir()
