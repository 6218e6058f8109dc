"""Lateral features: filters, patch statistics and the tread deflection model (seed 001 3.5.3-3.5.5).

Hand-made signals check exactness and edge cases; the demo campaign checks the correlation with
the true lateral force, first from the true revolution bounds and edges, then through the whole chain
(encoder -> revolutions -> contact edges -> lateral features).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from features import lateral
from features.model import Revolutions
from pipeline.roles_io import load_wheel

RADIUS_M = 0.316
MPH = 0.44704  # m/s


# ------------------------------------------------------------------------------------------
# a synthetic liner: a parabola deflection in each patch, blended C2-smoothly to zero outside


def _window(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """1 -> 0 over xi in [0, 1] (quintic smoothstep) and its first two derivatives."""
    xi = np.clip(xi, 0.0, 1.0)
    w = 1 - (10 * xi**3 - 15 * xi**4 + 6 * xi**5)
    w1 = -(30 * xi**2 - 60 * xi**3 + 30 * xi**4)
    w2 = -(60 * xi - 180 * xi**2 + 120 * xi**3)
    return w, w1, w2


def synth_liner(
    a2: float,
    a1: float,
    a0: float,
    fs: float,
    speed: float,
    *,
    length: float = 0.10,
    radius: float = RADIUS_M,
    blend: float = 0.4,
    duration: float = 3.0,
    dc: float = 0.0,
    hum: float = 0.0,
    mains: float = 60.0,
    phase: float = 0.3,
):
    """Lateral acceleration d2y/dt2 (m/s^2) of a liner point rolling at ``speed`` through patches.

    In each patch (|x| <= length / 2, x along the travel) the deflection is ``a2 x^2 + a1 x + a0``;
    over ``blend * length`` outside it the deflection fades to the undeformed liner (0). Returns
    (lat, lead, trail, omega) with the true edges as fractional sample indices.
    """
    n = int(duration * fs)
    t = np.arange(n) / fs
    circ = 2 * np.pi * radius
    h, d = length / 2, blend * length
    x = np.mod(speed * t + phase * circ, circ) - circ / 2
    p, p1, p2 = a2 * x * x + a1 * x + a0, 2 * a2 * x + a1, np.full_like(x, 2 * a2)
    ax, sg = np.abs(x), np.sign(x)
    w, w1, w2 = _window((ax - h) / d)
    y2 = np.where(ax <= h, p2, p2 * w + 2 * p1 * w1 * sg / d + p * w2 / d**2)
    y2 = np.where(ax > h + d, 0.0, y2)
    lat = speed**2 * y2 + dc + hum * np.sin(2 * np.pi * mains * t + 0.7)
    m = np.arange(-1, int(speed * duration / circ) + 2)
    tc = (circ / 2 + m * circ - phase * circ) / speed
    lead, trail = (tc - h / speed) * fs, (tc + h / speed) * fs
    keep = (trail > 0) & (lead < n - 1)
    return lat, lead[keep], trail[keep], speed / radius


def _rel_err(values: np.ndarray, truth: float) -> np.ndarray:
    values = values[np.isfinite(values)]
    assert values.size > 0
    return np.abs(values / truth - 1.0)


# ------------------------------------------------------------------------------------------
# filters


def test_lowpass_is_zero_phase_and_attenuates():
    fs = 5000.0
    t = np.arange(int(2 * fs)) / fs
    slow, fast = np.sin(2 * np.pi * 20 * t), np.sin(2 * np.pi * 800 * t)
    out = lateral.lowpass(slow + fast, fs, 200.0)
    core = slice(1000, -1000)
    assert np.max(np.abs(out[core] - slow[core])) < 0.01  # 20 Hz kept in phase, 800 Hz gone
    pulse = np.zeros(2001)
    pulse[1000] = 1.0
    assert np.argmax(lateral.lowpass(pulse, fs, 200.0)) == 1000  # no delay


@pytest.mark.parametrize("cutoff", [500.0, 600.0, None])
def test_lowpass_at_or_above_nyquist_is_identity(cutoff):
    x = np.random.default_rng(1).normal(size=500)
    np.testing.assert_array_equal(lateral.lowpass(x, 1000.0, cutoff), x)


def test_filters_keep_nan_samples_local():
    fs = 1000.0
    x = np.sin(2 * np.pi * 5 * np.arange(3000) / fs)
    x[1500] = np.nan
    out = lateral.lowpass(x, fs, 200.0)
    assert np.isnan(out[1500]) and np.isfinite(np.delete(out, 1500)).all()
    assert np.isfinite(np.delete(lateral.bandpass(x, fs, (2.0, 200.0)), 1500)).all()


def test_bandpass_removes_offset_and_rejects_bad_bands():
    fs = 5000.0
    t = np.arange(int(4 * fs)) / fs
    x = 7.0 + np.sin(2 * np.pi * 100 * t)
    out = lateral.bandpass(x, fs, (2.0, 1000.0))
    core = slice(5000, -5000)
    assert abs(out[core].mean()) < 0.01
    assert np.max(np.abs(out[core] - (x[core] - 7.0))) < 0.02
    with pytest.raises(ValueError):
        lateral.bandpass(x, fs, (2600.0, None))
    with pytest.raises(ValueError):
        lateral.bandpass(x, fs, (100.0, 50.0))
    # the low-pass side above Nyquist is skipped, not an error
    np.testing.assert_allclose(lateral.bandpass(x, 1000.0, (None, 1000.0)), x)


@pytest.mark.parametrize("mains", [50.0, 60.0])
def test_remove_mains_fits_the_hum_outside_the_patches(mains):
    fs = 5000.0
    lat, lead, trail, _ = synth_liner(-0.4, 0.02, 0.002, fs, 30 * MPH)
    clean = lat.copy()
    noisy = lat + 2.0 * np.sin(2 * np.pi * mains * np.arange(len(lat)) / fs + 0.4)
    noisy += 0.5 * np.sin(2 * np.pi * 3 * mains * np.arange(len(lat)) / fs)
    span = trail - lead
    mask = np.zeros(len(lat), bool)
    for lo, hi in zip(lead - span, trail + span, strict=True):  # test helper, not the hot path
        mask[max(int(lo), 0) : max(int(hi) + 1, 0)] = True
    out = lateral.remove_mains(noisy, fs, mains, exclude=mask)
    assert np.max(np.abs(out - clean)) < 0.05  # hum of 2 m/s^2 removed, patches untouched
    # without the mask the patch train biases the fit
    assert np.max(np.abs(lateral.remove_mains(noisy, fs, mains) - clean)) > 0.2


# ------------------------------------------------------------------------------------------
# lateral_statistics


def _revs(start, end) -> Revolutions:
    start = np.asarray(start, float)
    return Revolutions(start, np.asarray(end, float), np.zeros(len(start), bool), "test")


def test_window_statistics_integrate_the_interpolant_exactly():
    x = np.arange(100, dtype=float)  # a ramp: its linear interpolant is s itself
    a = np.array([2.25, 10.0, 40.7])
    b = np.array([7.5, 10.5, 90.1])
    stats = lateral.lateral_statistics(x, _revs(a, b), a, b, 1000.0, cutoff_hz=None, edge_trim=0.0)
    np.testing.assert_allclose(stats["lat_mean_rev"], (a + b) / 2, rtol=1e-12)
    np.testing.assert_allclose(stats["lat_mean_cp"], (a + b) / 2, rtol=1e-12)
    rms = np.sqrt((b**3 - a**3) / (3 * (b - a)))
    np.testing.assert_allclose(stats["lat_rms_rev"], rms, rtol=1e-12)
    np.testing.assert_allclose(stats["lat_rms_cp"], rms, rtol=1e-12)


def test_patch_window_trims_the_edges():
    x = np.full(200, 1.0)
    x[50:90] = -4.0  # the patch plateau
    x[50:53] = 30.0  # entry transient
    x[87:90] = -30.0  # exit transient
    lead, trail = np.array([50.0]), np.array([89.0])
    stats = lateral.lateral_statistics(x, _revs([0.0], [199.0]), lead, trail, 1000.0, cutoff_hz=None)
    assert stats["lat_mean_cp"][0] == pytest.approx(-4.0)
    assert stats["lat_rms_cp"][0] == pytest.approx(4.0)
    plain = lateral.lateral_statistics(x, _revs([0.0], [199.0]), lead, trail, 1000.0, None, edge_trim=0.0)
    assert plain["lat_mean_cp"][0] != pytest.approx(-4.0, abs=0.5)
    with pytest.raises(ValueError):
        lateral.lateral_statistics(x, _revs([0.0], [199.0]), lead, trail, 1000.0, edge_trim=0.5)


def test_statistics_missing_and_invalid_windows_are_nan():
    x = np.random.default_rng(2).normal(size=1000)
    revs = _revs([0.0, 200.0, 400.0, 600.0], [200.0, 400.0, 600.0, 1200.0])  # the last leaves the record
    lead = np.array([50.0, np.nan, 480.0, 650.0])
    trail = np.array([80.0, 290.0, 470.0, 690.0])  # rev 2: trail before lead
    stats = lateral.lateral_statistics(x, revs, lead, trail, 1000.0)
    assert np.isfinite(stats["lat_mean_rev"][:3]).all() and np.isnan(stats["lat_mean_rev"][3])
    assert np.isnan(stats["lat_rms_rev"][3])
    assert np.isfinite(stats["lat_mean_cp"][[0, 3]]).all()
    assert np.isnan(stats["lat_mean_cp"][[1, 2]]).all() and np.isnan(stats["lat_rms_cp"][[1, 2]]).all()


def test_statistics_nan_samples_poison_only_their_windows():
    x = np.random.default_rng(3).normal(size=1000)
    x[250] = np.nan
    revs = _revs([0.0, 200.0, 400.0], [200.0, 400.0, 600.0])
    stats = lateral.lateral_statistics(
        x, revs, np.array([50.0, 240.0, 450.0]), np.array([80.0, 270.0, 480.0]), 1000.0
    )
    assert np.isnan(stats["lat_mean_rev"][1]) and np.isnan(stats["lat_mean_cp"][1])
    assert (
        np.isfinite(stats["lat_mean_rev"][[0, 2]]).all() and np.isfinite(stats["lat_mean_cp"][[0, 2]]).all()
    )


def test_patch_mean_reads_the_curvature_plateau():
    # the plateau of d2y/dt2 = 2 a2 V^2 at 5 kHz, 30 mph
    fs, speed, a2 = 5000.0, 30 * MPH, -0.4
    lat, lead, trail, omega = synth_liner(a2, 0.02, 0.002, fs, speed)
    plateau = 2 * a2 * speed**2
    period = 2 * np.pi / omega * fs
    centre = (lead + trail) / 2
    revs = _revs(centre - period / 2, centre + period / 2)
    exact = lateral.lateral_statistics(lat, revs, lead, trail, fs, cutoff_hz=None)
    assert np.isfinite(exact["lat_mean_cp"]).sum() >= 15
    assert np.max(_rel_err(exact["lat_mean_cp"], plateau)) < 0.005
    # the thesis' 200 Hz low-pass smears the entry / exit transients ~2 ms into the patch
    smeared = lateral.lateral_statistics(lat, revs, lead, trail, fs)
    assert np.max(_rel_err(smeared["lat_mean_cp"], plateau)) < 0.2
    # the whole revolution averages the patch train to ~0 (d2y/dt2 of a periodic y)
    assert np.nanmax(np.abs(smeared["lat_mean_rev"])) < 0.01 * abs(plateau)


# ------------------------------------------------------------------------------------------
# deflection_fit


@pytest.mark.parametrize(
    ("fs", "mph"), [(5000.0, 30), (5000.0, 10), (5000.0, 60), (1000.0, 10), (1000.0, 30)]
)
def test_deflection_recovers_the_curvature_despite_offset_and_hum(fs, mph):
    speed, a2 = mph * MPH, -0.4
    lat, lead, trail, omega = synth_liner(a2, 0.02, 0.002, fs, speed, dc=5.0, hum=0.3)
    fit = lateral.deflection_fit(lat, lead, trail, omega, RADIUS_M, fs)
    err = _rel_err(fit["defl_a2"], a2)
    assert err.size >= 6
    assert np.max(err) < (0.03 if fs >= 5000 else 0.05), np.max(err)


def test_deflection_recovers_slope_and_offset_from_the_entry():
    # integration from an undeformed liner ahead of the patch (lead-in longer than the transition)
    fs, speed = 5000.0, 30 * MPH
    a2, a1, a0 = -0.4, 0.02, 0.002
    lat, lead, trail, omega = synth_liner(a2, a1, a0, fs, speed, blend=0.4, dc=5.0, hum=0.3)
    fit = lateral.deflection_fit(lat, lead, trail, omega, RADIUS_M, fs, lead_in_fraction=0.5)
    assert np.max(_rel_err(fit["defl_a2"], a2)) < 0.02
    for key, truth in (("defl_a1", a1), ("defl_a0", a0)):
        err = _rel_err(fit[key], truth)
        assert np.median(err) < 0.05 and np.max(err) < 0.15, (key, np.median(err), np.max(err))


def test_deflection_without_lead_in_returns_the_edge_referenced_parabola():
    # integrating from rest at the leading edge gives y = a2 (x + L/2)^2: a1 = a2 L, a0 = a2 L^2 / 4
    fs, speed, a2, length = 5000.0, 30 * MPH, -0.4, 0.1
    lat, lead, trail, omega = synth_liner(a2, 0.02, 0.002, fs, speed, length=length)
    fit = lateral.deflection_fit(lat, lead, trail, omega, RADIUS_M, fs, lead_in_fraction=0.0)
    ok = np.isfinite(fit["defl_a2"])
    np.testing.assert_allclose(fit["defl_a1"][ok], fit["defl_a2"][ok] * length, rtol=0.02)
    np.testing.assert_allclose(fit["defl_a0"][ok], fit["defl_a2"][ok] * length**2 / 4, rtol=0.02)


@pytest.mark.parametrize("mains", [50.0, 60.0])
def test_deflection_mains_removal(mains):
    # 10 mph: a weak plateau (16 m/s^2) against a strong hum (3 m/s^2)
    fs, speed, a2 = 5000.0, 10 * MPH, -0.4
    lat, lead, trail, omega = synth_liner(
        a2, 0.02, 0.002, fs, speed, dc=5.0, hum=3.0, mains=mains, duration=6.0
    )
    raw = lateral.deflection_fit(lat, lead, trail, omega, RADIUS_M, fs)
    cleaned = lateral.deflection_fit(lat, lead, trail, omega, RADIUS_M, fs, mains_hz=mains)
    assert np.max(_rel_err(raw["defl_a2"], a2)) > 0.05  # the hum matters here
    assert np.max(_rel_err(cleaned["defl_a2"], a2)) < 0.01


def test_deflection_sign_follows_the_curvature():
    fs, speed = 5000.0, 30 * MPH
    for a2 in (-0.5, -0.1, 0.1, 0.5):
        lat, lead, trail, omega = synth_liner(a2, 0.0, 0.0, fs, speed)
        fit = lateral.deflection_fit(lat, lead, trail, omega, RADIUS_M, fs)
        assert np.all(np.sign(fit["defl_a2"][np.isfinite(fit["defl_a2"])]) == np.sign(a2))


def test_very_short_patches_at_1khz_60mph():
    # a 10 cm patch at 60 mph lasts 3.7 ms: 3-4 samples at 1 kHz
    fs, speed, a2 = 1000.0, 60 * MPH, -0.4
    lat, lead, trail, omega = synth_liner(a2, 0.02, 0.002, fs, speed, duration=4.0)
    assert np.max(trail - lead) < 4.0
    fit = lateral.deflection_fit(lat, lead, trail, omega, RADIUS_M, fs)
    a2_fit = fit["defl_a2"][np.isfinite(fit["defl_a2"])]
    assert a2_fit.size >= len(lead) - 2  # only the patches cut by the record ends are NaN
    assert np.all(a2_fit < 0)
    assert np.median(np.abs(a2_fit / a2 - 1)) < 0.10
    period = 2 * np.pi / omega * fs
    centre = (lead + trail) / 2
    stats = lateral.lateral_statistics(lat, _revs(centre - period / 2, centre + period / 2), lead, trail, fs)
    assert np.isfinite(stats["lat_mean_cp"][1:-1]).all() and np.all(stats["lat_mean_cp"][1:-1] < 0)


def test_deflection_missing_and_degenerate_patches_are_nan():
    fs = 1000.0
    lat = np.random.default_rng(4).normal(size=2000)
    lead = np.array([100.0, np.nan, 500.0, 700.0, 900.2, 1995.0, 0.5, 1200.0])
    trail = np.array([107.0, 307.0, 495.0, 707.0, 900.9, 2005.0, 7.5, 1207.0])
    omega = np.array([40.0, 40.0, 40.0, np.nan, 40.0, 40.0, 40.0, 40.0])
    fit = lateral.deflection_fit(lat, lead, trail, omega, RADIUS_M, fs)
    finite = np.isfinite(fit["defl_a2"])
    # 0 and 7 fine; NaN edge, trail before lead, NaN omega, < 3 nodes, past the record end,
    # lead-in before the record start
    np.testing.assert_array_equal(finite, [True, False, False, False, False, False, False, True])
    for key in ("defl_a1", "defl_a0"):
        np.testing.assert_array_equal(np.isfinite(fit[key]), finite)
    empty = lateral.deflection_fit(lat, np.array([]), np.array([]), np.array([]), RADIUS_M, fs)
    assert all(v.shape == (0,) for v in empty.values())


def test_deflection_nan_samples_poison_only_their_patch():
    fs, speed, a2 = 5000.0, 30 * MPH, -0.4
    lat, lead, trail, omega = synth_liner(a2, 0.0, 0.0, fs, speed)
    clean = lateral.deflection_fit(lat, lead, trail, omega, RADIUS_M, fs)
    lat[int((lead[5] + trail[5]) / 2)] = np.nan
    for mains in (None, 60.0):
        fit = lateral.deflection_fit(lat, lead, trail, omega, RADIUS_M, fs, mains_hz=mains)
        assert np.isnan(fit["defl_a2"][5])
        others = np.isfinite(clean["defl_a2"]) & (np.arange(len(lead)) != 5)
        np.testing.assert_allclose(fit["defl_a2"][others], clean["defl_a2"][others], rtol=0.01)


def test_deflection_accepts_a_scalar_omega_and_units_scale():
    # the same signal with twice the radius: x doubles, so a2 / 4, a1 / 2, a0 unchanged
    fs, speed = 5000.0, 30 * MPH
    lat, lead, trail, omega = synth_liner(-0.4, 0.02, 0.002, fs, speed)
    one = lateral.deflection_fit(lat, lead, trail, omega, RADIUS_M, fs)
    two = lateral.deflection_fit(lat, lead, trail, omega, 2 * RADIUS_M, fs)
    ok = np.isfinite(one["defl_a2"])
    np.testing.assert_allclose(two["defl_a2"][ok], one["defl_a2"][ok] / 4, rtol=1e-9)
    np.testing.assert_allclose(two["defl_a1"][ok], one["defl_a1"][ok] / 2, rtol=1e-9)
    np.testing.assert_allclose(two["defl_a0"][ok], one["defl_a0"][ok], rtol=1e-9)


# ------------------------------------------------------------------------------------------
# the demo campaign against its ground truth


def _truth_inputs(campaign, run: str, wheel: str):
    """Signals and the TRUE revolution bounds / edges as fractional sample indices."""
    signals = load_wheel(campaign.run(run), wheel)
    truth_dir = Path(campaign.logdir) / run / "truth"
    truth = pd.read_parquet(truth_dir / "revolutions.parquet")
    truth = truth[truth.wheel == wheel].reset_index(drop=True)
    shift = 0
    if signals.relative_time:  # the DAQ counts from its first sample, the truth in Unix ns
        shift = int(pd.read_parquet(truth_dir / "signals.parquet", columns=["time_ns"]).time_ns.iloc[0])
    fs, t0 = signals.sample_rate_hz, int(signals.time_ns[0])

    def index(column: str) -> np.ndarray:
        return (truth[column].to_numpy() - shift - t0) * fs / 1e9

    revs = Revolutions(index("t_start_ns"), index("t_end_ns"), np.zeros(len(truth), bool), "truth")
    return signals, truth, revs, index("t_lead_ns"), index("t_trail_ns")


def _r2_slope(feature: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    ok = np.isfinite(feature) & np.isfinite(target)
    assert ok.sum() >= 20
    slope = np.polyfit(target[ok], feature[ok], 1)[0]
    return float(np.corrcoef(feature[ok], target[ok])[0, 1] ** 2), float(slope)


@pytest.fixture(scope="module")
def truth_features(demo_campaign):
    runs = [
        "sine_low_25mph",
        "sine_med_30mph",
        "lane_change_45mph",
        "lane_change_45mph_1k",
        "steady_state_25mph",
    ]
    out = {}
    for run in runs:
        for wheel in ("FR", "RL"):
            signals, truth, revs, lead, trail = _truth_inputs(demo_campaign, run, wheel)
            fs = signals.sample_rate_hz
            feats = lateral.lateral_statistics(signals.lat, revs, lead, trail, fs)
            feats |= lateral.deflection_fit(
                signals.lat, lead, trail, truth.omega_rad_s.to_numpy(), RADIUS_M, fs
            )
            out[run, wheel] = (feats, truth.fy_n.to_numpy())
    return out


@pytest.mark.parametrize("wheel", ["FR", "RL"])
@pytest.mark.parametrize("run", ["sine_low_25mph", "sine_med_30mph"])
@pytest.mark.parametrize("feature", ["defl_a2", "lat_mean_cp"])
def test_sine_steer_features_track_the_lateral_force(truth_features, run, wheel, feature):
    feats, fy = truth_features[run, wheel]
    r2, slope = _r2_slope(feats[feature], fy)
    assert slope < 0  # curvature alpha = -Fy / (2 C_bend); in-patch plateau 2 alpha V^2
    assert r2 >= 0.95, r2


@pytest.mark.parametrize("wheel", ["FR", "RL"])
@pytest.mark.parametrize("run", ["lane_change_45mph", "lane_change_45mph_1k", "steady_state_25mph"])
def test_other_cornering_runs(truth_features, run, wheel):
    feats, fy = truth_features[run, wheel]
    r2_a2, slope_a2 = _r2_slope(feats["defl_a2"], fy)
    r2_cp, slope_cp = _r2_slope(feats["lat_mean_cp"], fy)
    assert slope_a2 < 0 and slope_cp < 0
    assert r2_a2 >= 0.95, r2_a2
    assert r2_cp >= 0.85, r2_cp  # 1 kHz, 45 mph: ~5 samples per patch, ~3 in its centre


@pytest.mark.parametrize("wheel", ["FR", "RL"])
@pytest.mark.parametrize("run", ["sine_low_25mph", "sine_med_30mph"])
def test_patch_offset_and_revolution_mean(truth_features, run, wheel):
    feats, fy = truth_features[run, wheel]
    # a0 ~ gamma = Fy / c_lat: the patch shifts toward the force
    r2_a0, slope_a0 = _r2_slope(feats["defl_a0"], fy)
    assert slope_a0 > 0 and r2_a0 >= 0.9, r2_a0
    # the whole-revolution mean follows the vehicle-frame lateral acceleration (seed 001 3.5.4)
    r2_rev, slope_rev = _r2_slope(feats["lat_mean_rev"], fy)
    assert slope_rev > 0 and r2_rev >= 0.75, r2_rev


def test_straight_running_curvature_is_steady(demo_campaign, truth_features):
    # no steering: defl_a2 scatters far less than its swing in the sine steer at a similar speed
    signals, truth, _, lead, trail = _truth_inputs(demo_campaign, "straight_30mph_30psi", "FR")
    straight = lateral.deflection_fit(
        signals.lat, lead, trail, truth.omega_rad_s.to_numpy(), RADIUS_M, signals.sample_rate_hz
    )["defl_a2"]
    sine = truth_features["sine_med_30mph", "FR"][0]["defl_a2"]
    assert np.nanstd(straight) < 0.2 * np.nanstd(sine)


def _match(detected_start: np.ndarray, true_start: np.ndarray, period: np.ndarray) -> np.ndarray:
    """Index of the true revolution starting nearest each detected one, -1 when none is close."""
    j = np.clip(np.searchsorted(true_start, detected_start), 1, len(true_start) - 1)
    nearer = np.where(
        np.abs(true_start[j - 1] - detected_start) < np.abs(true_start[j] - detected_start), j - 1, j
    )
    return np.where(np.abs(true_start[nearer] - detected_start) < 0.25 * period, nearer, -1)


@pytest.mark.parametrize("wheel", ["FR", "RL"])
@pytest.mark.parametrize("run", ["sine_low_25mph", "sine_med_30mph"])
def test_full_chain_from_the_encoder(demo_campaign, run, wheel):
    revolutions = pytest.importorskip("features.revolutions")
    contact = pytest.importorskip("features.contact")
    if not hasattr(revolutions, "revolutions_from_sawtooth") or not hasattr(contact, "contact_edges"):
        pytest.skip("revolutions / contact edges not available")
    signals, truth, true_revs, _, _ = _truth_inputs(demo_campaign, run, wheel)
    fs = signals.sample_rate_hz
    revs = revolutions.revolutions_from_sawtooth(
        signals.encoder, float(signals.encoder_options.get("full_scale", 5.0))
    )
    omega = revolutions.angular_speed(revs, fs)
    edges = contact.contact_edges(signals.radial, signals.circ, revs, fs, omega, RADIUS_M)
    feats = lateral.lateral_statistics(signals.lat, revs, edges.lead, edges.trail, fs)
    feats |= lateral.deflection_fit(signals.lat, edges.lead, edges.trail, omega, RADIUS_M, fs)
    match = _match(np.asarray(revs.start), true_revs.start, np.asarray(revs.end) - np.asarray(revs.start))
    assert (match >= 0).mean() > 0.9
    fy = np.where(match >= 0, truth.fy_n.to_numpy()[np.maximum(match, 0)], np.nan)
    for feature in ("defl_a2", "lat_mean_cp"):
        r2, slope = _r2_slope(feats[feature], fy)
        assert slope < 0 and r2 >= 0.95, (feature, r2)
