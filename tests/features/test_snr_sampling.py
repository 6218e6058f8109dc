"""SNR against the no-excitation record (features/snr.py, seed 001 section 3.3.1) and the
sampling-rate advice of seed 001 section 4.2 (features/sampling.py, eq. 13, Table 7)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from features.sampling import (
    angular_resolution_deg,
    required_sample_rate_hz,
    samples_in_patch,
    sampling_advice,
)
from features.snr import band_power, snr_db
from pipeline.roles_io import load_wheel

MPH = 0.44704  # m/s

# ---------------------------------------------------------------- band power and SNR (hand-made)


@pytest.mark.parametrize("fs", [1000.0, 5000.0])
def test_band_power_of_white_noise_and_a_tone(fs):
    rng = np.random.default_rng(1)
    t = np.arange(0, 20.0, 1 / fs)
    white = rng.normal(0.0, 2.0, len(t))
    # one-sided PSD 2 sigma^2 / fs, over 198 Hz
    assert band_power(white, fs) == pytest.approx(4.0 * 2 * 198.0 / fs, rel=0.05)
    tone = 3.0 * np.sin(2 * np.pi * 50.3 * t)
    assert band_power(tone, fs) == pytest.approx(3.0**2 / 2, rel=0.02)  # the same at either rate
    assert band_power(tone, fs, band_hz=(100.0, 200.0)) < 1e-3 * 4.5
    assert band_power(tone + 5.0, fs) == pytest.approx(4.5, rel=0.02)  # DC is outside 2-200 Hz


def test_band_power_rejects_a_band_past_nyquist():
    with pytest.raises(ValueError):
        band_power(np.ones(1000), 300.0, band_hz=(2.0, 200.0))
    with pytest.raises(ValueError):
        band_power(np.ones(1000), 1000.0, band_hz=(50.0, 10.0))


def test_snr_db_ratio_and_mixed_rates():
    rng = np.random.default_rng(2)
    noise = rng.normal(0.0, 1.0, 50_000)
    assert snr_db(10 * noise, noise, 5000.0) == pytest.approx(20.0, abs=1e-9)
    # a 1 kHz tone record against a 5 kHz noise record: PSD integrated, so rates do not matter
    t1 = np.arange(0, 10.0, 1e-3)
    tone = np.sqrt(2) * np.sin(2 * np.pi * 40.0 * t1)  # power 1
    noise_power = band_power(noise, 5000.0)
    expected = 10 * np.log10(1.0 / noise_power)
    assert snr_db(tone, noise, 1000.0, noise_sample_rate_hz=5000.0) == pytest.approx(expected, abs=0.1)


# ---------------------------------------------------------------- the demo campaign

# seed 001 section 3.3.1: SNR at 10 mph straight against the parked record, 2-200 Hz
THESIS_SNR_DB = {
    ("FR", "radial"): 25.40,
    ("RL", "radial"): 24.88,
    ("FR", "circ"): 19.68,
    ("RL", "circ"): 18.85,
    ("FR", "lat"): 8.58,
    ("RL", "lat"): 12.77,
}


@pytest.mark.parametrize("wheel", ["FR", "RL"])
def test_snr_at_10mph_matches_the_thesis(demo_campaign, wheel):
    running = load_wheel(demo_campaign.run("straight_10mph_30psi"), wheel)
    parked = load_wheel(demo_campaign.run("standstill_noise"), wheel)
    assert running.sample_rate_hz != parked.sample_rate_hz  # 1 kHz against 5 kHz
    for axis in ("radial", "circ", "lat"):
        value = snr_db(
            getattr(running, axis),
            getattr(parked, axis),
            running.sample_rate_hz,
            noise_sample_rate_hz=parked.sample_rate_hz,
        )
        assert value == pytest.approx(THESIS_SNR_DB[wheel, axis], abs=3.0), axis


def test_noise_band_power_independent_of_sample_rate(demo_campaign):
    parked = load_wheel(demo_campaign.run("standstill_noise"), "FR")
    fs = parked.sample_rate_hz
    for axis in ("radial", "circ", "lat"):
        x = getattr(parked, axis)
        x1k = signal.decimate(x, 5, ftype="fir", zero_phase=True)  # 5 kHz -> 1 kHz, anti-aliased
        ratio = band_power(x1k, fs / 5) / band_power(x, fs)
        assert 10 * np.log10(ratio) == pytest.approx(0.0, abs=0.5), axis


# ---------------------------------------------------------------- sampling rate (seed 001 section 4.2)

# Table 7 of the thesis, Hz, for speeds 30, 50, 70, 100 mph and resolutions 1, 2, 5 deg/sample
TABLE_7 = np.array(
    [
        [2356.261682, 1178.130841, 471.2523364],
        [3927.102804, 1963.551402, 785.4205607],
        [5497.943925, 2748.971963, 1099.588785],
        [7854.205607, 3927.102804, 1570.841121],
    ]
)
TABLE_7_MPH = np.array([30.0, 50.0, 70.0, 100.0])
TABLE_7_RES_DEG = np.array([1.0, 2.0, 5.0])
# The radius behind Table 7 is not the contract's 0.316 m. Only V / R enters eq. 13, and the table
# gives 57.3 V / R = 2356.261682 Hz at 30 mph, i.e. V / R = 41.1215 1/s = 13.2 / 0.321 exactly: the
# thesis converted 30 mph as 30 x 0.44 = 13.2 m/s and used R = 0.321 m (with the exact 0.44704 m/s per
# mph the same table needs R = 0.326136 m). The 15-inch wheel's rolling radius is about 0.32 m either way.
TABLE_7_M_S_PER_MPH = 0.44
TABLE_7_RADIUS_M = 0.321


def test_derived_table_7_radius():
    v_over_r = TABLE_7[0, 0] / 57.3 / (30 * TABLE_7_M_S_PER_MPH)
    assert 1 / v_over_r == pytest.approx(TABLE_7_RADIUS_M, abs=1e-6)
    assert 30 * MPH * 57.3 / TABLE_7[0, 0] == pytest.approx(0.326136, abs=1e-6)


def test_reproduces_table_7():
    speed = TABLE_7_MPH[:, None] * TABLE_7_M_S_PER_MPH
    fs = required_sample_rate_hz(speed, TABLE_7_RADIUS_M, TABLE_7_RES_DEG[None, :])
    assert fs.shape == (4, 3)
    np.testing.assert_allclose(fs, TABLE_7, rtol=0, atol=0.01)
    assert required_sample_rate_hz(30 * 0.44, 0.321, 1.0) == pytest.approx(2356.26, abs=0.01)
    assert isinstance(required_sample_rate_hz(13.2, 0.321, 1.0), float)


def test_resolution_is_the_inverse_and_patch_samples():
    v, r = 20.0, 0.316
    fs = required_sample_rate_hz(v, r, 2.0)
    assert angular_resolution_deg(v, r, fs) == pytest.approx(2.0, rel=1e-12)
    assert samples_in_patch(v, r, fs, contact_angle_deg=22.0) == pytest.approx(11.0, rel=1e-12)
    # exact 180/pi on request
    assert angular_resolution_deg(v, r, 1000.0, deg_per_rad=np.degrees(1.0)) == pytest.approx(
        np.degrees(v / r / 1000.0), rel=1e-12
    )


def test_1khz_gives_only_about_5_samples_in_the_patch():
    # section 4.2: a 20-25 deg patch at 30-60 mph; at 1000 Hz "only 5 samples in the contact patch"
    speed = np.array([30.0, 45.0, 60.0]) * MPH
    angle = np.array([[20.0], [25.0]])
    n1k = samples_in_patch(speed[None, :], TABLE_7_RADIUS_M, 1000.0, angle)
    assert np.all(n1k < 11.0)  # at most ~10, even at 30 mph with a 25 deg patch
    assert np.all((n1k[:, 1:] > 3.5) & (n1k[:, 1:] < 7.5))  # ~5 from 45 to 60 mph
    assert np.all(np.abs(n1k[:, 2] - 5.0) < 1.0)  # and 4.2-5.2 at 60 mph
    n5k = samples_in_patch(speed[None, :], TABLE_7_RADIUS_M, 5000.0, angle)
    assert np.all(n5k >= 20.0)
    # "approximately 2500 Hz" for 2 deg at 70 mph
    assert required_sample_rate_hz(70 * MPH, TABLE_7_RADIUS_M, 2.0) == pytest.approx(2500.0, rel=0.15)


def test_sampling_advice_line():
    low = sampling_advice(60 * MPH, 0.316, 1000.0)
    assert "too few" in low and "\n" not in low and "1000 Hz" in low and "60 mph" in low
    # the rate it recommends does resolve the patch
    rate = float(low.rsplit(">= ", 1)[1].split(" Hz")[0])
    assert samples_in_patch(60 * MPH, 0.316, rate, 22.0) >= 10.0
    assert samples_in_patch(60 * MPH, 0.316, rate - 2, 22.0) < 10.0
    assert "resolved" in sampling_advice(60 * MPH, 0.316, 5000.0)
    assert "resolved" in sampling_advice(10 * MPH, 0.316, 1000.0)
    assert "too few" in sampling_advice(10 * MPH, 0.316, 1000.0, min_samples=30)
