"""Steady-state windows and circumferential modes (features/modes.py, seed 001 section 3.7)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from features.modes import MODE_COLUMNS, find_modes, mode_spectrum, mode_table, steady_windows
from pipeline.roles_io import load_roles, load_wheel

RADIUS_M = 0.316  # [wheels] radius_m of the demo campaign.toml


# ---------------------------------------------------------------- steady_windows (hand-made signals)


def _drive(fs: float = 100.0):
    """20 s: 10 m/s to 8 s, a ramp to 15 m/s until 12 s, 15 m/s to the end; a steer pulse at 15-16 s."""
    t = np.arange(0, 20.0, 1 / fs)
    v = np.interp(t, [0, 8, 12, 20], [10, 10, 15, 15])
    steer = np.where((t >= 15) & (t < 16), 0.3, 0.0)
    return t, v, steer


def test_steady_windows_tile_constant_speed_without_steering():
    t, v, steer = _drive()
    w = steady_windows(t, v, steer, window_s=2.0, max_speed_change_m_s=0.2, max_steer_rad=0.05)
    assert w.dtype == np.int64 and w.shape[1] == 2
    starts, ends = t[w[:, 0]], t[w[:, 1] - 1]
    # 0-8 s gives 4 windows; the ramp gains 1.25 m/s per second, so none there; 12-15 s one; 16-20 s two
    assert len(w) == 7
    assert np.all(w[:, 1] - w[:, 0] == 200)  # 2 s at 100 Hz, end exclusive
    assert np.all(w[1:, 0] >= w[:-1, 1])  # no overlap
    for a, b in zip(starts, ends, strict=True):
        assert (b < 8.0) or (a >= 12.0 - 1e-9)  # not on the ramp
        assert (b < 15.0) or (a >= 16.0 - 1e-9)  # not across the steer pulse
    for a, b in w:
        assert np.ptp(v[a:b]) <= 0.2 and np.all(np.abs(steer[a:b]) <= 0.05)


def test_steady_windows_thresholds_are_parameters():
    t, v, steer = _drive()
    # a loose speed threshold accepts windows on the ramp (2.5 m/s per 2 s window)
    loose = steady_windows(t, v, steer, window_s=2.0, max_speed_change_m_s=3.0)
    assert any(8.0 <= t[a] < 12.0 for a, _ in loose)
    # a steering threshold above the pulse lets the pulse through
    w = steady_windows(t, v, steer, window_s=2.0, max_speed_change_m_s=0.2, max_steer_rad=0.5)
    assert len(w) == 8
    # without steering data only speed counts
    assert len(steady_windows(t, v, None, window_s=2.0, max_speed_change_m_s=0.2)) == 8
    # everything below min speed: nothing
    assert steady_windows(t, v, steer, min_speed_m_s=20.0).shape == (0, 2)
    # windows of 5 s: 0-5 (the 5-8 rest is dropped) and 16-20 is too short
    w5 = steady_windows(t, v, steer, window_s=5.0, max_speed_change_m_s=0.2)
    assert len(w5) == 1 and w5[0, 0] == 0


def test_steady_windows_do_not_span_a_dropout():
    t, v, steer = _drive()
    keep = (t < 3.0) | (t >= 4.5)  # 1.5 s of samples missing
    w = steady_windows(t[keep], v[keep], steer[keep], window_s=2.0, max_speed_change_m_s=0.2)
    tk = t[keep]
    for a, b in w:
        assert np.max(np.diff(tk[a:b])) < 0.02
    # 0-3 s: one window; 4.5-8 s: one window
    assert np.sum(tk[w[:, 0]] < 8.0) == 2


def test_steady_windows_reject_bad_input():
    with pytest.raises(ValueError):
        steady_windows(np.arange(10.0), np.ones(9))
    assert steady_windows(np.array([0.0]), np.array([10.0])).shape == (0, 2)


# ---------------------------------------------------------------- spectra and modes (hand-made signals)


def _tire_like(f_modes, fs=5000.0, dur=6.0, f_rot=6.7, comb=40.0, seed=0):
    """A once-per-revolution impulse train plus white road noise, through resonances (Q 3-4)."""
    rng = np.random.default_rng(seed)
    n = int(fs * dur)
    drive = rng.normal(0.0, 1.0, n)
    drive[(np.arange(0, dur, 1 / f_rot) * fs).astype(int)] += comb
    out = np.zeros(n)
    for f0 in f_modes:
        b, a = signal.iirpeak(f0, 3.0, fs)
        out += signal.lfilter(b, a, drive)
    return out + rng.normal(0.0, 0.02, n)


@pytest.mark.parametrize("fs", [1000.0, 5000.0])
@pytest.mark.parametrize("f0", [35.0, 45.0, 60.0])
def test_first_mode_of_a_resonance_under_a_harmonic_comb(fs, f0):
    x = _tire_like([f0], fs=fs)
    freq, env = mode_spectrum(x, fs, rotation_hz=6.7)
    modes = find_modes(freq, env, f_range_hz=(15.0, 300.0))
    assert modes, "no mode found"
    assert modes[0][0] == pytest.approx(f0, abs=2.0)


def test_envelope_joins_the_peaks_of_the_comb():
    x = _tire_like([45.0], comb=80.0)
    freq, raw = mode_spectrum(x, 5000.0, segment_s=1.0, envelope_span_hz=0.0)
    _, env = mode_spectrum(x, 5000.0, segment_s=1.0, rotation_hz=6.7)
    band = (freq > 20) & (freq < 100)
    # the envelope rides on the harmonic peaks: never far below the raw spectrum's local maxima,
    # and much smoother (the comb's dips between harmonics are gone)
    assert np.all(env[band] >= raw[band] - 3.0)
    assert np.std(np.diff(env[band])) < 0.5 * np.std(np.diff(raw[band]))


def test_find_modes_on_an_analytic_envelope():
    f = np.arange(0.0, 300.0, 0.5)

    def hump(f, f0, width, height):
        return height / (1 + ((f - f0) / width) ** 2)

    def curve(f):
        return 10 * np.log10(
            hump(f, 44.3, 8.0, 100.0) + hump(f, 91.7, 10.0, 40.0) + hump(f, 150.2, 1.0, 2.0) + 1
        )

    env = curve(f)
    # the true maxima of the curve (the second sits on the first's flank, so below 91.7 Hz)
    fine = np.arange(0.0, 300.0, 0.001)
    c = curve(fine)
    top1 = np.argmax(np.where(fine < 70, c, -np.inf))
    top2 = np.argmax(np.where((fine > 70) & (fine < 120), c, -np.inf))
    modes = find_modes(f, env, f_range_hz=(15.0, 250.0), min_prominence_db=3.0)
    assert len(modes) == 2  # the small 150 Hz bump is not prominent enough
    assert modes[0][0] == pytest.approx(fine[top1], abs=0.1)  # a fifth of a bin
    assert modes[1][0] == pytest.approx(fine[top2], abs=0.3)  # on a flank: the fit leans a little
    assert modes[0][1] == pytest.approx(c[top1], abs=0.2)  # a Lorentzian top is not quite a parabola
    assert modes[1][1] == pytest.approx(c[top2], abs=0.2)
    assert len(find_modes(f, env, min_prominence_db=0.5)) == 3
    assert len(find_modes(f, env, max_modes=1)) == 1
    assert find_modes(f, env, f_range_hz=(60.0, 120.0))[0][0] == pytest.approx(91.7, abs=0.5)
    assert find_modes(f, np.zeros_like(f)) == []


def test_mode_table_columns_and_empty():
    x = _tire_like([45.0, 95.0], dur=9.0)
    fs = 5000.0
    windows = np.array([[0, 15000], [15000, 30000], [30000, 45000]])
    speed = np.full(len(x), 6.7 * 2 * np.pi * RADIUS_M)
    table = mode_table(x, fs, windows, speed, radius_m=RADIUS_M)
    assert tuple(table) == MODE_COLUMNS
    assert len({len(c) for c in table.values()}) == 1
    m1 = table["mode"] == 1
    assert np.array_equal(table["window"][m1], [0, 1, 2])
    assert np.array_equal(table["start"][m1], windows[:, 0]) and np.array_equal(
        table["end"][m1], windows[:, 1]
    )
    assert np.allclose(table["speed_m_s"], speed[0])
    # 3 s windows of a random response: each estimate within 4 Hz, their mean within 2 Hz
    assert np.all(np.abs(table["freq_hz"][m1] - 45.0) < 4.0)
    assert abs(np.mean(table["freq_hz"][m1]) - 45.0) < 2.0
    m2 = table["mode"] == 2
    assert m2.sum() >= 2 and np.all(np.abs(table["freq_hz"][m2] - 95.0) < 8.0)
    assert table["mode"].dtype == np.int64 and table["freq_hz"].dtype == np.float64
    empty = mode_table(x, fs, np.zeros((0, 2), dtype=np.int64), speed)
    assert tuple(empty) == MODE_COLUMNS and all(len(c) == 0 for c in empty.values())


# ---------------------------------------------------------------- the demo campaign


def _run_modes(folder: Path, wheel: str) -> dict[str, np.ndarray]:
    signals = load_wheel(folder, wheel)
    roles = load_roles(folder, ["vehicle.speed", "vehicle.steer_angle"])
    speed = np.interp(signals.time_ns, roles["vehicle.speed"].time_ns, roles["vehicle.speed"].values)
    steer = np.interp(
        signals.time_ns, roles["vehicle.steer_angle"].time_ns, roles["vehicle.steer_angle"].values
    )
    t = (signals.time_ns - signals.time_ns[0]) / 1e9
    windows = steady_windows(t, speed, steer)
    return mode_table(signals.circ, signals.sample_rate_hz, windows, speed, radius_m=RADIUS_M)


@pytest.fixture(scope="module")
def demo_modes(demo_campaign):
    runs = [
        "pressure_25psi_30mph",
        "pressure_30psi_30mph",
        "pressure_35psi_30mph",
        "straight_10mph_30psi",
        "straight_30mph_30psi",
        "straight_60mph_30psi",
        "steady_state_25mph",
    ]
    return {(run, wheel): _run_modes(demo_campaign.run(run), wheel) for run in runs for wheel in ("FR", "RL")}


def _first(table):
    m1 = table["mode"] == 1
    return table["freq_hz"][m1], table["power_db"][m1]


@pytest.mark.parametrize("wheel", ["FR", "RL"])
def test_first_mode_separates_inflation_pressures(demo_modes, wheel):
    sets = [_first(demo_modes[f"pressure_{psi}psi_30mph", wheel])[0] for psi in (25, 30, 35)]
    for s in sets:
        assert len(s) >= 2, "too few steady windows"
        assert np.all((s > 30.0) & (s < 70.0))
    # no overlap between the runs' window frequencies, rising with pressure
    assert sets[0].max() < sets[1].min()
    assert sets[1].max() < sets[2].min()


@pytest.mark.parametrize("wheel", ["FR", "RL"])
def test_first_mode_rises_with_speed(demo_modes, wheel):
    f10, p10 = _first(demo_modes["straight_10mph_30psi", wheel])
    f30, p30 = _first(demo_modes["straight_30mph_30psi", wheel])
    f60, p60 = _first(demo_modes["straight_60mph_30psi", wheel])
    assert min(len(f10), len(f30), len(f60)) >= 2
    assert np.median(f10) < np.median(f30) < np.median(f60)
    # the power of the signal rises with speed at every frequency (thesis section 3.7.2)
    assert np.median(p10) + 5 < np.median(p30) < np.median(p60) - 5


@pytest.mark.parametrize("wheel", ["FR", "RL"])
def test_higher_modes_above_the_first(demo_modes, wheel):
    table = demo_modes["pressure_30psi_30mph", wheel]
    for w in np.unique(table["window"]):
        f = table["freq_hz"][table["window"] == w]
        assert np.all(np.diff(f) > 0)
    assert np.any(table["mode"] == 2)


def test_no_steady_window_while_cornering(demo_modes):
    for wheel in ("FR", "RL"):
        assert len(demo_modes["steady_state_25mph", wheel]["window"]) == 0


def test_modes_do_not_depend_on_the_sample_rate(demo_campaign, demo_modes):
    # the same 5 kHz run decimated to 1 kHz (anti-aliased) gives the same window frequencies
    folder = demo_campaign.run("pressure_30psi_30mph")
    signals = load_wheel(folder, "FR")
    roles = load_roles(folder, ["vehicle.speed", "vehicle.steer_angle"])
    q = 5
    t_ns = signals.time_ns[::q]
    circ = signal.decimate(signals.circ, q, ftype="fir", zero_phase=True)[: len(t_ns)]
    speed = np.interp(t_ns, roles["vehicle.speed"].time_ns, roles["vehicle.speed"].values)
    steer = np.interp(t_ns, roles["vehicle.steer_angle"].time_ns, roles["vehicle.steer_angle"].values)
    windows = steady_windows((t_ns - t_ns[0]) / 1e9, speed, steer)
    low = mode_table(circ, signals.sample_rate_hz / q, windows, speed, radius_m=RADIUS_M)
    f_low, _ = _first(low)
    f_high, _ = _first(demo_modes["pressure_30psi_30mph", "FR"])
    assert len(f_low) == len(f_high) >= 2
    np.testing.assert_allclose(f_low, f_high, atol=0.3)
