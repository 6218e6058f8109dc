"""Contact-patch edges (three methods and their fusion), contact length, radial peak difference.

Against the demo campaign's ground truth (truth/revolutions.parquet) on every run, 1 and 5 kHz,
and on hand-made signals for the edge cases (a dead channel, no circumferential signal, the
circumferential sign order reversed, sub-sample peaks).
"""

from __future__ import annotations

import numpy as np
import pytest
from test_revolutions import DEMO_RUNS, WHEELS, _match, truth_and_clock

from features.contact import (
    contact_angle_deg,
    contact_edges,
    contact_length_m,
    contact_time_s,
    radial_peak_diff,
)
from features.model import ContactEdges, Revolutions
from features.revolutions import (
    angular_speed,
    revolutions_from_contact,
    revolutions_from_sawtooth,
    smoothed_angular_speed,
)

RADIUS_M = 0.316  # campaign.toml [wheels] radius_m of the demo campaign
MIN_SPEED = 3.0  # m/s: "speed above a few m/s"


def _features(sig, circ=None, revs=None):
    fs = sig.sample_rate_hz
    full_scale = float(sig.encoder_options["full_scale"])
    if revs is None:
        revs = revolutions_from_sawtooth(sig.encoder, full_scale)
    edges = contact_edges(
        sig.radial, sig.circ if circ is None else circ, revs, fs, angular_speed(revs, fs), RADIUS_M
    )
    omega_t = smoothed_angular_speed(revs, fs, len(sig.radial), encoder=sig.encoder, full_scale=full_scale)
    omega_patch = np.interp(0.5 * (edges.lead + edges.trail), np.arange(len(omega_t)), omega_t)
    return revs, edges, omega_patch


@pytest.fixture(scope="module")
def demo_results(demo_campaign):
    """Per (run, wheel): the truth rows and our estimates for the matching revolutions."""
    out = {}
    for run in DEMO_RUNS:
        for wheel in WHEELS:
            sig, truth, to_index = truth_and_clock(demo_campaign, run, wheel)
            revs, edges, omega_patch = _features(sig)
            j = _match(revs, to_index(truth.t_start_ns))
            fs = sig.sample_rate_hz
            out[run, wheel] = {
                "fs": fs,
                "truth": truth,
                "lead_true": to_index(truth.t_lead_ns),
                "trail_true": to_index(truth.t_trail_ns),
                "lead": edges.lead[j],
                "trail": edges.trail[j],
                "by_method": {m: (a[j], b[j]) for m, (a, b) in edges.by_method.items()},
                "length": contact_length_m(edges, fs, omega_patch, RADIUS_M)[j],
                "peak_diff": radial_peak_diff(sig.radial, edges, fs)[j],
            }
    return out


@pytest.mark.parametrize("run", DEMO_RUNS)
def test_demo_edges_within_one_sample(demo_results, run):
    for wheel in WHEELS:
        res = demo_results[run, wheel]
        fast = res["truth"].speed_m_s.to_numpy() > MIN_SPEED
        err = np.maximum(np.abs(res["lead"] - res["lead_true"]), np.abs(res["trail"] - res["trail_true"]))[
            fast
        ]
        assert np.isfinite(err).all()
        # within one sample; at most 2 % of the revolutions (at least one) up to two samples
        # (measured: the slowest revolutions of braking_40mph at 5 kHz and one on the rough road)
        assert (err > 1.0).sum() <= max(1, int(0.02 * len(err))), (wheel, np.sort(err)[-3:])
        assert err.max() < 2.0, (wheel, err.max())
        assert np.median(err) < 0.5, (wheel, np.median(err))


@pytest.mark.parametrize("run", DEMO_RUNS)
def test_demo_each_method_finds_the_edges(demo_results, run):
    for wheel in WHEELS:
        res = demo_results[run, wheel]
        fast = res["truth"].speed_m_s.to_numpy() > MIN_SPEED
        for method, (lead, trail) in res["by_method"].items():
            err = np.concatenate([lead - res["lead_true"], trail - res["trail_true"]])[np.tile(fast, 2)]
            assert np.isfinite(err).mean() > 0.97, (wheel, method)
            assert np.nanmedian(np.abs(err)) < 1.2, (wheel, method, np.nanmedian(np.abs(err)))


def _contact_length_errors(res):
    truth = res["truth"]
    fast = truth.speed_m_s.to_numpy() > MIN_SPEED
    from_edges = (res["trail_true"] - res["lead_true"]) / res["fs"] * truth.omega_rad_s.to_numpy() * RADIUS_M
    ours = res["length"]
    err_table = np.abs(ours / truth.contact_length_m.to_numpy() - 1.0)[fast]
    err_edges = np.abs(ours / from_edges - 1.0)[fast]
    truth_self = np.abs(from_edges / truth.contact_length_m.to_numpy() - 1.0)[fast]
    return np.median(err_table), np.median(err_edges), np.median(truth_self)


@pytest.mark.parametrize("run", DEMO_RUNS)
def test_demo_contact_length(demo_results, run):
    for wheel in WHEELS:
        res = demo_results[run, wheel]
        goal = 0.01 if res["fs"] >= 5000 else 0.03
        mae_table, mae_edges, truth_self = _contact_length_errors(res)
        # against (t_trail - t_lead) * omega * R of the truth: the goal everywhere
        assert mae_edges <= goal, (wheel, mae_edges)
        # against truth contact_length_m: the goal where the truth's own edges reproduce its
        # contact_length_m to within the goal; elsewhere (rough road, RL braking: the truth's own
        # edges miss it by 1.4-4 %) no worse than the truth's own edges plus half a percent
        if truth_self <= goal:
            assert mae_table <= goal, (wheel, mae_table)
        else:
            assert mae_table <= truth_self + 0.005, (wheel, mae_table, truth_self)


@pytest.mark.parametrize("run", ["braking_40mph", "acceleration_10_45mph"])
def test_demo_radial_peak_diff_sign_follows_fx(demo_results, run):
    fx_all, pd_all = [], []
    for wheel in WHEELS:
        res = demo_results[run, wheel]
        fx = res["truth"].fx_n.to_numpy()
        big = np.abs(fx) > 500.0
        fx_all.append(fx[big])
        pd_all.append(res["peak_diff"][big])
    fx, pdiff = np.concatenate(fx_all), np.concatenate(pd_all)
    assert len(fx) >= 15
    assert np.mean(np.sign(pdiff) == np.sign(fx)) >= 0.98


def test_demo_radial_peak_diff_tracks_fx(demo_results):
    res = demo_results["braking_40mph", "FR"]
    fx = res["truth"].fx_n.to_numpy()
    ok = res["truth"].speed_m_s.to_numpy() > 8.0  # the peaks scale with omega^2: fixed speed band
    assert np.corrcoef(fx[ok], res["peak_diff"][ok])[0, 1] > 0.8


def test_demo_circ_sign_order_from_the_data(demo_campaign):
    """The circumferential method takes its sign order from the data: a reversed axis works too."""
    sig, truth, to_index = truth_and_clock(demo_campaign, "straight_30mph_30psi", "FR")
    revs, edges, _ = _features(sig)
    _, flipped, _ = _features(sig, circ=-sig.circ, revs=revs)
    j = _match(revs, to_index(truth.t_start_ns))
    for e in (edges, flipped):
        lead, trail = e.by_method["circ"]
        assert np.nanmedian(np.abs(lead[j] - to_index(truth.t_lead_ns))) < 1.0
        assert np.nanmedian(np.abs(trail[j] - to_index(truth.t_trail_ns))) < 1.0
    np.testing.assert_allclose(flipped.lead, edges.lead, atol=0.5)
    # forcing the wrong polarity puts the circumferential estimates off the edges
    wrong = contact_edges(
        sig.radial,
        -sig.circ,
        revs,
        sig.sample_rate_hz,
        angular_speed(revs, sig.sample_rate_hz),
        RADIUS_M,
        circ_polarity=1,
    )
    lead, _ = wrong.by_method["circ"]
    assert np.nanmedian(np.abs(lead[j] - to_index(truth.t_lead_ns))) > 1.0


def test_demo_edges_with_contact_fallback_revolutions(demo_campaign):
    sig, truth, to_index = truth_and_clock(demo_campaign, "lane_change_45mph_1k", "RL")
    fs = sig.sample_rate_hz
    revs = revolutions_from_contact(sig.radial, fs)
    edges = contact_edges(sig.radial, sig.circ, revs, fs, angular_speed(revs, fs), RADIUS_M)
    lead_true = to_index(truth.t_lead_ns)
    k = np.clip(np.searchsorted(lead_true, edges.lead), 1, len(lead_true) - 1)
    nearest = np.minimum(np.abs(edges.lead - lead_true[k - 1]), np.abs(edges.lead - lead_true[k]))
    assert np.isfinite(edges.lead).all()
    assert nearest.max() < 1.0


# ------------------------------------------------------------------------------------------------
# hand-made signals
# ------------------------------------------------------------------------------------------------


def _patch_signal(fs: float, omega: float, n_rev: int, half_deg: float, peak: float, seed: int = 0):
    """Radial (~omega^2 R outside, ~0 in a +-half_deg patch, bumps of ``peak`` (lead) and
    ``-peak`` (trail) relative size at the edges), circ (+ at lead, - at trail), revolutions and
    the true edge positions (where the radial crosses half its outside level)."""
    n = int(np.ceil(n_rev * 2 * np.pi / omega * fs)) + 10
    theta = 0.3 + omega * np.arange(n) / fs
    phase = np.mod(theta, 2 * np.pi) - np.pi  # patch centred at phase 0, resets at phase -pi
    half, width = np.radians(half_deg), np.radians(1.5)
    level = omega**2 * 0.3
    inside = 1.0 / (1.0 + np.exp(-(np.abs(phase) - half) / (0.5 * width)))
    bump_l = (1.0 + peak) * np.exp(-0.5 * ((phase + half + 3 * width) / width) ** 2)
    bump_t = (1.0 - peak) * np.exp(-0.5 * ((phase - half - 3 * width) / width) ** 2)
    rng = np.random.default_rng(seed)
    radial = level * (inside + 0.5 * (bump_l + bump_t)) + rng.normal(0, 0.005 * level, n)
    circ = (
        0.3
        * level
        * (np.exp(-0.5 * ((phase + half) / width) ** 2) - np.exp(-0.5 * ((phase - half) / width) ** 2))
    )
    resets = (np.arange(1, n_rev + 1) * 2 * np.pi - np.pi - 0.3 + np.pi) / omega * fs  # phase -pi
    resets = resets[resets < n - 1]
    revs = Revolutions(start=resets[:-1], end=resets[1:], glitch=np.zeros(len(resets) - 1, bool), method="x")
    centre = (resets[:-1] + resets[1:]) / 2
    half_samples = half / omega * fs
    return radial, circ, revs, centre - half_samples, centre + half_samples


@pytest.mark.parametrize("fs", [1000.0, 5000.0])
def test_hand_made_edges_and_length(fs):
    omega = 60.0
    radial, circ, revs, lead, trail = _patch_signal(fs, omega, 20, half_deg=11.0, peak=0.0)
    edges = contact_edges(radial, circ, revs, fs, omega, RADIUS_M)
    tol = 0.25 if fs < 2000 else 0.15  # linear interpolation of a crossing ~1 sample wide at 1 kHz
    np.testing.assert_allclose(edges.by_method["zero"][0], lead, atol=tol)
    np.testing.assert_allclose(edges.by_method["zero"][1], trail, atol=tol)
    np.testing.assert_allclose(edges.by_method["circ"][0], lead, atol=0.5)
    np.testing.assert_allclose(edges.lead, lead, atol=0.5)
    np.testing.assert_allclose(edges.trail, trail, atol=0.5)
    length = contact_length_m(edges, fs, omega, RADIUS_M)
    true_length = np.radians(22.0) * RADIUS_M
    np.testing.assert_allclose(np.median(length), true_length, rtol=0.03 if fs < 2000 else 0.01)
    np.testing.assert_allclose(
        contact_angle_deg(edges, fs, omega), np.degrees(omega * contact_time_s(edges, fs))
    )
    np.testing.assert_allclose(contact_time_s(edges, fs), (edges.trail - edges.lead) / fs)


def test_hand_made_without_circ_and_dead_channel():
    fs, omega = 5000.0, 40.0
    radial, circ, revs, lead, _ = _patch_signal(fs, omega, 10, half_deg=10.0, peak=0.0)
    edges = contact_edges(radial, None, revs, fs, omega, RADIUS_M)
    assert np.isnan(edges.by_method["circ"][0]).all()
    np.testing.assert_allclose(edges.lead, lead, atol=0.5)
    # a dead radial channel (noise only): no edges rather than invented ones
    dead = np.random.default_rng(0).normal(0.0, 1.0, len(radial))
    none = contact_edges(dead, circ, revs, fs, omega, RADIUS_M)
    assert np.isnan(none.lead).all() and np.isnan(none.trail).all()
    # no revolutions
    empty = Revolutions(np.zeros(0), np.zeros(0), np.zeros(0, bool), "x")
    assert len(contact_edges(radial, circ, empty, fs, omega, RADIUS_M).lead) == 0


@pytest.mark.parametrize("peak", [0.2, 0.0, -0.2])
def test_hand_made_radial_peak_diff(peak):
    fs, omega = 1000.0, 60.0
    radial, circ, revs, _, _ = _patch_signal(fs, omega, 20, half_deg=11.0, peak=peak)
    edges = contact_edges(radial, circ, revs, fs, omega, RADIUS_M)
    pdiff = radial_peak_diff(radial, edges, fs)
    # the bumps add 0.5 * (1 +- peak) * level at their centres: difference = peak * level
    level = omega**2 * 0.3
    expected = peak * level
    assert np.isfinite(pdiff).all()
    # sub-sample peak heights: within 5 % of the level although the bumps are ~2 samples wide
    assert np.abs(np.median(pdiff) - expected) < 0.05 * level
    if peak:
        assert (np.sign(pdiff) == np.sign(peak)).all()


def test_radial_peak_diff_without_edges_is_nan():
    nan = np.full(3, np.nan)
    pdiff = radial_peak_diff(np.ones(100), ContactEdges(lead=nan, trail=nan), 1000.0)
    assert pdiff.shape == (3,) and np.isnan(pdiff).all()
