"""Physical sanity of the generator: tire relations, vehicle dynamics and the in-tire signals."""

from __future__ import annotations

import numpy as np
import pytest

from datasets import tire as tire_model
from datasets.campaigns import Campaign, RunSpec, get_campaign, uniform_pressure
from datasets.intelligent_tire import liner_accelerations, wrap_angle
from datasets.params import G, TireParams, VehicleParams
from datasets.simulate import band_power, calibrate_noise, simulate_run
from datasets.vehicle_dynamics import static_loads_n

TIRE = TireParams()
VEHICLE = VehicleParams()


@pytest.fixture(scope="module")
def campaign() -> Campaign:
    return get_campaign("smoke")


@pytest.fixture(scope="module")
def noise(campaign: Campaign):
    return calibrate_noise(campaign, seed=3)


def _simulate(campaign: Campaign, noise, spec: RunSpec, index: int = 0):
    return simulate_run(spec, campaign, index, noise, seed=3)


def test_vertical_stiffness_follows_rhyne_relation():
    pressure = np.array([172.4, 206.8, 241.3])
    expected_kg_mm = 0.00028 * pressure * np.sqrt(146.0 * 634.5) + 3.45
    np.testing.assert_allclose(tire_model.vertical_stiffness_n_m(pressure, TIRE), expected_kg_mm * G * 1000)
    assert np.all(np.diff(tire_model.effective_rolling_radius_m(4000.0, pressure, TIRE)) > 0)


def test_contact_length_grows_with_load_and_shrinks_with_pressure():
    loads = np.linspace(2000, 6500, 10)
    for pressure in (172.4, 206.8, 241.3):
        assert np.all(np.diff(tire_model.contact_length_m(loads, pressure, TIRE)) > 0)
    by_pressure = tire_model.contact_length_m(4000.0, np.array([172.4, 206.8, 241.3]), TIRE)
    assert np.all(np.diff(by_pressure) < 0)


def test_contact_angle_is_20_to_25_deg_at_typical_front_loads():
    front = static_loads_n(VEHICLE)["FR"]
    for load in (front, front * 1.1):
        angle = np.degrees(tire_model.contact_length_m(load, 206.8, TIRE) / TIRE.nominal_radius_m)
        assert 20.0 <= angle <= 25.0


def test_mode_frequencies_rise_with_pressure_and_speed():
    by_pressure = tire_model.mode_frequencies_hz(np.array([172.4, 206.8, 241.3]), 13.4, TIRE)
    assert np.all(np.diff(by_pressure[0]) > 1.0)  # Hz apart: separable in a few seconds of data
    by_speed = tire_model.mode_frequencies_hz(206.8, np.array([5.0, 15.0, 25.0]), TIRE)
    assert np.all(np.diff(by_speed, axis=1) > 0)
    assert 20.0 < by_pressure[0, 1] < 100.0 < by_pressure[-1, 1]


def test_lateral_force_opposes_slip_angle_and_saturates():
    alpha = np.radians(np.array([-8.0, -1.0, 0.0, 1.0, 8.0]))
    fy = tire_model.lateral_force_n(alpha, 4000.0, 206.8, TIRE)
    assert fy[0] > fy[1] > fy[2] == 0.0 > fy[3] > fy[4]
    assert abs(fy[4]) < TIRE.friction_coeff * 4000.0 * 1.001


def test_weight_is_carried_by_the_four_wheels(campaign, noise):
    run = _simulate(
        campaign,
        noise,
        RunSpec("sine", "sine_steer", 30.0, 6.0, 1000.0, steer_freq_hz=0.5, lateral_g=0.3, road_class="B"),
    )
    sig = run.truth_signals.to_pandas()
    total = sig[[f"{w}_fz_n" for w in ("FL", "FR", "RL", "RR")]].sum(axis=1)
    weight = VEHICLE.mass_kg * G
    assert abs(total.mean() / weight - 1.0) < 0.005
    parked = _simulate(campaign, noise, RunSpec("parked", "standstill", 0.0, 1.0, 1000.0)).truth_signals
    parked_total = sum(parked.column(f"{w}_fz_n").to_numpy() for w in ("FL", "FR", "RL", "RR"))
    np.testing.assert_allclose(parked_total, weight, rtol=1e-9)


def test_outer_wheels_gain_load_in_a_turn(campaign, noise):
    run = _simulate(campaign, noise, RunSpec("turn", "steady_state", 25.0, 8.0, 1000.0, lateral_g=0.4))
    sig = run.truth_signals.to_pandas()
    steady = sig.iloc[5000:]
    assert steady.ay_m_s2.mean() > 0.3 * G  # a left turn
    static = static_loads_n(VEHICLE)
    assert steady.FR_fz_n.mean() > static["FR"] + 300  # right = outer side
    assert steady.FL_fz_n.mean() < static["FL"] - 300
    assert steady.RR_fz_n.mean() > steady.RL_fz_n.mean() + 300
    assert steady.FR_fy_n.mean() > 0 and steady.RL_fy_n.mean() > 0  # forces toward the centre (left)


def test_braking_moves_load_forward_and_gives_negative_fx(campaign, noise):
    run = _simulate(campaign, noise, RunSpec("brake", "braking", 30.0, 4.0, 1000.0, decel_g=0.6))
    revs = run.truth_revolutions.to_pandas()
    sig = run.truth_signals.to_pandas()
    braking = sig.iloc[2600:3200]
    static = static_loads_n(VEHICLE)
    assert braking.FR_fz_n.mean() > static["FR"] + 400
    assert braking.RL_fz_n.mean() < static["RL"] - 400
    late = revs[revs.t_start_ns > run.daq.start_time_ns + 2_500_000_000]
    assert len(late) > 5 and (late.fx_n < -500).all()


def test_sawtooth_encoder_gives_speed_over_radius(campaign, noise):
    run = _simulate(campaign, noise, RunSpec("enc", "straight", 30.0, 3.0, 5000.0))
    channels = {c.name: c.values for c in run.daq.channels}
    fs = run.daq.sample_rate_hz
    for wheel in ("FR", "RL"):
        saw = channels[f"{wheel}_Enc"]
        resets = np.flatnonzero(np.diff(saw) < -2.5)  # the output falls from 5 V to 0 once per turn
        period_s = np.diff(resets) / fs
        omega = 2 * np.pi / np.median(period_s)
        revs = run.truth_revolutions.to_pandas()
        revs = revs[revs.wheel == wheel]
        expected = np.median(revs.speed_m_s / revs.radius_eff_m)
        assert omega == pytest.approx(expected, rel=0.005)
        assert len(resets) - 1 == pytest.approx(len(revs), abs=1)


def test_underinflated_tire_spins_faster(campaign, noise):
    spec = RunSpec(
        "low", "straight", 30.0, 3.0, 1000.0, pressure_psi={"FL": 30.0, "FR": 22.5, "RL": 30.0, "RR": 30.0}
    )
    sig = _simulate(campaign, noise, spec).truth_signals.to_pandas()
    ratio = (sig.FR_omega_rad_s / sig.FL_omega_rad_s).iloc[500:].median()
    assert 1.002 < ratio < 1.01  # indirect TPMS see a few tenths of a percent (seed 000)


def test_radial_peaks_follow_longitudinal_force():
    theta = np.linspace(-0.6, 0.6, 20001)
    n = theta.size

    def peaks(fx: float) -> tuple[float, float]:
        acc = liner_accelerations(
            theta,
            np.full(n, 40.0),
            np.zeros(n),
            np.full(n, 0.12),
            np.full(n, 4000.0),
            np.full(n, fx),
            np.zeros(n),
            np.zeros(n),
            np.zeros(n),
            np.zeros(n),
            0.316,
            TIRE,
        )
        s = 0.316 * wrap_angle(theta)
        radial = acc["radial"]
        return radial[s < -0.06].max(), radial[s > 0.06].max()

    lead, trail = peaks(0.0)
    assert lead == pytest.approx(trail, rel=1e-3)
    lead, trail = peaks(-1500.0)  # braking: peak 2 larger
    assert trail > lead * 1.2
    lead, trail = peaks(1500.0)  # driving: peak 1 larger
    assert lead > trail * 1.2


def test_lateral_signal_in_the_patch_is_the_parabola_curvature():
    theta = np.linspace(-0.05, 0.05, 2001)
    n = theta.size
    fy = 2500.0
    omega, radius = 40.0, 0.316
    acc = liner_accelerations(
        theta,
        np.full(n, omega),
        np.zeros(n),
        np.full(n, 0.12),
        np.full(n, 4000.0),
        np.zeros(n),
        np.full(n, fy),
        np.zeros(n),
        np.zeros(n),
        np.zeros(n),
        radius,
        TIRE,
    )
    centre = acc["lat"][n // 2]
    expected = 2.0 * (-fy / (2.0 * TIRE.bending_stiffness_n_m)) * (omega * radius) ** 2
    assert centre == pytest.approx(expected, rel=0.05)
    assert centre < 0  # a2 is proportional to -Fy (seed 001 eq. 12)


def test_snr_at_10_mph_matches_the_thesis(campaign, noise):
    moving = _simulate(campaign, noise, RunSpec("snr", "straight", 10.0, 6.0, 5000.0))
    parked = _simulate(campaign, noise, RunSpec("noise", "standstill", 0.0, 6.0, 5000.0))
    fs = 5000.0
    for run_ch, noise_ch in ((moving.daq.channels, parked.daq.channels),):
        moving_map = {c.name: c.values for c in run_ch}
        noise_map = {c.name: c.values for c in noise_ch}
        for wheel, axis, name in (
            ("FR", "radial", "FR_Acc_Z"),
            ("FR", "circ", "FR_Acc_X"),
            ("FR", "lat", "FR_Acc_Y"),
            ("RL", "radial", "RL_Acc_Z"),
        ):
            snr = 10 * np.log10(band_power(moving_map[name], fs) / band_power(noise_map[name], fs))
            published = campaign.sensors.snr_db_10mph[wheel][axis]
            assert snr == pytest.approx(published, abs=2.0), (name, snr)


def test_pressure_runs_share_speed_but_not_contact_length(campaign, noise):
    lengths = []
    for i, psi in enumerate((25.0, 30.0, 35.0)):
        spec = RunSpec(f"p{psi}", "straight", 30.0, 3.0, 1000.0, pressure_psi=uniform_pressure(psi))
        revs = _simulate(campaign, noise, spec, index=i).truth_revolutions.to_pandas()
        lengths.append(revs[revs.wheel == "FR"].contact_length_m.median())
    assert lengths[0] > lengths[1] > lengths[2]
