"""Vibrations of a corner: the tire's torsional mode and an unbalance in the wheel speed, and the
quarter car's vertical accelerations (seeds 002 section 4 and 000 section 2.2).

- Torsional mode (seed 002, figs. 5, 7-9): the rim against the belt, a 2nd-order resonator at
  :func:`~datasets.tire.torsional_mode_hz` (p) (42 Hz at 30 psi, falling with pressure), damping ratio
  :data:`TORSIONAL_DAMPING_RATIO`, driven by the road's vertical velocity under the wheel (white in time
  over an ISO 8608 road of waviness 2). Its output is a wheel-speed perturbation,
  :data:`TORSIONAL_GAIN_RAD_PER_M` rad/s per m/s of road velocity at the resonance: about 0.03 rad/s rms
  on a class B road at 100 km/h, a tenth of the speed ripple of the tooth errors (0.25 rad/s rms), whose
  lines stand several times over the mode in the uncompensated spectrum (seed 002 figs. 4-5).
- Unbalance: a mass m (kg) at the rim radius :data:`RIM_RADIUS_M` spins with the wheel; its centrifugal
  force m r_rim omega^2 rotates with the wheel, and its longitudinal component deflects the tire
  longitudinally (stiffness :data:`TIRE_LONGITUDINAL_STIFFNESS_N_M`), which turns the wheel against its
  contact patch by dtheta = m r_rim omega^2 / (k_x R) cos(theta + phi) rad (R the nominal radius): the
  once-per-revolution speed modulation has the amplitude m r_rim omega^3 / (k_x R) rad/s. 30 g at 100 km/h
  (omega 88 rad/s): 7.0e-4 rad (about twice the tooth errors' std of a 48-tooth wheel) and 0.062 rad/s.
- Quarter car per corner (seed 000 section 2.2): sprung mass a quarter of the car, unsprung
  :data:`UNSPRUNG_MASS_KG`, suspension :data:`SUSPENSION_STIFFNESS_N_M` and :data:`SUSPENSION_DAMPING_N_S_M`,
  tire stiffness kt(p) = Rhyne's :func:`~datasets.tire.vertical_stiffness_n_m` scaled so that 35 psi gives
  :data:`TIRE_STIFFNESS_35PSI_N_M`; outputs the hub (unsprung) and body (sprung) vertical accelerations.

Parameters that change over a run (pressure) are held over blocks of :data:`BLOCK_S`; each block's filter
starts from the previous output and input history (:func:`scipy.signal.lfiltic`), so the response is
continuous.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import signal

from datasets import tire as tire_model
from datasets.params import TireParams

PSI_TO_KPA = 6.894757
TORSIONAL_DAMPING_RATIO = 0.06
TORSIONAL_GAIN_RAD_PER_M = 0.4  # wheel speed (rad/s) per road vertical velocity (m/s), at the resonance
RIM_RADIUS_M = 0.1905  # a 15-inch rim: where a balancing weight sits
TIRE_LONGITUDINAL_STIFFNESS_N_M = 2.0e5  # hub against contact patch, along the wheel
TIRE_STIFFNESS_35PSI_N_M = 293_864.0  # seed 000: kt at 35 psi
UNSPRUNG_MASS_KG = 75.0
SUSPENSION_STIFFNESS_N_M = 40_000.0
SUSPENSION_DAMPING_N_S_M = 3_500.0
BLOCK_S = 0.1  # a varying parameter is held this long
RESONANCE_GRID_HZ = np.linspace(0.5, 40.0, 7901)  # 0.005 Hz steps
RESONANCE_TABLE_POINTS = 101


@dataclass(frozen=True)
class QuarterCar:
    """One corner: masses (kg), suspension stiffness (N/m) and damping (N s/m)."""

    sprung_mass_kg: float
    unsprung_mass_kg: float = UNSPRUNG_MASS_KG
    suspension_stiffness_n_m: float = SUSPENSION_STIFFNESS_N_M
    suspension_damping_n_s_m: float = SUSPENSION_DAMPING_N_S_M


def tire_stiffness_n_m(pressure_kpa: np.ndarray | float, tire: TireParams) -> np.ndarray:
    """Vertical tire stiffness kt, N/m: Rhyne's formula scaled to 293 864 N/m at 35 psi (seed 000)."""
    scale = TIRE_STIFFNESS_35PSI_N_M / tire_model.vertical_stiffness_n_m(35.0 * PSI_TO_KPA, tire)
    return tire_model.vertical_stiffness_n_m(pressure_kpa, tire) * scale


def quarter_car_tf(corner: QuarterCar, kt_n_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous transfer functions from road elevation (m) to (body, hub) vertical acceleration
    (m/s^2): numerators shape (2, 5), the common denominator shape (5,)."""
    ms, mu = corner.sprung_mass_kg, corner.unsprung_mass_kg
    ks, cs = corner.suspension_stiffness_n_m, corner.suspension_damping_n_s_m
    a = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-ks / ms, -cs / ms, ks / ms, cs / ms],
            [0.0, 0.0, 0.0, 1.0],
            [ks / mu, cs / mu, -(ks + kt_n_m) / mu, -cs / mu],
        ]
    )
    b = np.array([[0.0], [0.0], [0.0], [kt_n_m / mu]])
    c = np.array([a[1], a[3]])
    d = np.array([[0.0], [kt_n_m / mu]])
    return signal.ss2tf(a, b, c, d)


def hub_response(corner: QuarterCar, kt_n_m: float, freq_hz: np.ndarray) -> np.ndarray:
    """|hub acceleration / road vertical velocity| (1/s) at ``freq_hz``: the shape of the hub
    acceleration PSD over an ISO 8608 road (white road velocity)."""
    num, den = quarter_car_tf(corner, kt_n_m)
    s = 2j * np.pi * freq_hz
    return np.abs(np.polyval(num[1], s) / np.polyval(den, s) / s)


def unsprung_resonance_hz(corner: QuarterCar, kt_n_m: np.ndarray) -> np.ndarray:
    """Frequency (Hz) of the hub acceleration's PSD peak over a white road velocity, per kt (N/m):
    the unsprung-mass resonance a Welch PSD of the hub accelerometer finds, on :data:`RESONANCE_GRID_HZ`
    (0.005 Hz steps); tabulated at :data:`RESONANCE_TABLE_POINTS` stiffnesses over the range of ``kt_n_m``
    and interpolated."""
    kt = np.asarray(kt_n_m, dtype=float)
    levels = np.unique(np.linspace(kt.min(), kt.max(), RESONANCE_TABLE_POINTS))
    peaks = np.array(
        [RESONANCE_GRID_HZ[np.argmax(hub_response(corner, k, RESONANCE_GRID_HZ))] for k in levels]
    )
    return np.interp(kt, levels, peaks)


def varying_filter(
    x: np.ndarray,
    parameter: np.ndarray,
    coefficients: Callable[[float], tuple[np.ndarray, np.ndarray]],
    block: int,
) -> np.ndarray:
    """Filter ``x`` with (b, a) = ``coefficients(p)``, p the ``parameter`` at the start of each block of
    ``block`` samples (blocks of equal p merged); each block continues from the previous output and
    input history. Starts from rest."""
    n = len(x)
    starts = np.arange(0, n, block)
    values = parameter[starts]
    keep = np.concatenate([[True], values[1:] != values[:-1]])
    starts, values = starts[keep], values[keep]
    ends = np.append(starts[1:], n)
    y = np.empty(n)
    for start, end, value in zip(starts, ends, values, strict=True):
        b, a = coefficients(float(value))
        if start == 0:
            zi = np.zeros(max(len(a), len(b)) - 1)
        else:
            past_y = y[max(start - len(a) + 1, 0) : start][::-1]
            past_x = x[max(start - len(b) + 1, 0) : start][::-1]
            zi = signal.lfiltic(b, a, past_y, past_x)
        y[start:end], _ = signal.lfilter(b, a, x[start:end], zi=zi)
    return y


def corner_accelerations(
    road_m: np.ndarray, rate_hz: float, kt_n_m: np.ndarray, corner: QuarterCar
) -> tuple[np.ndarray, np.ndarray]:
    """(hub, body) vertical accelerations (m/s^2, + up, gravity excluded) of a quarter car driven by the
    road elevation ``road_m`` (m) sampled at ``rate_hz``, with the tire stiffness ``kt_n_m`` (N/m) on the
    same grid (bilinear discretisation, kt held over :data:`BLOCK_S`)."""
    block = max(1, round(BLOCK_S * rate_hz))
    road = road_m - road_m[0]

    def output(row: int) -> Callable[[float], tuple[np.ndarray, np.ndarray]]:
        def coefficients(kt: float) -> tuple[np.ndarray, np.ndarray]:
            num, den = quarter_car_tf(corner, kt)
            return signal.bilinear(num[row], den, fs=rate_hz)

        return coefficients

    kt = np.asarray(kt_n_m, dtype=float)
    return varying_filter(road, kt, output(1), block), varying_filter(road, kt, output(0), block)


def torsional_speed_rad_s(road_velocity_m_s: np.ndarray, rate_hz: float, mode_hz: np.ndarray) -> np.ndarray:
    """Wheel-speed perturbation of the torsional mode, rad/s: the road's vertical velocity (m/s) at
    ``rate_hz`` through a resonator at ``mode_hz`` (Hz, per sample, held over :data:`BLOCK_S`) with peak
    gain :data:`TORSIONAL_GAIN_RAD_PER_M`."""
    quality = 1.0 / (2.0 * TORSIONAL_DAMPING_RATIO)

    def coefficients(f_hz: float) -> tuple[np.ndarray, np.ndarray]:
        b, a = signal.iirpeak(f_hz, quality, fs=rate_hz)
        return b * TORSIONAL_GAIN_RAD_PER_M, a

    block = max(1, round(BLOCK_S * rate_hz))
    return varying_filter(
        road_velocity_m_s, np.round(np.asarray(mode_hz, dtype=float), 3), coefficients, block
    )


def unbalance_angle_rad(
    mass_kg: float, omega_rad_s: np.ndarray, wheel_angle_rad: np.ndarray, phase_rad: float, radius_m: float
) -> np.ndarray:
    """Angular offset of the wheel from an unbalance ``mass_kg`` at :data:`RIM_RADIUS_M`, rad:
    m r_rim omega^2 / (k_x R) cos(angle + phase), R = ``radius_m``; its derivative, the speed modulation,
    has the amplitude m r_rim omega^3 / (k_x R) rad/s."""
    amplitude = mass_kg * RIM_RADIUS_M * omega_rad_s**2 / (TIRE_LONGITUDINAL_STIFFNESS_N_M * radius_m)
    return amplitude * np.cos(wheel_angle_rad + phase_rad)
