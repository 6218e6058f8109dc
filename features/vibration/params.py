"""Tuning of the vibration family (``[vibration]`` in campaign.toml); units in the names."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace


@dataclass(frozen=True)
class VibrationParams:
    grid_rate_hz: float = 256.0  # the compensated wheel speed's uniform grid (a multiple of kalman_rate_hz)
    tooth_memory_revs: float = 200.0  # the tooth calibration's memory, revolutions
    calibration_s: float = 60.0  # the first seconds learn each wheel's nominal mode frequency and PSD peak
    band_low_hz: float = 32.0  # the torsional mode's band (one Nyquist zone of kalman_rate_hz)
    band_high_hz: float = 48.0
    fft_batch_s: float = 30.0  # seed 002: batches of 30 s
    rls_memory_s: float = 2.0
    kalman_rate_hz: float = 32.0
    kalman_q: float = 1e-4
    output_rate_hz: float = 10.0  # the trackers' output in the modes table
    # a deflation: the mode frequency this far below its nominal (Hz) for hold_s; per method
    fft_warn_hz: float = 2.5  # the batches are noisy: a 30 % loss (seed 002: 30 % realistic with FFT)
    rls_warn_hz: float = 1.5
    kalman_warn_hz: float = 1.2
    track_smooth_s: float = 2.0  # the RLS and Kalman frequencies are averaged over this before the decision
    hold_s: float = 2.0
    mode_drop_per_loss: float = 0.45  # relative frequency drop per unit pressure-loss fraction (1)
    imbalance_change: float = 1e-4  # change of the tooth offsets' first harmonic that is an unbalance (1)
    psd_window_s: float = 10.0
    psd_loss_warn: float = 0.5  # a corner's PSD peak this much below its calibration: deflated (1)

    @classmethod
    def from_config(cls, section: Mapping[str, float]) -> VibrationParams:
        return replace(cls(), **dict(section))


PARAM_KEYS = tuple(f.name for f in fields(VibrationParams))
