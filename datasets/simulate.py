"""Simulation of one test run: vehicle, tires, instrumentation and ground truth.

The vehicle model runs on a 1 kHz grid (the true clock, which is also the DAQ clock); the DAQ
channels are computed at the DAQ rate from the interpolated vehicle states.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np
import pyarrow as pa
from scipy import signal

from datasets import tire as tire_model
from datasets.campaigns import Campaign, RunSpec
from datasets.intelligent_tire import (
    liner_accelerations,
    liner_modes,
    patch_entry_pulses,
    pulse_encoder_counts,
    sawtooth_encoder_v,
)
from datasets.maneuvers import profile
from datasets.model import WHEELS, DaqChannel, DaqRecording, SimulatedRun, VehicleBus
from datasets.params import G, SensorParams
from datasets.road import road_profile_m
from datasets.truth import force_columns, revolution_table, signals_table
from datasets.vehicle_dynamics import CornerInputs, gear_ratio, simulate_vehicle, steady_state_steer_rad

BASE_RATE_HZ = 1000.0
RUN_GAP_S = 60.0  # at least this long between the end of a run and the start of the next
AXES = ("radial", "circ", "lat")
AXIS_CHANNEL = {"radial": "Acc_Z", "circ": "Acc_X", "lat": "Acc_Y"}
SNR_BAND_HZ = (2.0, 200.0)
MODE_ROAD_GAIN = 3.0  # share of the wheel's vertical vibration that drives the liner modes
# broadband tread excitation by the road texture: white, density (k * omega^2 R)^2 / TEXTURE_BAND_HZ
TEXTURE_GAIN = 0.4
TEXTURE_BAND_HZ = 1000.0
MODE_LEAK = {"radial": 0.15, "circ": 1.0, "lat": 0.05}
ROAD_TRACK_COHERENCE = 0.5


@dataclass(frozen=True)
class NoiseModel:
    """Noise of each in-tire channel, m/s^2: white one-sided density and mains amplitude."""

    white_density: dict[str, dict[str, float]]  # (m/s^2)^2 / Hz
    mains_amplitude: dict[str, dict[str, float]]  # m/s^2 at the mains frequency (third harmonic 1/3)


def daq_channel_name(wheel: str, axis: str) -> str:
    return f"{wheel}_{AXIS_CHANNEL[axis]}"


def run_slot_s(campaign: Campaign, duration_s: float) -> float:
    """Time from the start of a run of ``duration_s`` to the start of the next, s: whole
    ``run_spacing_s`` slots, enough for the run and :data:`RUN_GAP_S` after it."""
    return campaign.run_spacing_s * math.ceil((duration_s + RUN_GAP_S) / campaign.run_spacing_s)


def start_time_ns(campaign: Campaign, run_index: int) -> int:
    """Unix epoch ns of the first sample of run ``run_index``: the runs follow one another in slots."""
    start = datetime.fromisoformat(campaign.start_time_utc).replace(tzinfo=UTC)
    offset_s = sum(run_slot_s(campaign, spec.duration_s) for spec in campaign.runs[:run_index])
    return int(start.timestamp()) * 1_000_000_000 + int(offset_s * 1e9)


def quantise_v(volts: np.ndarray, sensors: SensorParams) -> np.ndarray:
    """16-bit ADC over +/- full scale: clip and round to the code step, V."""
    lsb = 2.0 * sensors.daq_full_scale_v / 2**sensors.daq_bits
    codes = np.clip(np.round(volts / lsb), -(2 ** (sensors.daq_bits - 1)), 2 ** (sensors.daq_bits - 1) - 1)
    return codes * lsb


def _lowpass_noise(
    rng: np.random.Generator, n: int, rate_hz: float, cutoff_hz: float, std: float
) -> np.ndarray:
    """Gaussian noise low-passed at ``cutoff_hz`` with standard deviation ``std``.

    The filter runs over a warm-up of several time constants first, so the record starts
    in steady state (no start-up transient).
    """
    if n < 16 or std == 0.0:
        return np.zeros(n)
    warm_up = int(4.0 * rate_hz / cutoff_hz)
    sos = signal.butter(2, cutoff_hz, fs=rate_hz, output="sos")
    raw = signal.sosfilt(sos, rng.standard_normal(n + warm_up))[warm_up:]
    return raw / max(np.std(raw), 1e-12) * std


def _road_under_wheels(
    distance_m: np.ndarray, road_class: str, wheelbase_m: float, rng: np.random.Generator
) -> dict[str, np.ndarray]:
    length = float(distance_m[-1]) + wheelbase_m + 5.0
    grid, left = road_profile_m(length, road_class, rng)
    _, other = road_profile_m(length, road_class, rng)
    right = ROAD_TRACK_COHERENCE * left + np.sqrt(1.0 - ROAD_TRACK_COHERENCE**2) * other
    tracks = {"L": left, "R": right}
    return {
        w: np.interp(distance_m + (wheelbase_m if w[0] == "F" else 0.0), grid, tracks[w[1]]) for w in WHEELS
    }


@dataclass
class _Simulated:
    t: np.ndarray
    vehicle: dict[str, np.ndarray]
    steer_wheel_deg: np.ndarray
    events: tuple[tuple[float, str], ...]


def _simulate_vehicle(spec: RunSpec, campaign: Campaign, rng: np.random.Generator) -> _Simulated:
    veh, tire = campaign.vehicle, campaign.tire
    t = np.arange(round(spec.duration_s * BASE_RATE_HZ)) / BASE_RATE_HZ
    final = spec.final_speed_mph * 0.44704 if spec.final_speed_mph is not None else None
    prof = profile(
        spec.maneuver,
        t,
        spec.speed_m_s,
        steer_freq_hz=spec.steer_freq_hz,
        lateral_g=spec.lateral_g,
        decel_g=spec.decel_g,
        accel_g=spec.accel_g,
        final_speed_m_s=final,
    )
    target = prof.speed_m_s
    driver_error = _lowpass_noise(rng, len(t), BASE_RATE_HZ, 0.3, 0.12) * np.clip(target / 3.0, 0.0, 1.0)
    speed = np.maximum(target + driver_error, 0.0)
    mean_pressure = float(np.mean(list(spec.pressure_kpa.values())))
    amplitude = (
        steady_state_steer_rad(prof.lateral_g * G, max(spec.speed_m_s, 1.0), veh, tire, mean_pressure)
        if prof.lateral_g
        else 0.0
    )
    steer_noise = _lowpass_noise(rng, len(t), BASE_RATE_HZ, 0.8, np.radians(0.25) / veh.steering_ratio)
    road_angle = amplitude * prof.steer_shape + steer_noise * (speed > 0.5)
    distance = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) / BASE_RATE_HZ)])
    road = _road_under_wheels(distance, spec.road_class, veh.wheelbase_m, rng)
    out = simulate_vehicle(t, speed, road_angle, CornerInputs(spec.pressure_kpa, road), veh, tire)
    return _Simulated(t, out, np.degrees(road_angle) * veh.steering_ratio, prof.events)


def _tire_channels(
    wheel: str,
    t_daq: np.ndarray,
    sim: _Simulated,
    spec: RunSpec,
    campaign: Campaign,
    rng: np.random.Generator,
) -> dict[str, np.ndarray]:
    """Noise-free calibrated accelerations and the kinematics of one instrumented wheel at DAQ rate."""
    tire, radius = campaign.tire, campaign.tire.nominal_radius_m
    fs = 1.0 / (t_daq[1] - t_daq[0])
    v = sim.vehicle

    def at_daq(key: str) -> np.ndarray:
        return np.interp(t_daq, sim.t, v[key])

    omega = at_daq(f"omega_{wheel}")
    theta = rng.uniform(0.0, 2.0 * np.pi) + np.concatenate(
        [[0.0], np.cumsum(0.5 * (omega[1:] + omega[:-1]) / fs)]
    )
    fz, fx, fy = at_daq(f"fz_{wheel}"), at_daq(f"fx_{wheel}"), at_daq(f"fy_{wheel}")
    pressure = spec.pressure_kpa[wheel]
    length = tire_model.contact_length_m(fz, pressure, tire)
    vertical = at_daq(f"road_acc_{wheel}")
    acc = liner_accelerations(
        theta,
        omega,
        np.gradient(omega, 1.0 / fs),
        length,
        fz,
        fx,
        fy,
        at_daq("ax"),
        at_daq("ay"),
        vertical,
        radius,
        tire,
    )
    texture = (
        TEXTURE_GAIN
        * omega**2
        * radius
        * rng.standard_normal(len(t_daq))
        * np.sqrt(fs / 2.0 / TEXTURE_BAND_HZ)
    )
    excitation = patch_entry_pulses(theta, omega, length, radius) + MODE_ROAD_GAIN * vertical + texture
    modes = liner_modes(excitation, tire_model.mode_frequencies_hz(pressure, at_daq("vx"), tire), tire, fs)
    for axis in AXES:
        acc[axis] = acc[axis] + MODE_LEAK[axis] * modes
    # the mounted sensor is tilted slightly: its lateral axis sees a share of the radial specific
    # force (centripetal offset and rotating gravity), the drift that seed 001 fig. 48 removes
    acc["lat"] = acc["lat"] + campaign.sensors.misalignment_rad * acc["radial"]
    acc.update(
        theta=theta,
        omega=omega,
        contact_length=length,
        fz=fz,
        fx=fx,
        fy=fy,
        slip_angle=at_daq(f"slip_angle_{wheel}"),
        speed=at_daq("vx"),
        radius_eff=at_daq(f"radius_eff_{wheel}"),
    )
    return acc


def _noise_parts(
    n: int, fs: float, density: float, mains_amp: float, mains_hz: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """(white, mains) noise of one channel: white of one-sided ``density`` (units^2/Hz) and the
    mains hum of amplitude ``mains_amp`` at ``mains_hz`` with its third harmonic at a third of it."""
    t = np.arange(n) / fs
    white = rng.standard_normal(n) * np.sqrt(density * fs / 2.0)
    phase = rng.uniform(0.0, 2.0 * np.pi, size=2)
    mains = mains_amp * (
        np.sin(2 * np.pi * mains_hz * t + phase[0]) + np.sin(2 * np.pi * 3 * mains_hz * t + phase[1]) / 3.0
    )
    return white, mains


def _channel_noise(
    n: int, fs: float, density: float, mains_amp: float, mains_hz: float, rng: np.random.Generator
) -> np.ndarray:
    white, mains = _noise_parts(n, fs, density, mains_amp, mains_hz, rng)
    return white + mains


def sensor_output(
    acc: np.ndarray, white: np.ndarray, mains: np.ndarray, range_m_s2: float | None
) -> np.ndarray:
    """What an in-tire accelerometer delivers to the DAQ, m/s^2.

    ``acc`` plus the sensor's own (``white``) noise, held within the sensor's measuring range
    ``+/- range_m_s2`` (a MEMS sensor's output saturates flat at its range), plus the ``mains`` hum
    the cable picks up after the sensor. ``range_m_s2`` None: an unlimited range.
    """
    if range_m_s2 is None:
        return acc + (white + mains)
    return np.clip(acc + white, -range_m_s2, range_m_s2) + mains


def band_power(x: np.ndarray, fs: float, band: tuple[float, float] = SNR_BAND_HZ) -> float:
    """Power of ``x`` in ``band`` (Hz) from a Welch spectrum, (units)^2."""
    f, pxx = signal.welch(x, fs=fs, nperseg=min(len(x), int(fs)))
    sel = (f >= band[0]) & (f <= band[1])
    return float(np.trapezoid(pxx[sel], f[sel]))


def calibrate_noise(campaign: Campaign, seed: int) -> NoiseModel:
    """Noise levels that give the SNRs of seed 001 section 3.3.1 on a 10 mph straight run.

    A clean reference run is simulated; for each wheel and axis the noise power in the 2-200 Hz
    band is set to the signal power there divided by the published SNR; a share of it is mains
    interference (fundamental and third harmonic), the rest white.
    """
    sensors = campaign.sensors
    reference = RunSpec("snr_reference", "straight", 10.0, 6.0, 5000.0)
    rng = np.random.default_rng([seed, 7_919])
    sim = _simulate_vehicle(reference, campaign, rng)
    t_daq = np.arange(int(reference.duration_s * reference.daq_rate_hz)) / reference.daq_rate_hz
    density: dict[str, dict[str, float]] = {}
    mains: dict[str, dict[str, float]] = {}
    share = sensors.mains_share_of_noise
    for wheel in campaign.instrumented_wheels:
        acc = _tire_channels(wheel, t_daq, sim, reference, campaign, rng)
        density[wheel], mains[wheel] = {}, {}
        for axis in AXES:
            snr_db = sensors.snr_db_10mph.get(wheel, sensors.snr_db_10mph["FR"])[axis]
            noise_power = band_power(acc[axis], reference.daq_rate_hz) / 10.0 ** (snr_db / 10.0)
            density[wheel][axis] = (1.0 - share) * noise_power / (SNR_BAND_HZ[1] - SNR_BAND_HZ[0])
            mains[wheel][axis] = float(np.sqrt(2.0 * share * noise_power / (1.0 + 1.0 / 9.0)))
    return NoiseModel(density, mains)


def _vehicle_bus(
    sim: _Simulated, spec: RunSpec, campaign: Campaign, rng: np.random.Generator, start_ns: int
) -> VehicleBus:
    veh = campaign.vehicle
    v = sim.vehicle
    n = len(sim.t)
    dt = 1.0 / BASE_RATE_HZ

    def noisy(x: np.ndarray, std: float) -> np.ndarray:
        return x + rng.standard_normal(n) * std

    yaw = np.cumsum(v["yaw_rate"]) * dt
    ground_speed = np.hypot(v["vx"], v["vy"])
    heading = yaw + np.arctan2(v["vy"], np.maximum(v["vx"], 0.1))
    pos_x = np.cumsum(ground_speed * np.cos(heading)) * dt
    pos_y = np.cumsum(ground_speed * np.sin(heading)) * dt
    front_omega = 0.5 * (v["omega_FL"] + v["omega_FR"])
    ratio = gear_ratio(v["vx"], veh.gear_ratios) * veh.final_drive_ratio
    engine_rpm = np.maximum(front_omega * ratio * 60.0 / (2 * np.pi), veh.idle_rpm)
    radius = campaign.tire.nominal_radius_m
    engine_torque = np.where(
        v["drive_force"] > 0.0, v["drive_force"] * radius / (ratio * veh.drivetrain_efficiency), -15.0
    )
    brake_bar = -v["brake_force"] / veh.brake_force_per_bar_n * (v["vx"] > 0.05)
    brake_bar = np.where(brake_bar > 0.3, brake_bar, 0.0)
    steer_rate = np.gradient(sim.steer_wheel_deg, dt)
    signals: dict[str, np.ndarray] = {
        "speed_m_s": np.maximum(noisy(ground_speed, 0.01), 0.0),
        "ax_m_s2": noisy(v["ax"], 0.03),
        "ay_m_s2": noisy(v["ay"], 0.03),
        "az_m_s2": noisy(G + v["sprung_acc"], 0.03),
        "roll_rate_rad_s": noisy(np.gradient(v["roll"], dt), 0.002),
        "pitch_rate_rad_s": noisy(np.gradient(v["pitch"], dt), 0.002),
        "yaw_rate_rad_s": noisy(v["yaw_rate"], 0.002),
        "yaw_rad": yaw,
        "pos_x_m": pos_x,
        "pos_y_m": pos_y,
        "steer_wheel_angle_deg": sim.steer_wheel_deg,
        "steer_wheel_rate_deg_s": steer_rate,
        "brake_pressure_bar": brake_bar,
        "brake_switch": (brake_bar > 1.0).astype(float),
        "engine_torque_nm": engine_torque,
        "engine_speed_rpm": engine_rpm,
    }
    for wheel in WHEELS:
        signals[f"wheel_speed_{wheel}_kmh"] = v[f"omega_{wheel}"] * veh.abs_nominal_radius_m * 3.6
        signals[f"tire_pressure_{wheel}_kpa"] = noisy(np.full(n, spec.pressure_kpa[wheel]), 0.3)
        signals[f"tire_temp_{wheel}_c"] = 27.0 + 2.0 * sim.t / max(sim.t[-1], 1.0) + (wheel[0] == "F")
    return VehicleBus(start_time_ns=start_ns, rate_hz=BASE_RATE_HZ, signals=signals)


def simulate_run(
    spec: RunSpec, campaign: Campaign, run_index: int, noise: NoiseModel, seed: int
) -> SimulatedRun:
    """Simulate ``spec`` (the ``run_index``-th run of ``campaign``) with the campaign ``seed``."""
    rng = np.random.default_rng([seed, run_index])
    sensors = campaign.sensors
    sim = _simulate_vehicle(spec, campaign, rng)
    start_ns = start_time_ns(campaign, run_index)
    fs = spec.daq_rate_hz
    n_daq = round(spec.duration_s * fs)
    t_daq = np.arange(n_daq) / fs
    radius = campaign.tire.nominal_radius_m

    channels: list[DaqChannel] = []
    revolutions = []
    for wheel in campaign.instrumented_wheels:
        acc = _tire_channels(wheel, t_daq, sim, spec, campaign, rng)
        ranges_g = (sensors.accel_range_g or {}).get(wheel, {})
        for axis in AXES:
            white, mains = _noise_parts(
                n_daq,
                fs,
                noise.white_density[wheel][axis],
                noise.mains_amplitude[wheel][axis],
                sensors.mains_hz,
                rng,
            )
            range_g = ranges_g.get(axis)
            measured = sensor_output(acc[axis], white, mains, None if range_g is None else range_g * G)
            volts = (
                sensors.accel_axis_sign[wheel][axis]
                * measured
                / G
                * sensors.accel_sensitivity_v_per_g[wheel][axis]
            )
            channels.append(
                DaqChannel(
                    daq_channel_name(wheel, axis),
                    quantise_v(volts, sensors),
                    "V",
                    f"{wheel} in-tire accelerometer, {axis} axis",
                )
            )
        reset = sensors.encoder_reset_sensor_angle_rad[wheel]
        saw = sawtooth_encoder_v(acc["theta"], reset, sensors.encoder_full_scale_v)
        saw = saw + _channel_noise(
            n_daq,
            fs,
            sensors.encoder_noise_v**2 * 2.0 / fs,
            0.3 * sensors.encoder_noise_v,
            sensors.mains_hz,
            rng,
        )
        channels.append(
            DaqChannel(
                f"{wheel}_Enc", quantise_v(saw, sensors), "V", f"{wheel} slip-ring encoder, revolution mode"
            )
        )
        pulses, index = pulse_encoder_counts(acc["theta"], reset, sensors.encoder_ppr)
        channels.append(
            DaqChannel(
                f"{wheel}_EncCount",
                pulses,
                "counts",
                f"{wheel} encoder edge counter, {sensors.encoder_ppr} pulses/rev",
            )
        )
        channels.append(DaqChannel(f"{wheel}_EncIndex", index, "counts", f"{wheel} encoder index counter"))
        revolutions.append(
            revolution_table(
                wheel,
                t_daq,
                acc["theta"],
                reset,
                acc["contact_length"] / radius,
                start_ns,
                {
                    "contact_length_m": acc["contact_length"],
                    "contact_angle_deg": np.degrees(acc["contact_length"] / radius),
                    "fz_n": acc["fz"],
                    "fx_n": acc["fx"],
                    "fy_n": acc["fy"],
                    "slip_angle_deg": np.degrees(acc["slip_angle"]),
                    "pressure_kpa": np.full(n_daq, spec.pressure_kpa[wheel]),
                    "speed_m_s": acc["speed"],
                    "omega_rad_s": acc["omega"],
                    "radius_eff_m": acc["radius_eff"],
                },
                radius_m=radius,
            )
        )
    msw = np.interp(t_daq, sim.t, sim.steer_wheel_deg) / sensors.msw_deg_per_v
    msw = msw + rng.standard_normal(n_daq) * sensors.msw_noise_v
    channels.append(DaqChannel("MSW_Angle", quantise_v(msw, sensors), "V", "measuring steering wheel angle"))

    truth_revs = pa.concat_tables(revolutions)
    truth_cols = force_columns(sim.vehicle)
    truth_cols.update(
        {
            "speed_m_s": (sim.vehicle["vx"], "m/s"),
            "ax_m_s2": (sim.vehicle["ax"], "m/s^2"),
            "ay_m_s2": (sim.vehicle["ay"], "m/s^2"),
            "yaw_rate_rad_s": (sim.vehicle["yaw_rate"], "rad/s"),
            "steer_wheel_angle_deg": (sim.steer_wheel_deg, "deg"),
        }
    )
    offsets = {
        "daq": 0.0,
        "can": round(float(rng.uniform(-0.04, 0.04)), 6),
        "nav": round(float(rng.uniform(-0.04, 0.04)), 6),
    }
    conditions = {
        "maneuver": spec.maneuver,
        "speed_m_s": round(spec.speed_m_s, 3),
        "pressure_kpa": {w: round(p, 1) for w, p in spec.pressure_kpa.items()},
        "daq_rate_hz": fs,
        "duration_s": spec.duration_s,
        "road_class": spec.road_class,
        "description": spec.description,
        "events": [(round(t, 3), label) for t, label in sim.events],
    }
    return SimulatedRun(
        run_id=spec.run_id,
        formats=spec.formats,
        daq=DaqRecording("DAQ", start_ns, fs, tuple(channels)),
        vehicle=_vehicle_bus(sim, spec, campaign, rng, start_ns),
        clock_offsets_s=offsets,
        truth_revolutions=truth_revs,
        truth_signals=signals_table(start_ns, sim.t, truth_cols),
        conditions=conditions,
    )
