"""Signal-to-noise ratio of the tire signals against a no-excitation record (seed 001 section 3.3.1).

The thesis records the sensors with the vehicle parked (engine, DAQ and the DC-AC converter on, no
excitation of the accelerometers), then runs at 10 mph and compares the band power of each axis in
2-200 Hz, the band holding the rotation harmonics and the tire modes up to the speeds of interest.
Band power here is the Welch power spectral density integrated over the band, so it does not depend
on the sample rate or the record length: a 1 kHz run can be compared with a 5 kHz noise record.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

__all__ = ["band_power", "snr_db"]


def band_power(
    x: np.ndarray,
    sample_rate_hz: float,
    band_hz: tuple[float, float] = (2.0, 200.0),
    segment_s: float = 1.0,
) -> float:
    """Power of ``x`` in a frequency band: its Welch PSD integrated over the band.

    Args:
        x: the signal, any unit U (m/s^2 for the accelerometers), shape (n,); NaNs are dropped.
        sample_rate_hz: its sample rate, Hz.
        band_hz: (low, high) band edges, Hz; ``high`` must not exceed the Nyquist frequency.
        segment_s: Welch segment length, s (Hann window, 50 % overlap, mean removed); sets the
            frequency resolution 1 / segment_s, the same at any sample rate.

    Returns:
        Band power, U^2 (the mean square the signal would have after an ideal band-pass).

    Raises:
        ValueError: band outside (0, Nyquist], or fewer than two samples.
    """
    lo, hi = float(band_hz[0]), float(band_hz[1])
    if not 0 <= lo < hi:
        raise ValueError(f"bad band {band_hz}")
    if hi > sample_rate_hz / 2 * (1 + 1e-9):
        raise ValueError(f"band {band_hz} Hz reaches past the Nyquist frequency of {sample_rate_hz} Hz")
    v = np.asarray(x, dtype=np.float64)
    v = v[np.isfinite(v)]
    if len(v) < 2:
        raise ValueError("need at least two samples")
    nperseg = max(2, min(len(v), round(segment_s * sample_rate_hz)))
    freq, psd = signal.welch(v, fs=sample_rate_hz, window="hann", nperseg=nperseg, detrend="constant")
    # integrate with each bin weighted by the part of its width [f - df/2, f + df/2] inside the band
    df = freq[1] - freq[0]
    left = np.clip(freq - df / 2, lo, hi)
    right = np.clip(freq + df / 2, lo, hi)
    return float(np.sum(psd * (right - left)))


def snr_db(
    signal_x: np.ndarray,
    noise_x: np.ndarray,
    sample_rate_hz: float,
    band_hz: tuple[float, float] = (2.0, 200.0),
    noise_sample_rate_hz: float | None = None,
    segment_s: float = 1.0,
) -> float:
    """SNR of a running segment against a no-excitation segment of the same sensor, dB.

    ``10 log10(P_signal / P_noise)`` with P the :func:`band_power` of each record in ``band_hz``.

    Args:
        signal_x: the sensor while running, unit U (e.g. m/s^2), shape (n,).
        noise_x: the same sensor without excitation (parked), unit U, shape (m,).
        sample_rate_hz: sample rate of ``signal_x``, Hz.
        band_hz: (low, high) band, Hz (2-200 Hz in the thesis).
        noise_sample_rate_hz: sample rate of ``noise_x``, Hz, when it differs (default: the same).
        segment_s: Welch segment length, s.

    Returns:
        SNR, dB; +inf when the noise record has no power in the band.
    """
    fs_noise = sample_rate_hz if noise_sample_rate_hz is None else noise_sample_rate_hz
    p_signal = band_power(signal_x, sample_rate_hz, band_hz, segment_s)
    p_noise = band_power(noise_x, fs_noise, band_hz, segment_s)
    if p_noise <= 0:
        return float("inf")
    if p_signal <= 0:
        return float("-inf")
    return float(10.0 * np.log10(p_signal / p_noise))
