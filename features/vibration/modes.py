"""The tire's torsional vibration mode in the wheel speed, three ways (seed 002 §4).

The most distinct mode of a tire in the wheel speed lies at 40-50 Hz and falls with the pressure. On
the compensated wheel speed (:mod:`features.vibration.teeth`) on a uniform grid:

- ``fft_mode``: a smoothed periodogram (Welch) over batches (30 s in the seed), the peak in the band
  with a parabolic sub-bin estimate;
- ``ar2_rls``: the second-order model v_t = e_t / (1 + a1 q^-1 + a2 q^-2) on the band-passed speed,
  tracked by recursive least squares with forgetting at the grid rate (>= 100 Hz);
- ``ar2_kalman``: the same model's parameters as a random walk in a Kalman filter run at a low rate:
  the band-passed speed is taken at ``rate_hz`` (32 Hz by default, from a 256 Hz grid), which folds
  the mode's band (one Nyquist zone: rate_hz to 1.5 rate_hz) down to 0-rate_hz/2 without overlap, so
  the filter runs on an eighth of the samples and the frequency unfolds exactly (the seed runs its
  filter at 20 Hz).

The mode frequency from (a1, a2) at sample rate fs: the poles z = r exp(+/- i theta) of
z^2 + a1 z + a2, f = theta fs / (2 pi).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from features.kalman import FilterTuning, track

BAND_HZ = (32.0, 48.0)  # where the torsional mode of a passenger-car tire lies, Hz


@dataclass(frozen=True)
class ModeTrack:
    """The mode frequency (Hz) over time (ns) from one method; ``power`` its strength where the
    method gives one (dB for the periodogram, else NaN)."""

    time_ns: np.ndarray
    freq_hz: np.ndarray
    power: np.ndarray


def band_pass(v: np.ndarray, fs: float, band_hz: tuple[float, float] = BAND_HZ) -> np.ndarray:
    """The speed band-passed to the mode's band (4th-order Butterworth, zero phase), rad/s."""
    sos = signal.butter(4, band_hz, btype="bandpass", fs=fs, output="sos")
    return signal.sosfiltfilt(sos, v - np.mean(v))


def ar2_frequency_hz(a1: np.ndarray, a2: np.ndarray, fs: float) -> np.ndarray:
    """Frequency (Hz) of the complex pole pair of 1 + a1 q^-1 + a2 q^-2 at sample rate ``fs``; NaN
    where the poles are real (no resonance)."""
    a1, a2 = np.asarray(a1, dtype=float), np.asarray(a2, dtype=float)
    radius = np.sqrt(np.clip(a2, 0.0, None))
    cos_theta = np.divide(-a1, 2.0 * radius, out=np.full(a1.shape, np.nan), where=radius > 0)
    resonant = np.abs(cos_theta) < 1.0
    return np.where(resonant, np.arccos(np.clip(cos_theta, -1.0, 1.0)) * fs / (2.0 * np.pi), np.nan)


def fft_mode(
    time_ns: np.ndarray,
    v: np.ndarray,
    fs: float,
    batch_s: float = 30.0,
    band_hz: tuple[float, float] = BAND_HZ,
    smooth_hz: float = 2.0,
) -> ModeTrack:
    """The peak in ``band_hz`` of each batch's smoothed periodogram (Welch, 4 s segments, half overlap,
    then a moving mean over ``smooth_hz`` across frequency: the mode is a broad peak, a few Hz wide,
    whose raw maximum wanders with the noise), with a parabolic sub-bin estimate, at each batch's centre."""
    n = int(batch_s * fs)
    times, freqs, powers = [], [], []
    nperseg = min(n, int(4.0 * fs))
    for start in range(0, len(v) - n + 1, n):
        chunk = v[start : start + n]
        f, pxx = signal.welch(chunk - np.mean(chunk), fs=fs, nperseg=nperseg, detrend="linear")
        width = max(1, round(smooth_hz / (f[1] - f[0])))
        smooth = np.convolve(pxx, np.ones(width) / width, mode="same")
        inside = np.flatnonzero((f >= band_hz[0]) & (f <= band_hz[1]))
        k = inside[np.argmax(smooth[inside])]
        shift = 0.0
        if 0 < k < len(smooth) - 1:  # parabola through the peak bin and its neighbours (in dB)
            a, b, c = (10.0 * np.log10(smooth[k + d] + 1e-300) for d in (-1, 0, 1))
            denom = a - 2.0 * b + c
            shift = 0.5 * (a - c) / denom if denom != 0 else 0.0
        freqs.append(f[k] + shift * (f[1] - f[0]))
        powers.append(10.0 * np.log10(smooth[k] + 1e-300))
        times.append(int(time_ns[start + n // 2]))
    return ModeTrack(np.asarray(times, dtype=np.int64), np.asarray(freqs), np.asarray(powers))


def ar2_rls(time_ns: np.ndarray, v: np.ndarray, fs: float, memory_s: float = 2.0) -> ModeTrack:
    """AR(2) parameters of the band-passed speed ``v`` by recursive least squares with forgetting
    (memory ``memory_s``), and the mode frequency at every sample. A loop over plain floats."""
    lam = 1.0 - 1.0 / max(memory_s * fs, 2.0)
    x = v.tolist()
    n = len(x)
    a1s, a2s = [math.nan] * n, [math.nan] * n
    a1, a2 = -2.0 * math.cos(2.0 * math.pi * 40.0 / fs), 0.99  # a start near the band's middle
    p11, p12, p22 = 1e3, 0.0, 1e3
    for t in range(2, n):
        f1, f2 = -x[t - 1], -x[t - 2]
        h1 = p11 * f1 + p12 * f2
        h2 = p12 * f1 + p22 * f2
        s = lam + f1 * h1 + f2 * h2
        e = x[t] - (f1 * a1 + f2 * a2)
        k1, k2 = h1 / s, h2 / s
        a1 += k1 * e
        a2 += k2 * e
        p11 = (p11 - k1 * h1) / lam
        p12 = (p12 - k1 * h2) / lam
        p22 = (p22 - k2 * h2) / lam
        a1s[t], a2s[t] = a1, a2
    freq = ar2_frequency_hz(np.asarray(a1s), np.asarray(a2s), fs)
    return ModeTrack(np.asarray(time_ns, dtype=np.int64), freq, np.full(n, np.nan))


def ar2_kalman(
    time_ns: np.ndarray,
    v: np.ndarray,
    fs: float,
    rate_hz: float = 32.0,
    q: float = 1e-6,
    band_hz: tuple[float, float] = BAND_HZ,
) -> ModeTrack:
    """AR(2) parameters of the band-passed speed taken at ``rate_hz`` (the mode's band must lie in the
    Nyquist zone [rate_hz, 1.5 rate_hz]: it folds to [0, rate_hz / 2]), as random walks (variance ``q``
    per step, relative to the signal's power) in the Kalman filter of :mod:`features.kalman`; the
    folded frequency is unfolded to rate_hz + f."""
    step = max(1, round(fs / rate_hz))
    actual = fs / step
    if not (actual <= band_hz[0] and band_hz[1] <= 1.5 * actual):
        raise ValueError(f"band {band_hz} Hz is not inside the Nyquist zone [{actual}, {1.5 * actual}] Hz")
    x = v[::step] / max(float(np.std(v)), 1e-12)
    t = np.asarray(time_ns, dtype=np.int64)[::step]
    y, f1, f2 = x[2:], -x[1:-1], -x[:-2]
    tuning = FilterTuning(q1=q, q2=q, r=1.0, x0=(0.0, 0.5), p0=(1.0, 1.0))
    out = track(y, f1, f2, np.ones(len(y), dtype=bool), tuning)
    folded = ar2_frequency_hz(out.x1, out.x2, actual)
    return ModeTrack(t[2:], actual + folded, np.full(len(y), np.nan))
