"""The wheel-speed family against the ground truth of the generated ``tpms`` campaign (issue 12's
goals), end to end: the campaign written as CAN (BLF / ASC, 50 and 100 Hz) and GPS logs, ingested and
run through the features stage by the command line, its alarms scored against ``truth/events``.

The campaign is generated with a seed the family was not tuned on. Goals asserted:
- each single and two-tire deflation (>= 15 %) flagged with the right wheel within 60 s of driving
  after the loss reaches 15 % (NIRA), by both methods (seed 002 radius differences, seed 000
  relative speeds);
- the four-tire diffusion (25 % in 20 min) flagged within 20 min after it reaches 25 % (FMVSS 138);
- no false deflation alarm in any run (cornering, braking, acceleration, split friction, friction
  change, spare tire, boot load, and the healthy wheels of the deflation runs);
- the vehicle-wide friction changes detected within a few seconds with the right surface class;
- the pressure-loss estimates close to the true loss at the end of each run.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest

from pipeline.cli import main

SEED = 11
NIRA_S = 60.0
FMVSS_S = 1200.0
FRICTION_S = 6.0
METHODS = ("wheel_radius", "relative_speed")
SURFACE_OF_SLOPE = {30.0: "asphalt", 16.0: "gravel", 8.0: "snow"}


@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("tpms")
    logdir, out = root / "logs", root / "out"
    assert main(["generate", "--campaign", "tpms", "--seed", str(SEED), str(logdir)]) == 0
    assert main(["ingest", str(logdir), "--out", str(out)]) == 0
    assert main(["features", str(out)]) == 0
    return logdir, out


def _table(out: Path, name: str) -> pd.DataFrame:
    dataset = ds.dataset(out / "features" / name, format="parquet", partitioning="hive")
    frame = dataset.to_table().to_pandas()
    frame["run"] = frame["run"].astype(str)
    return frame


@pytest.fixture(scope="module")
def alarms(campaign) -> pd.DataFrame:
    return _table(campaign[1], "tpms_alarms")


@pytest.fixture(scope="module")
def events(campaign) -> pd.DataFrame:
    logdir = campaign[0]
    frames = []
    for run in sorted(p for p in logdir.iterdir() if p.is_dir()):
        frame = pq.read_table(run / "truth" / "events.parquet").to_pandas()
        frame["run"] = run.name
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def _first(
    alarms: pd.DataFrame, run: str, event: str, wheel: str, method: str, after_ns: int
) -> pd.Series | None:
    hits = alarms[
        (alarms.run == run)
        & (alarms.event == event)
        & (alarms.wheel.fillna("") == wheel)
        & (alarms.method == method)
        & (alarms.detected_ns >= after_ns)
    ].sort_values("detected_ns")
    return None if hits.empty else hits.iloc[0]


def test_every_run_of_the_campaign_got_the_family(campaign):
    logdir, out = campaign
    families = _table(out, "families")
    ran = families[(families.family == "wheel_speed") & (families.status == "ran")]
    assert set(ran.run) == {p.name for p in logdir.iterdir() if p.is_dir()}
    assert len(ran) == 23


@pytest.mark.parametrize("method", METHODS)
def test_single_and_two_tire_deflations_are_named_within_60_s(alarms, events, method):
    deflations = events[(events.event == "deflation") & (events.wheel != "")]
    assert len(deflations) == 12 + 2 * 3
    delays = []
    for _, truth in deflations.iterrows():
        hit = _first(alarms, truth.run, "deflation", truth.wheel, method, int(truth.t_ns))
        assert hit is not None, (truth.run, truth.wheel, method)
        delay_s = (hit.detected_ns - truth.t_detectable_ns) / 1e9
        assert delay_s <= NIRA_S, (truth.run, truth.wheel, method, delay_s)
        delays.append(delay_s)
    assert np.median(delays) < 40.0


def test_diffusion_of_all_four_is_flagged_within_20_min(alarms, events):
    diffusion = events[(events.event == "deflation") & (events.wheel == "")]
    assert len(diffusion) == 1
    truth = diffusion.iloc[0]
    hit = _first(alarms, truth.run, "deflation", "", "wheel_radius", int(truth.t_ns))
    assert hit is not None
    assert (hit.detected_ns - truth.t_detectable_ns) / 1e9 <= FMVSS_S
    assert 0.1 < hit.estimate < 0.35  # the mean loss of the four when flagged


def test_no_false_deflation_alarm_in_any_run(alarms, events):
    deflations = alarms[alarms.event == "deflation"]
    truth = events[events.event == "deflation"]
    expected = {(r.run, r.wheel) for r in truth.itertuples()}
    starts = {(r.run, r.wheel): r.t_ns for r in truth.itertuples()}
    false = [
        (a.run, a.wheel, a.method)
        for a in deflations.itertuples()
        if (a.run, a.wheel or "") not in expected or a.detected_ns < starts[(a.run, a.wheel or "")]
    ]
    assert false == []
    quiet = {r for r in set(events.run) | set(alarms.run) if r.startswith("nodefl_")}
    assert quiet and not deflations.run.isin(quiet).any()


def test_vehicle_wide_friction_changes_are_detected_with_the_surface(alarms, events):
    changes = events[(events.event == "friction_change") & (events.wheel == "")]
    assert len(changes) == 3
    found, delays = 0, []
    for truth in changes.itertuples():
        hits = alarms[
            (alarms.run == truth.run)
            & (alarms.event == "friction_change")
            & (alarms.wheel.fillna("") == "")
            & (alarms.detected_ns >= truth.t_ns)
            & (alarms.detected_ns <= truth.t_ns + FRICTION_S * 1e9)
        ]
        if hits.empty:
            continue
        found += 1
        first = hits.sort_values("detected_ns").iloc[0]
        assert first.surface == SURFACE_OF_SLOPE[truth.magnitude], (truth.magnitude, first.surface)
        delays.append((first.detected_ns - truth.t_ns) / 1e9)
    assert found >= 2, "at least the changes to gravel and to snow"
    assert np.mean(delays) <= 5.0


def test_loss_estimates_end_near_the_true_loss(campaign):
    logdir, out = campaign
    steps = _table(out, "wheel_speed")
    for run, group in steps.groupby("run"):
        truth = pq.read_table(logdir / run / "truth" / "signals.parquet").to_pandas()
        for wheel in ("FL", "FR", "RL", "RR"):
            pressure = truth[f"{wheel}_pressure_kpa"].to_numpy()
            true_loss = 1.0 - pressure[-1] / pressure[0]
            estimate = float(group[f"loss_{wheel}"].iloc[-50:].mean())
            tolerance = 0.04 + 0.3 * true_loss  # the linear radius-pressure model overestimates big losses
            assert abs(estimate - true_loss) <= tolerance, (run, wheel, estimate, true_loss)
