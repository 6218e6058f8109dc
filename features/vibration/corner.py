"""Corner vertical dynamics from the hub accelerometers: seed 000 §2.2.

A quarter car (sprung mass ms, unsprung mus, suspension ks / cs, tire kt) has two resonances; a
deflated tire is a softer kt, which lowers the unsprung-mass resonance (about 10-12 Hz) and its
height. The Welch power spectral density of each corner's hub (unsprung) acceleration over windows,
its peak in the band and the peak's loss against the calibration tell which corner lost pressure
(seed 000 fig. 16: the deflated corner loses about 73 % of its PSD peak, the others under about 2 %).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

UNSPRUNG_BAND_HZ = (6.0, 18.0)


@dataclass(frozen=True)
class PsdPeaks:
    """Per window (centre time, ns): the PSD peak's frequency (Hz) and height ((m/s^2)^2/Hz)."""

    time_ns: np.ndarray
    freq_hz: np.ndarray
    peak: np.ndarray


def psd_peaks(
    time_ns: np.ndarray,
    acc: np.ndarray,
    fs: float,
    window_s: float = 10.0,
    band_hz: tuple[float, float] = UNSPRUNG_BAND_HZ,
) -> PsdPeaks:
    """The Welch PSD (2 s segments, half overlap) of each ``window_s`` of the hub acceleration (m/s^2)
    and its peak in ``band_hz``, smoothed over three bins so one noisy bin does not make the peak."""
    n = int(window_s * fs)
    times, freqs, peaks = [], [], []
    for start in range(0, len(acc) - n + 1, n):
        chunk = acc[start : start + n]
        f, pxx = signal.welch(chunk - np.mean(chunk), fs=fs, nperseg=min(n, int(2.0 * fs)))
        smooth = np.convolve(pxx, np.ones(3) / 3.0, mode="same")
        inside = np.flatnonzero((f >= band_hz[0]) & (f <= band_hz[1]))
        k = inside[np.argmax(smooth[inside])]
        times.append(int(time_ns[start + n // 2]))
        freqs.append(float(f[k]))
        peaks.append(float(smooth[k]))
    return PsdPeaks(np.asarray(times, dtype=np.int64), np.asarray(freqs), np.asarray(peaks))


def peak_loss(peaks: PsdPeaks, calibration_end_ns: int) -> np.ndarray:
    """Each window's loss of PSD peak height against the mean of the windows before
    ``calibration_end_ns`` (1: 0.73 is the seed's 73 %); NaN without a calibration window."""
    before = peaks.peak[peaks.time_ns < calibration_end_ns]
    if len(before) == 0:
        return np.full(len(peaks.peak), np.nan)
    return 1.0 - peaks.peak / float(np.mean(before))
