"""Rerun recordings: read back with rerun's own CLI (``rerun rrd verify / print / stats``)."""

from __future__ import annotations

import math
import re
import subprocess
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.cli import main
from pipeline.recording_inputs import vehicle_series, wheel_data
from pipeline.report_inputs import load_report_inputs
from pipeline.roles_io import load_wheel
from reports import recording as rec

RUN = "lane_change_45mph"  # 5 kHz, steering events, truth
CHUNK_LINE = re.compile(r"^Chunk\(\S+\) with (\d+) rows \(.*?\) - (\S+) - data columns: \[(.*)\]")


def rerun(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    exe = rec.view_command(Path("x"))[0]
    return subprocess.run(
        [exe, *args], capture_output=True, text=True, env=env or rec.rerun_env(), timeout=120, check=False
    )


def chunk_rows(path: Path) -> tuple[dict[tuple[str, str], int], dict[str, int]]:
    """(entity, first component) -> rows, and entity -> number of chunks, from ``rerun rrd print``."""
    result = rerun("rrd", "print", str(path))
    assert result.returncode == 0, result.stderr
    rows: dict[tuple[str, str], int] = defaultdict(int)
    chunks: dict[str, int] = defaultdict(int)
    for line in result.stdout.splitlines():
        m = CHUNK_LINE.match(line)
        if m:
            rows[(m.group(2), m.group(3).split()[0])] += int(m.group(1))
            chunks[m.group(2)] += 1
    return rows, chunks


def stats(path: Path) -> dict[str, float]:
    """num_chunks, num_rows and the uncompressed size (bytes) from ``rerun rrd stats``."""
    result = rerun("rrd", "stats", str(path))
    assert result.returncode == 0, result.stderr
    text = result.stdout
    out = {}
    for key in ("num_chunks", "num_rows"):  # digits grouped with (narrow) spaces
        out[key] = float(re.sub(r"\D", "", re.search(rf"^{key} = (.*)$", text, re.M).group(1)))
    block = text.split("Size (schema + data, uncompressed)")[1]
    value, unit = re.search(r"ipc_size_bytes_total = ([\d.]+) (\w+)", block).groups()
    out["uncompressed_bytes"] = float(value) * {"B": 1, "KiB": 2**10, "MiB": 2**20, "GiB": 2**30}[unit]
    return out


@pytest.fixture(scope="module")
def demo(demo_campaign, tmp_path_factory):
    assert main(["features", str(demo_campaign.out)]) == 0
    inputs = load_report_inputs(demo_campaign.out)
    folder = demo_campaign.run(RUN)
    revs = inputs.revolutions[inputs.revolutions.run == RUN]
    wheels = {
        w: wheel_data(load_wheel(folder, w), revs[revs.wheel == w]) for w in sorted(revs.wheel.unique())
    }
    vehicle = vehicle_series(folder)
    t0 = min(int(d.time_ns[0]) for d in wheels.values())
    events = rec.maneuver_windows(vehicle, t0)
    path = tmp_path_factory.mktemp("recordings") / f"{RUN}.rrd"
    summary = rec.write_recording(
        path, RUN, wheels, vehicle, revs, inputs.modes[inputs.modes.run == RUN], rec.truth_frame(revs), events
    )
    return summary, wheels, revs, vehicle, events


def test_demo_recording_verifies(demo):
    summary = demo[0]
    result = rerun("rrd", "verify", str(summary.path))
    assert result.returncode == 0, result.stderr
    assert summary.bytes == summary.path.stat().st_size > 0


def test_demo_recording_entities_and_rows(demo):
    summary, wheels, revs, vehicle, _ = demo
    rows, _ = chunk_rows(summary.path)
    scalars = {entity: n for (entity, component), n in rows.items() if component == "Scalars:scalars"}
    assert scalars == {k: v for k, v in summary.rows.items() if k in scalars}
    for wheel, data in wheels.items():
        wheel_revs = revs[revs.wheel == wheel]
        valid = wheel_revs.valid.to_numpy(bool)
        for axis in rec.AXES:  # the demo run (12 s) is inside the first 20 s: all at full rate
            assert scalars[f"/{wheel}/raw/{axis}"] == len(data.time_ns)
            bins = summary.duration_s * 200.0
            assert bins - 2 <= scalars[f"/{wheel}/raw/{axis}/minmax"] <= bins + 2
        assert scalars[f"/{wheel}/encoder/angle"] == len(data.time_ns)
        assert scalars[f"/{wheel}/features/valid"] == len(wheel_revs)  # one row per revolution
        assert scalars[f"/{wheel}/revolutions"] == len(wheel_revs)
        for name in rec.FEATURES:
            assert scalars[f"/{wheel}/features/{name}"] == int(np.isfinite(wheel_revs[name][valid]).sum())
        for edge in ("lead", "trail"):
            assert scalars[f"/{wheel}/edges/{edge}"] == int(wheel_revs[f"t_{edge}_ns"].notna().sum())
        for name in ("fz_n", "fx_n", "fy_n"):
            assert scalars[f"/{wheel}/truth/{name}"] == int(wheel_revs[name].notna().sum()) > 0
        assert scalars[f"/{wheel}/truth/contact_length_m"] == int(
            wheel_revs.true_contact_length_m.notna().sum()
        )
        assert 1 <= scalars[f"/{wheel}/modes/first_mode_hz"] <= 10
        assert rows[(f"/{wheel}/modes/spectrogram", "db_max")] == 1  # the static image with its axes
    for name, (t, _) in vehicle.items():
        assert 0 < scalars[f"/vehicle/{name}"] <= len(t)
    assert {"speed", "ax", "ay", "steer"} <= set(vehicle)
    # the blueprint travels inside the recording
    assert any(entity.startswith("/view/") for entity, _ in rows)


def test_logging_is_columnar(demo):
    summary = demo[0]
    info = stats(summary.path)
    _, chunks = chunk_rows(summary.path)
    assert info["num_rows"] >= summary.total_rows > 500_000
    assert info["num_chunks"] < 400  # one chunk per send, not one per sample
    assert max(n for e, n in chunks.items() if e.startswith("/FR/raw")) <= 3  # data, clear, style


def test_level_of_detail_one_hour_two_wheels(tmp_path):
    fs, hours = 5000.0, 1.0
    n = int(hours * 3600 * fs)
    t0 = 1_700_000_000_000_000_000
    t = t0 + np.arange(n, dtype=np.int64) * 200_000
    x = 500.0 + 300.0 * np.sin(2 * np.pi * 13.0 * np.arange(n) / fs)
    angle = np.mod(2 * np.pi * 13.0 * np.arange(n) / fs, 2 * np.pi)
    omega = np.full(n, 2 * np.pi * 13.0)
    wheels = {w: rec.WheelData(t, x, x, x, angle, omega, fs) for w in ("FR", "RL")}
    tv = t0 + np.arange(int(hours * 3600 * 100), dtype=np.int64) * 10_000_000
    vehicle = {k: (tv, np.sin(np.arange(len(tv)) / 100.0)) for k in ("speed", "ax", "ay", "steer")}
    began = time.perf_counter()
    summary = rec.write_recording(
        tmp_path / "hour.rrd",
        "hour",
        wheels,
        vehicle,
        pd.DataFrame(),
        pd.DataFrame(),
        None,
        full_rate_windows_s=[(1800.0, 1810.0)],
    )
    elapsed = time.perf_counter() - began
    full = int(20 * fs) + 1 + int(10 * fs) + 1
    assert summary.rows["/FR/raw/radial"] == full
    assert summary.rows["/FR/raw/radial/minmax"] == 3600 * 200
    assert summary.rows["/FR/encoder/angle"] == full
    assert summary.rows["/FR/omega"] == 3600 * 50
    assert summary.total_rows < 7_000_000  # vs 108 M samples of raw tire data
    assert summary.bytes < 200 * 2**20  # measured ~150 MB
    info = stats(summary.path)
    assert info["uncompressed_bytes"] < 512 * 2**20  # what the viewer holds, far below 4 GiB
    print(
        f"1 h, 5 kHz, 2 wheels: {summary.bytes / 1e6:.0f} MB, {summary.total_rows} rows, "
        f"{info['uncompressed_bytes'] / 2**20:.0f} MiB uncompressed, written in {elapsed:.1f} s"
    )


def test_full_rate_windows_and_speed(tmp_path):
    fs = 5000.0
    n = int(60 * fs)
    t = np.arange(n, dtype=np.int64) * 200_000
    x = np.sin(np.arange(n) / 10.0)
    wheels = {"FL": rec.WheelData(t, x, x, x, None, None, fs)}
    summary = rec.write_recording(
        tmp_path / "a.rrd",
        "a",
        wheels,
        {},
        pd.DataFrame(),
        pd.DataFrame(),
        None,
        full_rate_windows_s=[(30.0, 35.0), (34.0, 36.0)],
        max_full_rate_s=5.0,
    )
    assert summary.full_rate_windows_s == [(0.0, 5.0), (30.0, 36.0)]
    assert summary.rows["/FL/raw/lat"] == int(5 * fs) + 1 + int(6 * fs) + 1
    assert summary.rows["/FL/raw/lat/minmax"] == 60 * 200
    assert "FL: no encoder angle" in summary.notes
    rows, _ = chunk_rows(summary.path)
    assert rows[("/FL/raw/lat", "Clear:is_recursive")] == 2  # a hole after each window
    everything = rec.write_recording(
        tmp_path / "b.rrd", "b", wheels, {}, pd.DataFrame(), pd.DataFrame(), None, max_full_rate_s=math.inf
    )
    assert everything.rows["/FL/raw/radial"] == n


def test_minmax_bins_hold_the_extremes():
    t = np.arange(0, 100, dtype=np.int64) * 1_000_000  # 1 kHz
    x = np.arange(100, dtype=np.float64)
    x[7] = 1000.0
    x[12] = np.nan
    starts, centres = rec._bins(t, 1e9 / 100.0)  # 10 ms bins
    mm = rec._minmax(x, starts)
    assert len(starts) == 10 and centres[0] == 5_000_000
    assert mm[0].tolist() == [0.0, 1000.0]
    assert mm[1].tolist() == [10.0, 19.0]  # NaN ignored


def test_spectrogram_finds_a_tone_and_stays_bounded():
    fs = 5000.0
    x = np.sin(2 * np.pi * 80.0 * np.arange(int(30 * fs)) / fs)
    f, tc, power = rec.spectrogram(x, fs)
    assert abs(f[np.argmax(power.mean(axis=1))] - 80.0) < 5.0
    assert f[-1] <= rec.SPECTROGRAM_MAX_HZ and power.shape == (len(f), len(tc))
    long = np.tile(x, 20)  # 10 minutes
    _, tc_long, power_long = rec.spectrogram(long, fs)
    assert power_long.shape[1] == len(tc_long) <= rec.SPECTROGRAM_COLUMNS


def test_maneuver_windows_on_the_demo(demo, demo_campaign):
    events = demo[4]
    assert events and events[0][0] < 3.0 < events[0][1]  # the lane change starts at about 2 s
    assert sum(b - a for a, b in events) <= 60.0
    straight = vehicle_series(demo_campaign.run("straight_30mph_30psi"))
    t0 = min(int(t[0]) for t, _ in straight.values())
    assert rec.maneuver_windows(straight, t0) == []


def test_recording_options():
    options = rec.recording_options(
        {"max_full_rate_s": "inf", "decimate_to_hz": 100, "full_rate_windows_s": [[1, 2]], "events": False}
    )
    assert options == {
        "events": False,
        "max_full_rate_s": math.inf,
        "decimate_to_hz": 100.0,
        "full_rate_windows_s": [(1.0, 2.0)],
    }
    assert rec.recording_options(None) == {"events": True}
    with pytest.raises(ValueError, match="unknown"):
        rec.recording_options({"full_rate": True})
    with pytest.raises(ValueError):
        rec.recording_options({"full_rate_windows_s": [[3, 1]]})


def test_blueprint_file_and_view_command(tmp_path):
    blueprint = rec.recording_blueprint(["FR", "RL"], ["speed", "ax", "ay", "steer"])
    path = tmp_path / "tirepipe.rbl"
    blueprint.save(rec.APPLICATION_ID, path)
    rows, _ = chunk_rows(path)
    assert sum(1 for entity, _ in rows if entity.startswith("/view/")) >= 30
    command = rec.view_command(tmp_path / "x.rrd")
    assert Path(command[0]).name == "rerun" and command[1:] == [str(tmp_path / "x.rrd")]


def test_cli_sends_no_usage_data(demo, tmp_path):
    """rerun 0.41's CLI queues analytics events under the user's data dir unless told otherwise."""
    env = rec.rerun_env()
    env.update(
        {
            "HOME": str(tmp_path),
            "XDG_CONFIG_HOME": str(tmp_path / "config"),
            "XDG_DATA_HOME": str(tmp_path / "data"),
        }
    )
    result = rerun("rrd", "verify", str(demo[0].path), env=env)
    assert result.returncode == 0, result.stderr
    assert "usage data" not in result.stderr
    assert not [p for p in tmp_path.rglob("*") if "analytics" in str(p)]
