"""Road roughness after ISO 8608 and the quarter-car vertical response of each corner."""

from __future__ import annotations

import numpy as np
from scipy import signal

# ISO 8608 geometric-mean displacement PSD Gd(n0) at n0 = 0.1 cycles/m, m^3 (waviness w = 2)
ISO8608_GD_N0_M3: dict[str, float] = {"A": 16e-6, "B": 64e-6, "C": 256e-6, "D": 1024e-6}
N0_CYCLES_PER_M = 0.1


def road_profile_m(
    length_m: float,
    road_class: str,
    rng: np.random.Generator,
    step_m: float = 0.02,
    min_cycles_per_m: float = 0.011,
) -> tuple[np.ndarray, np.ndarray]:
    """One random track of an ISO 8608 road: elevation (m) at distances (m).

    The spectrum Gd(n) = Gd(n0) (n/n0)^-2 is realised by random-phase Fourier synthesis on a
    regular grid; wavelengths longer than 1/min_cycles_per_m (about 90 m) are left out, as a vehicle
    rides over them without vertical excitation.
    """
    if road_class not in ISO8608_GD_N0_M3:
        raise ValueError(f"road class {road_class!r} is not one of {sorted(ISO8608_GD_N0_M3)}")
    n_points = int(np.ceil(length_m / step_m)) + 1
    n_fft = 1 << int(np.ceil(np.log2(n_points)))
    freqs = np.fft.rfftfreq(n_fft, d=step_m)
    dn = freqs[1] - freqs[0]
    psd = np.zeros_like(freqs)
    band = freqs >= min_cycles_per_m
    psd[band] = ISO8608_GD_N0_M3[road_class] * (freqs[band] / N0_CYCLES_PER_M) ** -2.0
    amplitude = np.sqrt(2.0 * psd * dn)
    phase = rng.uniform(0.0, 2.0 * np.pi, size=freqs.size)
    spectrum = amplitude * np.exp(1j * phase) * n_fft / 2.0
    elevation = np.fft.irfft(spectrum, n=n_fft)[:n_points]
    distance = np.arange(n_points) * step_m
    return distance, elevation


def quarter_car_response(
    road_m: np.ndarray,
    dt_s: float,
    sprung_mass_kg: float,
    unsprung_mass_kg: float,
    suspension_stiffness_n_m: float,
    suspension_damping_n_s_m: float,
    tire_stiffness_n_m: float,
) -> dict[str, np.ndarray]:
    """Linear quarter-car (seed 000 QoV model) driven by road elevation sampled every ``dt_s``.

    Returns the dynamic tire force (N, positive = more load), the unsprung and sprung vertical
    accelerations (m/s^2). States: sprung and unsprung displacement and velocity.
    """
    ms, mu = sprung_mass_kg, unsprung_mass_kg
    ks, cs, kt = suspension_stiffness_n_m, suspension_damping_n_s_m, tire_stiffness_n_m
    a = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-ks / ms, -cs / ms, ks / ms, cs / ms],
            [0.0, 0.0, 0.0, 1.0],
            [ks / mu, cs / mu, -(ks + kt) / mu, -cs / mu],
        ]
    )
    b = np.array([[0.0], [0.0], [0.0], [kt / mu]])
    # outputs: sprung accel, unsprung accel, tire force kt (zr - zu)
    c = np.array([a[1], a[3], [0.0, 0.0, -kt, 0.0]])
    d = np.array([[0.0], [kt / mu], [kt]])
    system = signal.cont2discrete((a, b, c, d), dt_s, method="bilinear")
    _, y, _ = signal.dlsim(system, road_m - road_m[0])
    return {"tire_force_n": y[:, 2], "unsprung_acc_m_s2": y[:, 1], "sprung_acc_m_s2": y[:, 0]}
