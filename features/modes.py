"""Circumferential tire modes per steady-state window (seed 001 section 3.7).

The circumferential signal of a rolling tire is a comb of rotation harmonics (the once-per-revolution
contact-patch signature, spacing f_rot = V / (2 pi R)) on top of a broadband response to the road,
shaped by the tire's circumferential resonances. The resonances appear as humps of the spectrum;
their frequencies rise with inflation pressure (and, less, with speed), so the first mode frequency
is a pressure indicator when speed is constant, the vehicle runs straight and the load is steady.

Method (thesis section 3.7.2): pick windows of constant speed and no steering
(:func:`steady_windows`); take a Welch spectrum of the circumferential signal over the window's
revolutions; join the peaks of the comb with an envelope (peak hold, then a moving average, both
over a span wider than the harmonic spacing) (:func:`mode_spectrum`); read the first mode (and the
next ones where they stand out) as the prominent maxima of the envelope, with a quadratic fit over the
top of each hump for a sub-bin frequency (:func:`find_modes`); :func:`mode_table` does all windows.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage, signal

__all__ = [
    "MODE_COLUMNS",
    "find_modes",
    "mode_spectrum",
    "mode_table",
    "steady_windows",
]

MODE_COLUMNS = ("window", "start", "end", "speed_m_s", "mode", "freq_hz", "power_db")


def steady_windows(
    time_s: np.ndarray,
    speed_m_s: np.ndarray,
    steer_rad: np.ndarray | None = None,
    window_s: float = 3.0,
    max_speed_change_m_s: float = 0.5,
    max_steer_rad: float = 0.05,
    min_speed_m_s: float = 3.0,
    max_gap_s: float | None = None,
) -> np.ndarray:
    """Windows of constant speed and no steering, as (start, end) sample index rows.

    Args:
        time_s: sample times, s, increasing, shape (n,) (any origin).
        speed_m_s: vehicle speed on the same time base, m/s, shape (n,).
        steer_rad: steering (wheel) angle on the same time base, rad, shape (n,); None: not checked.
        window_s: length of a window, s. Each stretch of samples that qualifies is tiled from its
            start with consecutive, non-overlapping windows of this length (a shorter rest is dropped).
        max_speed_change_m_s: largest speed range (max - min) allowed inside a window, m/s.
        max_steer_rad: largest |steer| allowed at any sample of a window, rad.
        min_speed_m_s: lowest speed allowed at any sample of a window, m/s.
        max_gap_s: a time step longer than this breaks a stretch (a dropout); default 1.5 x the
            median sample interval.

    Returns:
        int64 array of shape (n_windows, 2): ``start`` (inclusive) and ``end`` (exclusive) sample
        indices, so a window's samples are ``x[start:end]``. Empty (0, 2) when none qualifies.
    """
    t = np.asarray(time_s, dtype=np.float64)
    v = np.asarray(speed_m_s, dtype=np.float64)
    n = len(t)
    empty = np.zeros((0, 2), dtype=np.int64)
    if n < 2 or len(v) != n:
        if len(v) != n:
            raise ValueError("time_s and speed_m_s must have the same length")
        return empty
    ok = np.isfinite(t) & np.isfinite(v) & (v >= min_speed_m_s)
    if steer_rad is not None:
        s = np.asarray(steer_rad, dtype=np.float64)
        if len(s) != n:
            raise ValueError("steer_rad must be on the time base of time_s")
        ok &= np.isfinite(s) & (np.abs(s) <= max_steer_rad)
    dt = np.diff(t)
    gap = 1.5 * float(np.median(dt)) if max_gap_s is None else float(max_gap_s)
    # a stretch: consecutive qualifying samples with no dropout between them
    joined = np.concatenate(([False], ok[1:] & ok[:-1] & (dt <= gap)))  # sample i joins i - 1
    seg_start = np.flatnonzero(ok & ~joined)
    seg_end = np.flatnonzero(ok & ~np.concatenate((joined[1:], [False]))) + 1
    if len(seg_start) == 0:
        return empty
    # tile each stretch with windows of window_s (by time, so uneven sampling is handled)
    t_first = t[seg_start]
    t_stop = t[seg_end - 1] + np.median(dt)  # a stretch covers its last sample's interval too
    n_win = np.floor((t_stop - t_first) / window_s + 1e-9).astype(np.int64)
    keep = n_win > 0
    seg_start, seg_end, t_first, n_win = seg_start[keep], seg_end[keep], t_first[keep], n_win[keep]
    if n_win.sum() == 0:
        return empty
    seg_of = np.repeat(np.arange(len(n_win)), n_win)
    k = np.arange(n_win.sum()) - np.repeat(np.cumsum(n_win) - n_win, n_win)
    t0 = t_first[seg_of] + k * window_s
    start = np.searchsorted(t, t0 - 1e-12, side="left")
    end = np.searchsorted(t, t0 + window_s - 1e-12, side="left")
    end = np.minimum(end, seg_end[seg_of])
    good = end - start >= 2
    start, end = start[good], end[good]
    if len(start) == 0:
        return empty
    # speed range inside each window (reduceat over [start, end) boundaries)
    bounds = np.stack((start, end), axis=1).ravel()
    vmax = np.maximum.reduceat(np.append(v, v[-1]), bounds)[::2]
    vmin = np.minimum.reduceat(np.append(v, v[-1]), bounds)[::2]
    steady = (vmax - vmin) <= max_speed_change_m_s
    return np.stack((start[steady], end[steady]), axis=1).astype(np.int64)


def _envelope_db(power_db: np.ndarray, span_bins: int) -> np.ndarray:
    """Peak hold then moving average over ``span_bins`` along the last axis."""
    if span_bins <= 1:
        return power_db
    held = ndimage.maximum_filter1d(power_db, span_bins, axis=-1, mode="nearest")
    return ndimage.uniform_filter1d(held, span_bins, axis=-1, mode="nearest")


def mode_spectrum(
    circ: np.ndarray,
    sample_rate_hz: float,
    start: int = 0,
    end: int | None = None,
    nperseg: int | None = None,
    segment_s: float = 0.25,
    overlap: float = 0.5,
    envelope_span_hz: float | None = None,
    rotation_hz: float | None = None,
    span_per_rotation: float = 1.5,
    default_span_hz: float = 10.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Welch spectrum of ``circ[start:end]`` and its envelope joining the comb's peaks.

    The spectrum is a Welch average (Hann segments of ``nperseg`` samples, ``overlap`` fraction
    overlapping, mean removed) of the window, in dB re 1 (m/s^2)^2/Hz. The envelope is a peak hold
    over ``span`` followed by a moving average over the same span: with span wider than the rotation
    harmonic spacing every span holds a harmonic peak, so the comb becomes a smooth curve through its
    peaks on which the modal humps stand out.

    Args:
        circ: circumferential acceleration, m/s^2 (any calibrated tire axis works).
        sample_rate_hz: sample rate, Hz.
        start, end: the window, sample indices (end exclusive; None: to the end).
        nperseg: Welch segment length, samples; default ``round(segment_s * sample_rate_hz)``
            (clipped to the window length).
        segment_s: Welch segment length in seconds when ``nperseg`` is None, s.
        overlap: overlap of consecutive segments, fraction of a segment (0 <= overlap < 1).
        envelope_span_hz: span of the envelope, Hz; 0 returns the raw Welch spectrum. Default:
            ``span_per_rotation`` x ``rotation_hz`` when that is given, else ``default_span_hz``;
            never narrower than three frequency bins.
        rotation_hz: the wheel's rotation frequency (V / (2 pi R)) over the window, Hz, if known.
        span_per_rotation: envelope span in units of the harmonic spacing.
        default_span_hz: span used when the rotation frequency is neither given nor found, Hz.

    Returns:
        ``(freq_hz, power_db)``: frequencies, Hz, and the envelope (or raw spectrum), dB re
        1 (m/s^2)^2/Hz, both shape (nperseg // 2 + 1,).
    """
    x = np.asarray(circ[start:end], dtype=np.float64)
    if len(x) < 8:
        raise ValueError(f"window of {len(x)} samples is too short for a spectrum")
    seg = round(segment_s * sample_rate_hz) if nperseg is None else int(nperseg)
    seg = max(8, min(seg, len(x)))
    freq, psd = signal.welch(
        x, fs=sample_rate_hz, window="hann", nperseg=seg, noverlap=int(overlap * seg), detrend="constant"
    )
    power_db = 10.0 * np.log10(np.maximum(psd, np.finfo(np.float64).tiny))
    span_hz = envelope_span_hz
    if span_hz is None:
        known = rotation_hz is not None and np.isfinite(rotation_hz) and rotation_hz > 0
        span_hz = span_per_rotation * rotation_hz if known else default_span_hz
    if span_hz <= 0:
        return freq, power_db
    df = freq[1] - freq[0]
    span_bins = max(3, round(span_hz / df))
    return freq, _envelope_db(power_db, span_bins)


def find_modes(
    freq_hz: np.ndarray,
    envelope_db: np.ndarray,
    f_range_hz: tuple[float, float] = (15.0, 400.0),
    max_modes: int = 3,
    min_prominence_db: float = 2.0,
    fit_db: float = 3.0,
) -> list[tuple[float, float]]:
    """Mode frequencies and powers: the prominent maxima of a spectrum envelope, lowest first.

    A maximum counts as a mode when it lies inside ``f_range_hz`` and stands ``min_prominence_db``
    above the higher of the two minima that separate it from higher ground (scipy's prominence).
    Its frequency and power come from a least-squares parabola over the top of the hump (the bins
    within ``fit_db`` of the maximum, taken symmetrically about it and at least three), which is
    steadier than the three-point vertex on a broad, noisy hump.

    Args:
        freq_hz: frequencies, Hz, increasing and evenly spaced, shape (n,).
        envelope_db: the envelope (or any spectrum) in dB, shape (n,).
        f_range_hz: (low, high) frequency range searched, Hz.
        max_modes: at most this many modes are returned (the lowest ones).
        min_prominence_db: least prominence of a mode, dB.
        fit_db: depth of the top of a hump used for the parabola, dB.

    Returns:
        ``[(freq_hz, power_db), ...]``, mode 1 first (the lowest frequency); empty when no maximum
        in range is prominent enough.
    """
    f = np.asarray(freq_hz, dtype=np.float64)
    e = np.asarray(envelope_db, dtype=np.float64)
    if len(f) < 3 or max_modes <= 0:
        return []
    # (a flat top, as peak hold makes, is reported at its middle)
    peaks, props = signal.find_peaks(e, prominence=min_prominence_db)
    if len(peaks) == 0:
        return []
    inside = (f[peaks] >= f_range_hz[0]) & (f[peaks] <= f_range_hz[1])
    peaks = peaks[inside][:max_modes]
    bases_left = props["left_bases"][inside][:max_modes]
    bases_right = props["right_bases"][inside][:max_modes]
    out: list[tuple[float, float]] = []
    idx = np.arange(len(e))
    for p, lb, rb in zip(peaks, bases_left, bases_right, strict=True):
        top = e[p]
        # contiguous bins around p within fit_db of the top, not past the hump's bases
        above = (e >= top - fit_db) & (idx >= lb) & (idx <= rb)
        below_left = np.flatnonzero(~above[: p + 1])
        below_right = np.flatnonzero(~above[p:])
        lo = below_left[-1] + 1 if len(below_left) else 0
        hi = p + below_right[0] - 1 if len(below_right) else len(e) - 1
        half = max(1, min(p - lo, hi - p))  # symmetric about the top: a sloping flank biases less
        lo, hi = max(p - half, 0), min(p + half, len(e) - 1)
        ff, ee = f[lo : hi + 1], e[lo : hi + 1]
        if len(ff) >= 3:
            x0 = f[p]
            c2, c1, c0 = np.polyfit(ff - x0, ee, 2)
            if c2 < 0:
                dx = -c1 / (2 * c2)
                if abs(dx) <= 0.5 * (ff[-1] - ff[0]):
                    out.append((float(x0 + dx), float(c0 - c1 * c1 / (4 * c2))))
                    continue
        out.append((float(f[p]), float(top)))
    return out


def mode_table(
    circ: np.ndarray,
    sample_rate_hz: float,
    windows: np.ndarray,
    speed_m_s: np.ndarray,
    radius_m: float | None = None,
    f_range_hz: tuple[float, float] = (15.0, 400.0),
    max_modes: int = 3,
    min_prominence_db: float = 2.0,
    fit_db: float = 3.0,
    segment_s: float = 0.25,
    overlap: float = 0.5,
    span_per_rotation: float = 1.5,
    default_span_hz: float = 10.0,
) -> dict[str, np.ndarray]:
    """The modes of every window: the rows of the contract table ``features/modes``.

    Args:
        circ: circumferential acceleration, m/s^2, shape (n,).
        sample_rate_hz: its sample rate, Hz.
        windows: (n_windows, 2) sample index rows (start inclusive, end exclusive), e.g. from
            :func:`steady_windows`.
        speed_m_s: vehicle speed on the time base of ``circ``, m/s, shape (n,).
        radius_m: wheel radius, m; with it the envelope span follows the harmonic spacing
            V / (2 pi R) of each window (recommended), without it ``default_span_hz`` is used, which
            suits harmonic spacings up to about ``default_span_hz / span_per_rotation``.
        f_range_hz, max_modes, min_prominence_db, fit_db: see :func:`find_modes`.
        segment_s, overlap, span_per_rotation, default_span_hz: see :func:`mode_spectrum`.

    Returns:
        dict of equal-length arrays, one row per window and mode found: ``window`` (row of
        ``windows``), ``start``, ``end`` (sample indices), ``speed_m_s`` (mean over the window, m/s),
        ``mode`` (1, 2, ...), ``freq_hz`` (Hz), ``power_db`` (dB re 1 (m/s^2)^2/Hz). A window in which
        no mode is found has no row.
    """
    w = np.asarray(windows, dtype=np.int64).reshape(-1, 2)
    v = np.asarray(speed_m_s, dtype=np.float64)
    if len(w):
        csum = np.concatenate(([0.0], np.cumsum(np.nan_to_num(v))))
        mean_v = (csum[w[:, 1]] - csum[w[:, 0]]) / np.maximum(w[:, 1] - w[:, 0], 1)
    else:
        mean_v = np.zeros(0)
    cols: dict[str, list] = {name: [] for name in MODE_COLUMNS}
    # one spectrum per window: windows are several revolutions long, so this loop is short
    for i, (a, b) in enumerate(w):
        rot = mean_v[i] / (2 * np.pi * radius_m) if radius_m else None
        freq, env = mode_spectrum(
            circ,
            sample_rate_hz,
            int(a),
            int(b),
            segment_s=segment_s,
            overlap=overlap,
            rotation_hz=rot,
            span_per_rotation=span_per_rotation,
            default_span_hz=default_span_hz,
        )
        modes = find_modes(freq, env, f_range_hz, max_modes, min_prominence_db, fit_db)
        for m, (fm, pm) in enumerate(modes, start=1):
            cols["window"].append(i)
            cols["start"].append(a)
            cols["end"].append(b)
            cols["speed_m_s"].append(mean_v[i])
            cols["mode"].append(m)
            cols["freq_hz"].append(fm)
            cols["power_db"].append(pm)
    dtypes = {"window": np.int64, "start": np.int64, "end": np.int64, "mode": np.int64}
    return {name: np.asarray(vals, dtype=dtypes.get(name, np.float64)) for name, vals in cols.items()}
