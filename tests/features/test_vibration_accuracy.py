"""The vibration family against the ground truth of the generated ``vibration`` campaign (issue 13),
end to end: MDF4 tooth edges and hub accelerations, CAN and GPS written by the generator, ingested and
run through the features stage by the command line.

Asserted: the tooth offsets within 10 % of the true errors' spread after 60 s; the FFT mode within
1 Hz of the true torsional mode; a 30 % loss flagged by RLS within 5 s of reaching 15 %, a 15 % loss by
the Kalman filter about as fast as by RLS (seed 002 figs. 8-9); both lost balance weights flagged on
their wheel; the quarter-car PSD peak of the deflated corner down by more than 70 % (seed 000 fig. 16:
73 %); no vibration alarm on a wheel or run without a truth event.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest

from pipeline.cli import main

SEED = 4


@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("vibration")
    logdir, out = root / "logs", root / "out"
    assert main(["generate", "--campaign", "vibration", "--seed", str(SEED), str(logdir)]) == 0
    assert main(["ingest", str(logdir), "--out", str(out)]) == 0
    assert main(["features", str(out)]) == 0
    return logdir, out


def _table(out: Path, name: str) -> pd.DataFrame:
    frame = ds.dataset(out / "features" / name, format="parquet", partitioning="hive").to_table().to_pandas()
    for column in ("run", "wheel"):
        frame[column] = frame[column].astype(str)
    return frame


def _truth(logdir: Path, run: str, name: str) -> pd.DataFrame:
    return pq.read_table(logdir / run / "truth" / f"{name}.parquet").to_pandas()


def test_tooth_offsets_match_the_true_errors(campaign):
    logdir, out = campaign
    offsets = _table(out, "tooth_offsets")
    run = "vib_nominal_100kmh"
    truth = _truth(logdir, run, "teeth")
    for wheel, group in offsets[offsets.run == run].groupby("wheel"):
        true = truth[truth.wheel == wheel].sort_values("tooth").error_rad.to_numpy()
        true = true - true.mean()
        estimate = group.sort_values("tooth").edge_offset_rad.to_numpy()
        # the record does not know which tooth it starts on: the best circular alignment
        misfit = min(np.std(estimate - np.roll(true, shift)) for shift in range(len(true)))
        assert misfit < 0.1 * np.std(true), wheel


def test_fft_mode_within_1_hz_of_the_truth(campaign):
    logdir, out = campaign
    modes = _table(out, "vibration_modes")
    run = "vib_nominal_100kmh"
    truth = _truth(logdir, run, "signals")
    fft = modes[(modes.run == run) & (modes.method == "fft")]
    assert len(fft) >= 4 * 5
    for wheel, group in fft.groupby("wheel"):
        true = np.interp(group.time_ns, truth.time_ns, truth[f"{wheel}_torsional_mode_hz"])
        assert np.all(np.abs(group.freq_hz.to_numpy() - true) < 1.0), wheel


def _first(alarms: pd.DataFrame, run: str, wheel: str, method: str, event: str = "deflation") -> float:
    hits = alarms[
        (alarms.run == run) & (alarms.wheel == wheel) & (alarms.method == method) & (alarms.event == event)
    ]
    return float(hits.detected_ns.min()) if len(hits) else np.inf


def test_deflations_are_found_by_rls_and_kalman_in_seconds(campaign):
    logdir, out = campaign
    alarms = _table(out, "vibration_alarms")
    delays = {}
    for run, wheel in (("vib_FL_30pct_sudden", "FL"), ("vib_RR_15pct_sudden", "RR")):
        event = _truth(logdir, run, "events").iloc[0]
        for method in ("ar2_rls", "kalman"):
            delays[(run, method)] = (_first(alarms, run, wheel, method) - event.t_detectable_ns) / 1e9
    assert delays[("vib_FL_30pct_sudden", "ar2_rls")] <= 5.0
    assert delays[("vib_RR_15pct_sudden", "kalman")] <= delays[("vib_RR_15pct_sudden", "ar2_rls")] + 2.0
    assert delays[("vib_RR_15pct_sudden", "kalman")] <= 10.0


def test_lost_balance_weights_are_flagged_on_their_wheel(campaign):
    logdir, out = campaign
    alarms = _table(out, "vibration_alarms")
    for run, wheel in (("vib_FR_imbalance_30g", "FR"), ("vib_RL_imbalance_60g", "RL")):
        event = _truth(logdir, run, "events").iloc[0]
        detected = _first(alarms, run, wheel, "tooth_pattern", "imbalance")
        assert 0.0 <= (detected - event.t_ns) / 1e9 <= 10.0, run


def test_the_deflated_corner_loses_its_psd_peak(campaign):
    _, out = campaign
    psd = _table(out, "corner_psd")
    run = psd[psd.run == "vib_quarter_car_FL_35_to_5psi"]
    late = run[run.time_ns >= run.time_ns.max() - 30e9]
    loss = late.groupby("wheel").peak_loss.mean()
    assert loss["FL"] > 0.7
    # the other corners' peaks follow the road's local roughness (the generator's corners are
    # independent quarter cars on a random class C road): they stay below the alarm level
    assert (loss.drop("FL") < 0.5).all()


def test_no_vibration_alarm_without_a_truth_event(campaign):
    logdir, out = campaign
    alarms = _table(out, "vibration_alarms")
    for alarm in alarms.itertuples():
        events = _truth(logdir, alarm.run, "events")
        match = events[
            (events.event == alarm.event) & (events.wheel == alarm.wheel) & (events.t_ns <= alarm.detected_ns)
        ]
        assert len(match), (alarm.run, alarm.wheel, alarm.event, alarm.method)
    assert not alarms.run.isin(["vib_nominal_100kmh", "vib_speed_sweep"]).any()


def test_the_mode_stands_out_only_after_the_tooth_calibration(campaign):
    logdir, out = campaign
    spectra = _table(out, "speed_spectrum")
    run = "vib_nominal_100kmh"
    truth = _truth(logdir, run, "signals")
    for wheel, group in spectra[spectra.run == run].groupby("wheel"):
        mode = float(truth[f"{wheel}_torsional_mode_hz"].median())
        band = group[(group.freq_hz > 25.0) & (group.freq_hz < 60.0)]
        after = band.loc[band.compensated_psd.idxmax(), "freq_hz"]
        assert abs(after - mode) < 1.5, wheel  # the compensated spectrum peaks at the mode
        before_peak = band.raw_psd.max()
        at_mode = band.loc[(band.freq_hz - mode).abs().idxmin(), "raw_psd"]
        assert before_peak > 4.0 * at_mode, wheel  # before: a tooth harmonic towers over it
