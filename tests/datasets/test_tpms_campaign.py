"""The ``tpms`` campaign: road runs of a car without in-tire sensors, for the wheel-speed virtual sensors.

Physics against the model it is built on (tire radius, slip curves), the truth tables against the
conditions, and one short run written to files and read back with python-can, cantools and mcap.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import can
import cantools
import numpy as np
import pyarrow.parquet as pq
import pytest
import tomli_w
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from datasets import tire as tire_model
from datasets.campaign_file import campaign_document, road_run_entry
from datasets.campaigns import Campaign, get_campaign
from datasets.generate import write_truth
from datasets.model import WHEELS
from datasets.params import G, TireParams, VehicleParams
from datasets.road_friction import SURFACES, mu_for_slip, slip_for_mu
from datasets.road_runs import (
    AFTER_DETECTABLE_S,
    NOMINAL_PRESSURE_KPA,
    Deflation,
    RoadRunSpec,
    tpms_runs,
)
from datasets.road_simulate import MODEL_RATE_HZ, loaded_vehicle, simulate_road_run
from datasets.simulate import NoiseModel
from datasets.vehicle_dynamics import static_loads_n
from datasets.wheel_speed_drive import WheelConditions, drive_four_wheels
from datasets.writers import write_raw_files
from datasets.writers.can_bus import MESSAGES
from pipeline.config import parse_config

SEED = 11
VEHICLE = VehicleParams()
TIRE = TireParams()
CAMPAIGN = get_campaign("tpms")


def _spec(run_id: str) -> RoadRunSpec:
    return next(s for s in CAMPAIGN.runs if s.run_id == run_id)


def _simulate(run_id: str):
    index = next(i for i, s in enumerate(CAMPAIGN.runs) if s.run_id == run_id)
    return simulate_road_run(CAMPAIGN.runs[index], CAMPAIGN, index, SEED)


def _conditions(n: int, pressure: dict[str, float], surface: str = "asphalt") -> WheelConditions:
    ground = SURFACES[surface]
    return WheelConditions(
        {w: np.full(n, pressure.get(w, NOMINAL_PRESSURE_KPA)) for w in WHEELS},
        {w: np.full(n, ground.slip_slope) for w in WHEELS},
        {w: np.full(n, ground.mu_max) for w in WHEELS},
        dict.fromkeys(WHEELS, 1.0),
    )


def _fit_slope(x: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of y over x (through the origin)."""
    return float(np.dot(x, y) / np.dot(x, x))


# --- physics --------------------------------------------------------------------------------------


def test_a_15_percent_loss_changes_radius_and_wheel_speed_as_the_tire_model_says() -> None:
    t = np.arange(2000) / MODEL_RATE_HZ
    speed = np.full(len(t), 25.0)
    lost = 0.85 * NOMINAL_PRESSURE_KPA
    out = drive_four_wheels(t, speed, np.zeros(len(t)), _conditions(len(t), {"FL": lost}), VEHICLE, TIRE)
    fz = out["fz_FL"][0]
    assert fz == pytest.approx(out["fz_FR"][0]) == pytest.approx(static_loads_n(VEHICLE)["FL"], rel=0.01)
    expected = tire_model.effective_rolling_radius_m(fz, lost, TIRE) / tire_model.effective_rolling_radius_m(
        fz, NOMINAL_PRESSURE_KPA, TIRE
    )
    change = out["radius_FL"][0] / out["radius_FR"][0]
    assert change == pytest.approx(float(expected), abs=1e-12)
    assert 0.0015 < 1.0 - change < 0.004  # 0.34 %: the order of a real tire's 0.1-0.3 %
    # same load, same drive force, same slip: the deflated wheel turns faster by the radius ratio
    np.testing.assert_allclose(out["omega_FL"] / out["omega_FR"], 1.0 / change, rtol=1e-12)
    rear = out["radius_RL"][0] / tire_model.effective_rolling_radius_m(
        out["fz_RL"][0], NOMINAL_PRESSURE_KPA, TIRE
    )
    assert rear == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("surface", sorted(SURFACES))
def test_slip_over_traction_force_is_the_surface_slip_slope_in_the_linear_range(surface: str) -> None:
    t = np.arange(6000) / MODEL_RATE_HZ
    speed = 20.0 + 2.0 * np.sin(2 * np.pi * t / 15.0)  # +/- 0.84 m/s^2: traction and braking
    out = drive_four_wheels(t, speed, np.zeros(len(t)), _conditions(len(t), {}, surface), VEHICLE, TIRE)
    ground = SURFACES[surface]
    for wheel in ("FL", "FR"):  # the driven wheels
        mu, slip = out[f"mu_{wheel}"], out[f"slip_ratio_{wheel}"]
        linear = np.abs(mu) < 0.1 * ground.mu_max
        assert linear.sum() > 500
        assert 1.0 / _fit_slope(mu[linear], slip[linear]) == pytest.approx(ground.slip_slope, rel=0.01)
        np.testing.assert_allclose(mu_for_slip(slip, ground.slip_slope, ground.mu_max, 1.65), mu, atol=1e-12)


def test_the_slip_curve_saturates_at_the_friction_limit() -> None:
    snow = SURFACES["snow"]
    slip = slip_for_mu(np.array([0.5, 0.98 * snow.mu_max]), snow.slip_slope, snow.mu_max, 1.65)
    assert slip[0] == slip[1]  # held at 98 % of mu_max: no force beyond the limit
    assert mu_for_slip(slip[1], snow.slip_slope, snow.mu_max, 1.65) == pytest.approx(0.98 * snow.mu_max)


def test_split_mu_gives_the_left_wheels_the_gravel_slope() -> None:
    run = _simulate("nodefl_split_mu")
    sig = run.truth_signals.to_pandas()
    on_gravel = sig["FL_slip_slope"] == SURFACES["gravel"].slip_slope
    assert 0.2 < on_gravel.mean() < 0.5
    assert (sig["FR_slip_slope"] == SURFACES["asphalt"].slip_slope).all()
    slopes = {}
    for wheel in ("FL", "FR"):
        mu = sig[f"{wheel}_fx_n"] / sig[f"{wheel}_fz_n"]
        slip = sig[f"{wheel}_slip_ratio"]
        linear = on_gravel & (mu.abs() < 0.05) & (mu.abs() > 0.005)
        slopes[wheel] = 1.0 / _fit_slope(mu[linear].to_numpy(), slip[linear].to_numpy())
    assert slopes["FL"] == pytest.approx(SURFACES["gravel"].slip_slope, rel=0.02)
    assert slopes["FR"] == pytest.approx(SURFACES["asphalt"].slip_slope, rel=0.02)
    # each patch end is one friction_change row per affected wheel; the rear wheel gets there later
    events = run.truth_events.to_pylist()
    assert {e["wheel"] for e in events} == {"FL", "RL"}
    assert len(events) == 4 * len(_spec("nodefl_split_mu").surfaces)
    fl = [e for e in events if e["wheel"] == "FL"]
    rl = [e for e in events if e["wheel"] == "RL"]
    assert [e["magnitude"] for e in fl] == [16.0, 30.0] * 3 == [e["magnitude"] for e in rl]
    lags_s = (np.array([e["t_ns"] for e in rl]) - np.array([e["t_ns"] for e in fl])) / 1e9
    assert np.all((lags_s > VEHICLE.wheelbase_m / 25.0) & (lags_s < VEHICLE.wheelbase_m / 8.0))


def test_friction_change_rows_are_vehicle_wide_with_the_new_slope() -> None:
    run = _simulate("nodefl_friction_change")
    start = run.vehicle.start_time_ns
    events = run.truth_events.to_pylist()
    assert [(e["wheel"], (e["t_ns"] - start) / 1e9, e["magnitude"]) for e in events] == [
        ("", 80.0, 16.0),
        ("", 130.0, 8.0),
        ("", 200.0, 30.0),
    ]
    assert all(e["event"] == "friction_change" and e["t_detectable_ns"] is None for e in events)
    sig = run.truth_signals.to_pandas()
    for event in events:
        after = sig[sig["time_ns"] >= event["t_ns"]].iloc[0]
        assert after["FL_slip_slope"] == after["FR_slip_slope"] == event["magnitude"]


@pytest.mark.parametrize(
    "run_id", ["defl_RR_15pct_gradual", "defl_FL_RL_20pct_sudden", "diffusion_25pct_20min"]
)
def test_t_detectable_is_the_first_instant_the_truth_pressure_reaches_the_threshold(run_id: str) -> None:
    spec = _spec(run_id)
    run = _simulate(run_id)
    sig = run.truth_signals.to_pandas()
    events = run.truth_events.to_pylist()
    deflation = spec.deflations[0]
    wheels = [""] if len(deflation.wheels) == 4 else list(deflation.wheels)
    assert [e["wheel"] for e in events] == wheels
    for event in events:
        wheel = event["wheel"] or "FL"
        loss = 1.0 - sig[f"{wheel}_pressure_kpa"] / NOMINAL_PRESSURE_KPA
        first = sig["time_ns"][loss >= deflation.detectable_loss - 1e-9].iloc[0]
        assert event["t_detectable_ns"] == first
        assert event["t_ns"] == run.vehicle.start_time_ns + round(deflation.start_s * 1e9)
        assert event["magnitude"] == deflation.fraction
        assert loss.iloc[-1] == pytest.approx(deflation.fraction)
        assert (sig["time_ns"].iloc[-1] - first) / 1e9 >= AFTER_DETECTABLE_S - 0.01
    if len(deflation.wheels) == 4:
        assert deflation.detectable_loss == 0.25
        for wheel in WHEELS:
            np.testing.assert_array_equal(sig[f"{wheel}_pressure_kpa"], sig["FL_pressure_kpa"])


def test_no_deflation_runs_have_an_empty_events_table_of_the_contract_schema() -> None:
    run = _simulate("nodefl_spare_RR")
    assert run.truth_events.num_rows == 0
    assert run.truth_events.column_names == ["event", "wheel", "t_ns", "magnitude", "t_detectable_ns"]
    assert str(run.truth_events.schema.field("t_detectable_ns").type) == "int64"
    sig = run.truth_signals.to_pandas()
    model = tire_model.effective_rolling_radius_m(
        sig["RR_fz_n"].to_numpy(), sig["RR_pressure_kpa"].to_numpy(), TIRE
    )
    np.testing.assert_allclose(sig["RR_radius_m"], 0.975 * model, rtol=1e-12)  # the spare, from the start


def test_cornering_and_braking_runs_reach_their_accelerations() -> None:
    cornering = _simulate("nodefl_cornering").truth_signals.to_pandas()
    assert 4.0 <= cornering["ay_m_s2"].abs().max() <= 5.0
    braking = _simulate("nodefl_braking").truth_signals.to_pandas()
    assert braking["ax_m_s2"].min() < -7.5  # ABS-level stops
    assert (braking["speed_m_s"] < 0.05).any()
    for wheel in WHEELS:  # within the friction limit of asphalt even then
        assert (braking[f"{wheel}_fx_n"].abs() <= braking[f"{wheel}_fz_n"] * SURFACES["asphalt"].mu_max).all()


def test_a_load_in_the_boot_moves_the_static_load_rearwards() -> None:
    loaded = loaded_vehicle(VEHICLE, 250.0)
    before, after = static_loads_n(VEHICLE), static_loads_n(loaded)
    assert sum(after.values()) == pytest.approx((VEHICLE.mass_kg + 250.0) * G)
    assert after["RL"] - before["RL"] > 250.0 * G / 2.0  # the rear carries more than the added weight
    assert after["FL"] < before["FL"]


# --- the run list ---------------------------------------------------------------------------------


def test_every_wheel_loses_each_level_both_suddenly_and_gradually() -> None:
    single = [s for s in tpms_runs() if len(s.deflations) == 1 and len(s.deflations[0].wheels) == 1]
    levels = {(s.deflations[0].wheels[0], round(s.deflations[0].fraction * 100)) for s in single}
    assert levels == {(w, p) for w in WHEELS for p in (15, 20, 30)}
    for wheel in WHEELS:
        kinds = {s.deflations[0].kind for s in single if s.deflations[0].wheels == (wheel,)}
        assert kinds == {"sudden", "gradual"}
    pairs = {s.deflations[0].wheels for s in tpms_runs() if s.deflations and len(s.deflations[0].wheels) == 2}
    assert pairs == {("FL", "RL"), ("RL", "RR"), ("FR", "RL")}  # same side, same axle, diagonal
    for spec in tpms_runs():
        assert 120.0 <= spec.duration_s <= 25 * 60.0
        for deflation in spec.deflations:
            assert deflation.start_s >= 60.0
            assert spec.duration_s - deflation.detectable_s() >= 90.0
    assert {s.wheel_speed_rate_hz for s in tpms_runs()} == {50.0, 100.0}
    assert {s.formats.can for s in tpms_runs()} == {"blf", "asc"}
    assert {s.formats.nav for s in tpms_runs()} == {"mcap", "ros1"}


def test_full_appends_the_tpms_runs() -> None:
    full = get_campaign("full")
    road = [s.run_id for s in full.runs if isinstance(s, RoadRunSpec)]
    assert road == [s.run_id for s in tpms_runs()]
    first = full.runs.index(tpms_runs()[0])
    assert full.runs[first : first + len(road)] == tpms_runs()


# --- campaign.toml --------------------------------------------------------------------------------


def _document(campaign: Campaign, run_ids: tuple[str, ...]) -> dict:
    specs = tuple(s for s in tpms_runs() if s.run_id in run_ids)
    short = dataclasses.replace(campaign, runs=specs)
    entries = [road_run_entry(s, simulate_road_run(s, short, i, SEED), short) for i, s in enumerate(specs)]
    return tomllib.loads(tomli_w.dumps(campaign_document(short, SEED, entries)))


def test_campaign_toml_of_tpms_maps_the_production_car_and_passes_the_config_checks() -> None:
    document = _document(CAMPAIGN, ("nodefl_spare_RR", "nodefl_boot_load_250kg"))
    assert document["vehicle"]["driven_axle"] == "front"
    assert "daq" not in document
    channels = document["channels"]
    assert channels["FL.wheel_speed"] == {"channel": "WheelSpeeds.WS_FL", "scale": 1.0276423, "unit": "km/h"}
    assert channels["vehicle.yaw_rate"] == {"channel": "VehicleMotion.YawRate", "unit": "deg/s"}
    assert channels["vehicle.speed"]["channel"] == "/vbox/velocity/twist.linear.x"
    assert channels["vehicle.engine_speed"] == {"channel": "Engine.EngineSpeed", "unit": "rpm"}
    run = document["runs"][0]
    assert run["maneuver"] == "road" and run["pressure_kpa"] == NOMINAL_PRESSURE_KPA
    assert "vehicle.steer_angle" in run["roles"]
    config = parse_config(document)
    assert set(config.runs) == {"nodefl_spare_RR", "nodefl_boot_load_250kg"}


def test_road_runs_of_full_name_only_roles_of_its_channels() -> None:
    document = _document(get_campaign("full"), ("nodefl_spare_RR",))
    assert document["vehicle"]["driven_axle"] == "front"
    run = document["runs"][0]
    assert "vehicle.steer_angle" not in run["roles"]  # the instrumented car's is the DAQ's MSW
    assert document["channels"]["vehicle.engine_speed"] == {"channel": "Engine.EngineSpeed", "unit": "rpm"}
    parse_config(document)


# --- one short run written to files ---------------------------------------------------------------

SHORT = RoadRunSpec(
    "short_braking_50hz",
    "braking",
    60.0,
    deflations=(Deflation(("FR",), 0.2, 10.0, 8.0, "sudden"),),
    wheel_speed_rate_hz=50.0,
)


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> tuple[Path, object]:
    campaign = dataclasses.replace(CAMPAIGN, runs=(SHORT,))
    run = simulate_road_run(SHORT, campaign, 0, SEED)
    run_dir = tmp_path_factory.mktemp("road") / SHORT.run_id
    write_raw_files(run, run_dir)
    write_truth(run, NoiseModel({}, {}), run_dir / "truth")
    return run_dir, run


def _wheel_speed_frames(run_dir: Path) -> tuple[np.ndarray, dict[str, np.ndarray], set[str]]:
    db = cantools.database.load_file(run_dir / "vehicle.dbc")
    stamps, values, names = [], [], set()
    for frame in can.BLFReader(run_dir / "can.blf"):
        message = db.get_message_by_frame_id(frame.arbitration_id)
        names.add(message.name)
        if message.name == "WheelSpeeds":
            stamps.append(frame.timestamp)
            values.append(message.decode(frame.data, scaling=False))
    raw = {w: np.array([v[f"WS_{w}"] for v in values]) for w in WHEELS}
    return np.array(stamps), raw, names


def test_a_road_run_has_no_daq_file_and_its_truth(written) -> None:
    run_dir, _ = written
    files = sorted(str(p.relative_to(run_dir)) for p in run_dir.rglob("*") if p.is_file())
    assert files == [
        "can.blf",
        "nav.mcap",
        "truth/clock_offsets.json",
        "truth/events.parquet",
        "truth/revolutions.parquet",
        "truth/run.json",
        "truth/signals.parquet",
        "vehicle.dbc",
    ]
    signals = pq.read_table(run_dir / "truth/signals.parquet")
    assert np.all(np.diff(signals.column("time_ns").to_numpy()) == 10_000_000)  # 100 Hz
    for wheel in WHEELS:
        for name, unit in (
            ("pressure_kpa", "kPa"),
            ("radius_m", "m"),
            ("slip_slope", "1"),
            ("omega_rad_s", "rad/s"),
        ):
            assert signals.schema.field(f"{wheel}_{name}").metadata == {b"unit": unit.encode()}
    revs = pq.read_table(run_dir / "truth/revolutions.parquet").to_pandas()
    assert set(revs["wheel"]) == set(WHEELS)
    sig = signals.to_pandas()
    for wheel, group in revs.groupby("wheel"):
        # one revolution = 2 pi of the integrated wheel angle: its mean speed is 2 pi over its duration
        t_mid = (group["t_start_ns"] + group["t_end_ns"]) // 2
        mean_omega = 2 * np.pi / ((group["t_end_ns"] - group["t_start_ns"]) / 1e9)
        truth = np.interp(t_mid, sig["time_ns"], sig[f"{wheel}_omega_rad_s"])
        assert np.median(np.abs(mean_omega / truth - 1.0)) < 0.01


def test_blf_wheel_speeds_at_50_hz_are_the_period_mean_quantised_to_0_01_kmh(written) -> None:
    run_dir, run = written
    stamps, raw, names = _wheel_speed_frames(run_dir)
    assert names == {spec.name for spec in MESSAGES} - {"TPMS", "CCVS1"}  # an indirect-TPMS car
    assert len(stamps) == pytest.approx(SHORT.duration_s * 50.0, abs=1)
    start_s = run.vehicle.start_time_ns / 1e9
    nominal = start_s + 0.0011 + np.arange(len(stamps)) / 50.0
    jitter = stamps - nominal
    assert np.abs(jitter).max() <= 0.0003 + 1e-6 and jitter.std() > 0.0001  # +/- 0.3 ms
    sig = run.truth_signals.to_pandas()
    t_truth = (sig["time_ns"].to_numpy() - run.vehicle.start_time_ns) / 1e9
    t_frame = nominal - start_s
    to_kmh = VEHICLE.abs_nominal_radius_m * 3.6
    omega = sig["FR_omega_rad_s"].to_numpy()
    angle = np.concatenate([[0.0], np.cumsum(0.5 * (omega[1:] + omega[:-1]) / MODEL_RATE_HZ)])
    later = t_frame > 0.05
    period_mean = (np.interp(t_frame, t_truth, angle) - np.interp(t_frame - 0.02, t_truth, angle)) / 0.02
    logged = raw["FR"] * 0.01  # raw counts of 0.01 km/h
    residual = logged[later] - period_mean[later] * to_kmh
    assert abs(residual.mean()) < 0.01 and residual.std() < 0.1
    # while braking hard the mean over the last 20 ms is above the speed at the frame
    decel = np.interp(t_frame, t_truth, sig["ax_m_s2"].to_numpy()) < -5.0
    assert decel.sum() > 20
    instantaneous = logged - np.interp(t_frame, t_truth, omega) * to_kmh
    assert instantaneous[decel].mean() > 0.1 > abs(residual[decel[later]].mean())


def test_mcap_gps_speed_is_the_ground_speed(written) -> None:
    run_dir, run = written
    stamps, speed = [], []
    with (run_dir / "nav.mcap").open("rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        for _, _, message, decoded in reader.iter_decoded_messages(topics=["/vbox/velocity"]):
            stamps.append(message.log_time)
            speed.append(decoded.twist.linear.x)
    sig = run.truth_signals.to_pandas()
    offset_ns = round(run.clock_offsets_s["nav"] * 1e9)
    truth = np.interp(np.array(stamps) - offset_ns, sig["time_ns"], sig["speed_m_s"])
    error = np.array(speed) - truth
    assert len(speed) == pytest.approx(SHORT.duration_s * 100.0, abs=1)
    assert abs(error.mean()) < 0.005 and 0.01 < error.std() < 0.04  # 0.02 m/s GPS noise
