"""Revolution cutting: sawtooth and pulse encoders, the contact fallback, angular speed.

Hand-made signals for the edge cases (noise, slow / between-sample resets, a missing reset, spikes,
a stop, dithering at the reset angle, pulse encoders of any PPR with and without index), and the
demo campaign against its ground truth (every true revolution found, none extra, boundaries within
one sample, on every run: 1 and 5 kHz, rough road, braking to a stop, lane change, CSV time).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from features.revolutions import (
    angular_speed,
    revolutions_from_contact,
    revolutions_from_pulses,
    revolutions_from_sawtooth,
    smoothed_angular_speed,
)
from pipeline.roles_io import load_roles, load_wheel

FS_V = 5.0  # sawtooth full scale of the hand-made signals, V


# ------------------------------------------------------------------------------------------------
# hand-made signals
# ------------------------------------------------------------------------------------------------


def _angle(omega: np.ndarray, fs: float, theta0: float = 0.0) -> np.ndarray:
    """Wheel angle (rad) at every sample for an angular-speed profile (rad/s per sample)."""
    return theta0 + np.concatenate([[0.0], np.cumsum(0.5 * (omega[1:] + omega[:-1]) / fs)])


def _true_resets(theta: np.ndarray) -> np.ndarray:
    """Fractional sample positions where the angle crosses a multiple of 2 pi (linear interp.)."""
    turns = theta / (2 * np.pi)
    k = np.flatnonzero(np.floor(turns[1:]) > np.floor(turns[:-1]))
    target = np.floor(turns[k + 1])
    return k + (target - turns[k]) / (turns[k + 1] - turns[k])


def _sawtooth(theta: np.ndarray, noise: float = 0.0, seed: int = 0) -> np.ndarray:
    x = FS_V * np.mod(theta / (2 * np.pi), 1.0)
    return x + np.random.default_rng(seed).normal(0.0, noise, len(x))


def _assert_boundaries(revs, truth: np.ndarray, tol: float) -> None:
    bounds = np.concatenate([revs.start, revs.end[-1:]])
    assert len(bounds) == len(truth), (len(bounds), len(truth))
    np.testing.assert_allclose(bounds, truth, atol=tol)


def test_sawtooth_clean_subsample():
    fs = 1000.0
    omega = np.full(8000, 2 * np.pi * 7.3)  # 7.3 turns/s: resets land between samples
    theta = _angle(omega, fs, theta0=1.0)
    revs = revolutions_from_sawtooth(_sawtooth(theta), FS_V)
    truth = _true_resets(theta)
    _assert_boundaries(revs, truth, tol=0.02)
    assert revs.method == "sawtooth" and not revs.glitch.any()
    np.testing.assert_allclose(angular_speed(revs, fs), 2 * np.pi * 7.3, rtol=1e-3)


def test_sawtooth_noisy_and_slow_reset_edge():
    fs = 5000.0
    omega = np.linspace(20.0, 60.0, 40000)
    theta = _angle(omega, fs, theta0=0.3)
    x = _sawtooth(theta, noise=0.01, seed=1)
    truth = _true_resets(theta)
    # a slow reset edge: the first two samples after each reset still on their way down
    k = np.ceil(truth).astype(int)
    x[k] = 0.66 * FS_V
    x[k + 1] = 0.33 * FS_V
    revs = revolutions_from_sawtooth(x, FS_V)
    bounds = np.concatenate([revs.start, revs.end[-1:]])
    assert len(bounds) == len(truth)
    assert np.abs(bounds - truth).max() < 1.0 + 2.0  # the edge itself delays the ramp by 2 samples
    # without the slow edge: noise only
    revs = revolutions_from_sawtooth(_sawtooth(theta, noise=0.01, seed=1), FS_V)
    _assert_boundaries(revs, truth, tol=1.0)
    bounds = np.concatenate([revs.start, revs.end[-1:]])
    assert np.sqrt(np.mean((bounds - truth) ** 2)) < 0.3
    assert not revs.glitch.any()


@pytest.mark.parametrize("mode", ["saturate", "continue"])
def test_sawtooth_missing_reset_is_bridged(mode):
    fs = 2000.0
    omega = np.full(20000, 2 * np.pi * 5.0)
    theta = _angle(omega, fs, theta0=0.5)
    x = _sawtooth(theta, noise=0.002, seed=2)
    truth = _true_resets(theta)
    # the 20th reset is missed: the ramp saturates at full scale (or keeps rising above it)
    a, b = int(np.ceil(truth[20])), int(np.ceil(truth[21]))
    turns_into_previous = theta[a:b] / (2 * np.pi) - np.floor(theta[a - 1] / (2 * np.pi))  # 1..2
    x[a:b] = FS_V if mode == "saturate" else FS_V * turns_into_previous
    revs = revolutions_from_sawtooth(x, FS_V)
    _assert_boundaries(revs, truth, tol=1.0)
    assert revs.glitch[19] and revs.glitch[20]
    assert revs.glitch.sum() == 2


def test_sawtooth_spurious_reset_spikes_are_rejected():
    fs = 2000.0
    omega = np.full(20000, 2 * np.pi * 4.0)
    theta = _angle(omega, fs, theta0=0.2)
    x = _sawtooth(theta, noise=0.003, seed=3)
    truth = _true_resets(theta)
    phase = np.mod(theta / (2 * np.pi), 1.0)
    high = np.flatnonzero((phase > 0.85) & (phase < 0.9))[100]  # near the top: spike to 0
    low = np.flatnonzero((phase > 0.05) & (phase < 0.1))[900]  # near the bottom: spike to FS
    mid = np.flatnonzero((phase > 0.45) & (phase < 0.5))[750]  # mid-ramp: 2-sample dropout
    x[high] = 0.0
    x[low] = FS_V
    x[mid : mid + 2] = 0.0
    revs = revolutions_from_sawtooth(x, FS_V)
    _assert_boundaries(revs, truth, tol=0.5)
    spiked = {int(np.searchsorted(revs.start, p) - 1) for p in (high, low, mid)}
    assert set(np.flatnonzero(revs.glitch)) == spiked


def test_sawtooth_stop_at_zero_speed():
    fs = 1000.0
    n = 30000
    t = np.arange(n) / fs
    omega = np.clip(30.0 - 4.0 * t, 0.0, None)  # decelerates to a stop at 7.5 s, then parked
    theta = _angle(omega, fs, theta0=0.1)
    x = _sawtooth(theta, noise=0.003, seed=4)
    revs = revolutions_from_sawtooth(x, FS_V)
    truth = _true_resets(theta)
    _assert_boundaries(revs, truth, tol=1.0)
    assert revs.end[-1] < 7.5 * fs  # nothing out of the flat ramp after the stop
    dur = (revs.end - revs.start) / fs
    assert dur[-1] > 3 * dur[0]  # the last, very slow, revolution is returned


def test_sawtooth_dithering_at_the_reset_angle_makes_no_revolutions():
    fs = 1000.0
    omega = np.full(5000, 2 * np.pi * 3.0)
    theta = _angle(omega, fs, theta0=0.0)
    x = _sawtooth(theta, noise=0.002, seed=5)
    truth = _true_resets(theta)
    # then the wheel stops right at the reset angle and the encoder toggles 0 <-> full scale
    toggles = np.where((np.arange(4000) // 40) % 2 == 0, FS_V * 0.999, 0.001)
    x = np.concatenate([x[: int(truth[-1]) + 1 - 20], toggles])
    revs = revolutions_from_sawtooth(x, FS_V)
    dur = revs.end - revs.start
    assert dur.min() > 0.9 * fs / 3.0  # no tiny revolutions from the toggling
    assert len(revs) >= len(truth) - 2


def test_sawtooth_without_reset_and_empty():
    assert len(revolutions_from_sawtooth(np.full(1000, 2.5), FS_V)) == 0
    assert len(revolutions_from_sawtooth(np.zeros(0), FS_V)) == 0
    one = _sawtooth(_angle(np.full(1500, 2 * np.pi), 1000.0, theta0=1.0))  # one reset only
    assert len(revolutions_from_sawtooth(one, FS_V)) == 0


def _pulse_signals(ppr: int, fs: float, n: int, index_angle: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    omega = 25.0 + 10.0 * np.sin(np.arange(n) / fs)  # rad/s, varying
    theta = _angle(omega, fs, theta0=rng.uniform(0, 2 * np.pi))
    counts = np.floor(theta / (2 * np.pi) * ppr).astype(np.uint32)
    index = np.floor((theta - index_angle) / (2 * np.pi)).astype(np.int64)
    index -= index[0]
    truth = _true_resets(theta - index_angle)
    return counts, index, truth, theta


@pytest.mark.parametrize("ppr", [360, 512])
def test_pulses_with_index(ppr):
    fs = 5000.0
    counts, index, truth, _ = _pulse_signals(ppr, fs, 30000, index_angle=1.234)
    revs = revolutions_from_pulses(counts, index, ppr)
    assert revs.method == "pulses"
    _assert_boundaries(revs, truth, tol=1.0)
    # sub-sample: much better than the +-0.5 sample of the index's sample alone
    bounds = np.concatenate([revs.start, revs.end[-1:]])
    assert np.sqrt(np.mean((bounds - truth) ** 2)) < 0.2
    assert not revs.glitch.any()


@pytest.mark.parametrize("ppr", [360, 512])
def test_pulses_without_index(ppr):
    fs = 1000.0
    counts, _, _, theta = _pulse_signals(ppr, fs, 20000, index_angle=0.0, seed=1)
    revs = revolutions_from_pulses(counts, None, ppr)
    # every ppr pulses from the first sample's count: the angle advances 2 pi per revolution
    k = np.arange(len(theta))
    turned = np.interp(revs.end, k, theta) - np.interp(revs.start, k, theta)
    np.testing.assert_allclose(turned, 2 * np.pi, atol=2 * np.pi * 3 / ppr)
    expected = int((theta[-1] - theta[0]) / (2 * np.pi))
    assert expected - 1 <= len(revs) <= expected


def test_pulses_missed_index_is_bridged_and_flagged():
    fs = 5000.0
    counts, index, truth, _ = _pulse_signals(512, fs, 30000, index_angle=0.5, seed=2)
    events = np.flatnonzero(np.diff(index) > 0) + 1
    index = index.copy()
    index[events[5] : events[6]] -= 1  # the 6th index pulse is lost (the counter catches up later)
    index[events[6] :] -= 1
    revs = revolutions_from_pulses(counts, index, 512)
    _assert_boundaries(revs, truth, tol=1.0)
    assert revs.glitch.sum() == 2  # the two revolutions around the missed index


def test_pulses_counter_reset_at_index_and_stop():
    fs = 2000.0
    n = 20000
    omega = np.clip(20.0 - 3.0 * np.arange(n) / fs, 0.0, None)  # stops after 6.7 s
    theta = _angle(omega, fs, theta0=2.0)
    counts = np.mod(np.floor(theta / (2 * np.pi) * 360), 360)  # revolution-mode counter
    revs = revolutions_from_pulses(counts, None, 360)
    truth = _true_resets(theta)
    _assert_boundaries(revs, truth, tol=1.0)
    assert revs.end[-1] < 6.7 * fs


def _contact_radial(fs: float, n: int, omega: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A radial signal: omega^2 R outside, ~0 over a 20 degree patch, noise; patch centres."""
    theta = _angle(np.full(n, omega), fs, theta0=0.4)
    phase = np.mod(theta, 2 * np.pi) - np.pi  # patch centred at phase 0
    half = np.radians(10.0)
    level = omega**2 * 0.3
    shape = 1.0 / (1.0 + np.exp(-(np.abs(phase) - half) / np.radians(1.0)))
    r = level * shape + np.random.default_rng(seed).normal(0, 0.02 * level, n)
    centres = _true_resets(theta - np.pi)
    return r, centres


def test_contact_fallback_hand_made():
    fs = 5000.0
    r, centres = _contact_radial(fs, 50000, omega=40.0)
    revs = revolutions_from_contact(r, fs)
    assert revs.method == "contact"
    # boundaries mid-way between consecutive patch centres; one patch per revolution
    mids = 0.5 * (centres[:-1] + centres[1:])
    bounds = np.concatenate([revs.start, revs.end[-1:]])
    np.testing.assert_allclose(bounds, mids[: len(bounds)], atol=1.0)
    assert len(revs) == len(centres) - 2
    assert not revs.glitch.any()
    # no contact signature, no revolutions
    assert len(revolutions_from_contact(np.random.default_rng(1).normal(0, 1, 20000), fs)) == 0


def test_smoothed_angular_speed_follows_a_ramp():
    fs = 1000.0
    n = 20000
    omega = np.linspace(20.0, 60.0, n)
    theta = _angle(omega, fs)
    x = _sawtooth(theta, noise=0.002)
    revs = revolutions_from_sawtooth(x, FS_V)
    inside = slice(int(revs.start[0]) + 200, int(revs.end[-1]) - 200)
    for kwargs in ({}, {"encoder": x, "full_scale": FS_V}):
        w = smoothed_angular_speed(revs, fs, n, **kwargs)
        assert w.shape == (n,) and np.isfinite(w).all()
        np.testing.assert_allclose(w[inside], omega[inside], rtol=0.01)
    assert np.isnan(smoothed_angular_speed(revolutions_from_sawtooth(np.zeros(10), FS_V), fs, 10)).all()


# ------------------------------------------------------------------------------------------------
# the demo campaign against its ground truth
# ------------------------------------------------------------------------------------------------

DEMO_RUNS = [
    "straight_10mph_30psi",
    "straight_30mph_30psi",
    "straight_20mph_rough",
    "straight_60mph_30psi",
    "steady_state_25mph",
    "sine_low_25mph",
    "sine_med_30mph",
    "lane_change_45mph",
    "lane_change_45mph_1k",
    "braking_40mph",
    "acceleration_10_45mph",
    "pressure_25psi_30mph",
    "pressure_30psi_30mph",
    "pressure_35psi_30mph",
    "underinflated_FR_30mph",
]
WHEELS = ("FR", "RL")


def truth_and_clock(campaign, run: str, wheel: str):
    """(wheel signals, truth revolutions of the wheel, ns -> fractional sample index)."""
    signals = load_wheel(campaign.run(run), wheel)
    truth_dir = Path(campaign.logdir) / run / "truth"
    truth = pd.read_parquet(truth_dir / "revolutions.parquet")
    truth = truth[truth.wheel == wheel].reset_index(drop=True)
    offset = 0
    if signals.relative_time:
        offset = int(pd.read_parquet(truth_dir / "signals.parquet", columns=["time_ns"]).time_ns.iloc[0])
    t0, fs = int(signals.time_ns[0]), signals.sample_rate_hz

    def to_index(ns) -> np.ndarray:
        return (np.asarray(ns, dtype=np.int64) - offset - t0).astype(np.float64) * fs / 1e9

    return signals, truth, to_index


def _match(revs, true_start: np.ndarray) -> np.ndarray:
    j = np.clip(np.searchsorted(revs.start, true_start), 1, max(len(revs) - 1, 1))
    return np.where(np.abs(revs.start[j - 1] - true_start) < np.abs(revs.start[j] - true_start), j - 1, j)


@pytest.mark.parametrize("run", DEMO_RUNS)
def test_demo_sawtooth_revolutions_match_truth(demo_campaign, run):
    for wheel in WHEELS:
        sig, truth, to_index = truth_and_clock(demo_campaign, run, wheel)
        revs = revolutions_from_sawtooth(sig.encoder, float(sig.encoder_options["full_scale"]))
        start, end = to_index(truth.t_start_ns), to_index(truth.t_end_ns)
        assert len(revs) == len(truth), (wheel, len(revs), len(truth))
        j = _match(revs, start)
        assert len(np.unique(j)) == len(truth)
        err = np.maximum(np.abs(revs.start[j] - start), np.abs(revs.end[j] - end))
        assert err.max() < 1.0, (wheel, err.max())
        assert not revs.glitch.any()


def _pulse_channels(campaign, run: str, wheel: str):
    """The pulse counter (role ``<wheel>.encoder_count``) and its index channel, as logged."""
    roles = load_roles(campaign.run(run), [f"{wheel}.encoder_count"])
    if f"{wheel}.encoder_count" not in roles:
        return None
    role = roles[f"{wheel}.encoder_count"]
    index_name = role.options.get("index_channel")
    for path in sorted(campaign.run(run).glob("stream=*/*.parquet")):
        if index_name in pq.read_schema(path).names and not path.parent.name.startswith("stream=roles."):
            index = pq.read_table(path, columns=[index_name]).column(0).to_numpy().astype(np.float64)
            if len(index) == len(role.values):
                return role.values, index, int(role.options["ppr"])
    return role.values, None, int(role.options["ppr"])


@pytest.mark.parametrize(
    "run", ["straight_10mph_30psi", "braking_40mph", "lane_change_45mph", "acceleration_10_45mph"]
)
def test_demo_pulse_revolutions_match_truth(demo_campaign, run):
    for wheel in WHEELS:
        _, truth, to_index = truth_and_clock(demo_campaign, run, wheel)
        channels = _pulse_channels(demo_campaign, run, wheel)
        assert channels is not None and channels[1] is not None
        counts, index, ppr = channels
        revs = revolutions_from_pulses(counts, index, ppr)
        start, end = to_index(truth.t_start_ns), to_index(truth.t_end_ns)
        assert len(revs) == len(truth)
        j = _match(revs, start)
        err = np.maximum(np.abs(revs.start[j] - start), np.abs(revs.end[j] - end))
        assert err.max() < 1.0, (wheel, err.max())
        # without the index channel: the same durations
        free = revolutions_from_pulses(counts, None, ppr)
        np.testing.assert_allclose(np.median(free.end - free.start), np.median(end - start), rtol=0.01)


@pytest.mark.parametrize(
    "run", ["straight_10mph_30psi", "straight_20mph_rough", "lane_change_45mph_1k", "braking_40mph"]
)
def test_demo_contact_fallback_without_encoder(demo_campaign, run):
    for wheel in WHEELS:
        sig, truth, to_index = truth_and_clock(demo_campaign, run, wheel)
        revs = revolutions_from_contact(sig.radial, sig.sample_rate_hz)  # the encoder is ignored
        patch = np.sort(0.5 * (to_index(truth.t_lead_ns) + to_index(truth.t_trail_ns)))
        per_rev = np.searchsorted(patch, revs.end) - np.searchsorted(patch, revs.start)
        assert (per_rev == 1).all()  # exactly one true contact in each revolution
        covered = ((patch > revs.start[0]) & (patch < revs.end[-1])).sum()
        assert covered == len(revs)
        assert len(revs) >= len(truth) - 2  # only the record's ends are lost


def test_demo_standstill_has_no_revolutions(demo_campaign):
    for wheel in WHEELS:
        sig = load_wheel(demo_campaign.run("standstill_noise"), wheel)
        assert len(revolutions_from_sawtooth(sig.encoder, float(sig.encoder_options["full_scale"]))) == 0
        assert len(revolutions_from_contact(sig.radial, sig.sample_rate_hz)) == 0


def test_demo_smoothed_angular_speed(demo_campaign):
    sig, truth, to_index = truth_and_clock(demo_campaign, "braking_40mph", "FR")
    revs = revolutions_from_sawtooth(sig.encoder, float(sig.encoder_options["full_scale"]))
    fs = sig.sample_rate_hz
    w = smoothed_angular_speed(revs, fs, len(sig.radial), encoder=sig.encoder, full_scale=5.0)
    mid = 0.5 * (to_index(truth.t_lead_ns) + to_index(truth.t_trail_ns))
    at_patch = np.interp(mid, np.arange(len(w)), w)
    fast = truth.speed_m_s.to_numpy() > 3.0
    rel = np.abs(at_patch / truth.omega_rad_s.to_numpy() - 1.0)[fast]
    assert np.median(rel) < 0.005 and rel.max() < 0.03
