"""End to end: ``tirepipe generate`` writes a campaign that other tools read and that matches its truth."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from functools import reduce
from pathlib import Path

import asammdf
import cantools
import numpy as np
import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from nptdms import TdmsFile
from rosbags.rosbag1 import Reader as Ros1Reader
from rosbags.typesys import Stores, get_typestore

from pipeline.cli import main

TRUTH_REV_COLUMNS = {
    "wheel",
    "rev",
    "t_start_ns",
    "t_end_ns",
    "t_lead_ns",
    "t_trail_ns",
    "contact_length_m",
    "fz_n",
    "fx_n",
    "fy_n",
    "slip_angle_deg",
    "pressure_kpa",
    "speed_m_s",
}
RAW_SUFFIXES = {".tdms", ".mf4", ".csv", ".blf", ".asc", ".dbc", ".mcap", ".bag"}


@pytest.fixture(scope="module")
def smoke(tmp_path_factory) -> Path:
    logdir = tmp_path_factory.mktemp("smoke")
    assert main(["generate", "--campaign", "smoke", "--seed", "5", str(logdir)]) == 0
    return logdir


def _config(logdir: Path) -> dict:
    return tomllib.loads((logdir / "campaign.toml").read_text())


def _daq_channel_names(run_dir: Path) -> set[str]:
    if (run_dir / "daq.tdms").exists():
        return {c.name for g in TdmsFile.read(run_dir / "daq.tdms").groups() for c in g.channels()}
    if (run_dir / "daq.mf4").exists():
        with asammdf.MDF(run_dir / "daq.mf4") as mdf:
            return set(mdf.channels_db) - {"time", "t"}
    header = (run_dir / "daq.csv").read_text().splitlines()[0]
    return set(header.split(",")[1:])


def _nav_messages(run_dir: Path) -> dict[str, object]:
    """First decoded message per topic."""
    first: dict[str, object] = {}
    if (run_dir / "nav.mcap").exists():
        with open(run_dir / "nav.mcap", "rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for _, channel, _, message in reader.iter_decoded_messages():
                first.setdefault(channel.topic, message)
        return first
    store = get_typestore(Stores.ROS1_NOETIC)
    with Ros1Reader(run_dir / "nav.bag") as reader:
        for conn, _, raw in reader.messages():
            if conn.topic not in first:
                first[conn.topic] = store.deserialize_ros1(raw, conn.msgtype)
    return first


def test_every_run_folder_is_complete(smoke: Path):
    config = _config(smoke)
    run_ids = [r["id"] for r in config["runs"]]
    assert sorted(p.name for p in smoke.iterdir() if p.is_dir()) == sorted(run_ids)
    assert not list(smoke.rglob(".*tmp*")), "temporary files left behind"
    for run in config["runs"]:
        run_dir = smoke / run["id"]
        suffixes = {p.suffix for p in run_dir.iterdir() if p.is_file()}
        daq, can, nav = run["formats"]
        expected = {
            {"tdms": ".tdms", "mdf4": ".mf4", "csv": ".csv"}[daq],
            f".{can}",
            ".dbc",
            {"mcap": ".mcap", "ros1": ".bag"}[nav],
        }
        assert suffixes == expected
        assert expected <= RAW_SUFFIXES


def test_campaign_covers_every_format(smoke: Path):
    formats = {f for run in _config(smoke)["runs"] for f in run["formats"]}
    assert formats == {"tdms", "mdf4", "csv", "blf", "asc", "mcap", "ros1"}


def test_every_role_resolves_to_a_logged_channel(smoke: Path):
    config = _config(smoke)
    for run in config["runs"]:
        run_dir = smoke / run["id"]
        daq = _daq_channel_names(run_dir)
        dbc = cantools.database.load_file(run_dir / "vehicle.dbc")
        signals = {f"{m.name}.{s.name}" for m in dbc.messages for s in m.signals}
        nav = _nav_messages(run_dir)
        for role, spec in config["channels"].items():
            channel = spec["channel"]
            if channel.startswith("/"):
                topic, field = channel.rsplit("/", 1)
                assert topic in nav, (role, run["id"])
                value = reduce(getattr, field.split("."), nav[topic])
                assert np.isfinite(float(value))
            elif "." in channel:
                assert channel in signals, (role, run["id"])
            else:
                assert channel in daq, (role, run["id"])


def test_truth_tables_follow_the_contract(smoke: Path):
    for run_dir in sorted(p for p in smoke.iterdir() if p.is_dir()):
        revs = pq.read_table(run_dir / "truth" / "revolutions.parquet")
        assert TRUTH_REV_COLUMNS <= set(revs.column_names)
        for field in revs.schema:
            assert b"unit" in (field.metadata or {})
        sig = pq.read_table(run_dir / "truth" / "signals.parquet")
        assert sig.schema.field("time_ns").type == "int64"
        for wheel in ("FL", "FR", "RL", "RR"):
            assert {f"{wheel}_fz_n", f"{wheel}_fx_n", f"{wheel}_fy_n"} <= set(sig.column_names)
        times = np.diff(sig.column("time_ns").to_numpy())
        assert np.all(times == 1_000_000)  # a fixed 1 kHz
        df = revs.to_pandas()
        if len(df):
            assert (df.t_start_ns < df.t_lead_ns).all() and (df.t_lead_ns < df.t_trail_ns).all()
            assert (df.t_trail_ns < df.t_end_ns).all()
            for _, wheel_revs in df.groupby("wheel"):
                np.testing.assert_array_equal(
                    wheel_revs.t_end_ns.to_numpy()[:-1], wheel_revs.t_start_ns.to_numpy()[1:]
                )
        offsets = json.loads((run_dir / "truth" / "clock_offsets.json").read_text())["offsets_s"]
        assert offsets["daq"] == 0.0 and 0 < abs(offsets["can"]) < 0.05 and 0 < abs(offsets["nav"]) < 0.05


def test_truth_times_share_the_daq_clock(smoke: Path):
    run_dir = smoke / "straight_30mph_30psi"
    tdms = TdmsFile.read(run_dir / "daq.tdms")
    channel = tdms["DAQ"]["FR_Enc"]
    start_ns = int(np.datetime64(channel.properties["wf_start_time"], "ns").astype(np.int64))
    fs = 1.0 / channel.properties["wf_increment"]
    revs = pq.read_table(run_dir / "truth" / "revolutions.parquet").to_pandas()
    revs = revs[revs.wheel == "FR"]
    saw = channel[:]
    resets = np.flatnonzero(np.diff(saw) < -2.5) + 1  # first sample after each reset
    reset_ns = start_ns + resets * 1e9 / fs
    # each true revolution start lies within the sample interval before the observed reset
    matched = np.searchsorted(reset_ns, revs.t_start_ns.to_numpy())
    gap = reset_ns[matched] - revs.t_start_ns.to_numpy()
    assert np.all((gap >= 0) & (gap <= 1e9 / fs + 1))


def test_same_seed_same_bytes_other_seed_other_truth(smoke: Path, tmp_path: Path):
    again = tmp_path / "again"
    assert main(["generate", "--campaign", "smoke", "--seed", "5", str(again)]) == 0
    for name in ("revolutions.parquet", "signals.parquet"):
        for run in ("straight_30mph_30psi", "braking_30mph"):
            assert (smoke / run / "truth" / name).read_bytes() == (again / run / "truth" / name).read_bytes()
    for rel in (
        "straight_30mph_30psi/daq.tdms",
        "sine_med_30mph/daq.mf4",
        "braking_30mph/daq.csv",
        "campaign.toml",
    ):
        assert (smoke / rel).read_bytes() == (again / rel).read_bytes(), rel
    other = tmp_path / "other"
    assert main(["generate", "--campaign", "smoke", "--seed", "6", str(other)]) == 0
    name = "straight_30mph_30psi/truth/revolutions.parquet"
    assert (smoke / name).read_bytes() != (other / name).read_bytes()


def test_cli_reports_usage_errors_with_exit_code_2(tmp_path: Path, capsys):
    assert main(["generate", "--campaign", "nope", str(tmp_path)]) == 2
    assert main(["reprocess", str(tmp_path / "out")]) == 2
    assert "has no sources.json" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_python_m_pipeline_runs_the_cli():
    result = subprocess.run([sys.executable, "-m", "pipeline", "--version"], capture_output=True, text=True)
    assert result.returncode == 0 and "tirepipe" in result.stdout
