"""Simulation of one vibration run (:class:`~datasets.vibration_runs.VibrationRunSpec`).

The driver, the four-wheel model, the CAN bus and the nav log are those of the road runs
(:mod:`datasets.road_simulate`, 100 Hz). On top, on a :data:`FINE_RATE_HZ` grid:

- each wheel's angle = the integral of the model's omega plus the torsional mode's speed perturbation
  (:func:`~datasets.corner_vibration.torsional_speed_rad_s`, driven by the road under the wheel), plus the
  angular offset of an unbalance (:func:`~datasets.corner_vibration.unbalance_angle_rad`);
- the toothed wheels' edge ticks from that angle (:mod:`datasets.toothed_wheel`), logged by a Vector
  logger in MDF4 (one group per wheel, ``<W>_Edges`` with the cumulative counter ``<W>_Teeth``);
- each corner's quarter car over the same road at :data:`CORNER_RATE_HZ` (group ``Corners``:
  ``<W>_Hub_Acc``, ``<W>_Body_Acc``, m/s^2, + up, AC-coupled IEPE accelerometers: no gravity), with white
  sensor noise of :data:`HUB_NOISE_M_S2` and :data:`BODY_NOISE_M_S2` rms.

The logger keeps the true clock (CAN on the same logger: offset 0); the nav log has its own offset.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pyarrow as pa
from scipy import signal

from datasets import tire as tire_model
from datasets.campaigns import Campaign
from datasets.corner_vibration import (
    QuarterCar,
    corner_accelerations,
    tire_stiffness_n_m,
    torsional_speed_rad_s,
    unbalance_angle_rad,
    unsprung_resonance_hz,
)
from datasets.model import WHEELS, CanSchedule, DaqChannel, GroupedDaq, SimulatedRun, TimedGroup
from datasets.road_friction import surface
from datasets.road_simulate import (
    CAN_JITTER_S,
    MODEL_RATE_HZ,
    ROAD_MESSAGES,
    pressure_and_loss,
    road_vehicle_bus,
)
from datasets.road_truth import (
    deflation_events,
    events_table,
    road_revolutions_table,
    road_signals_table,
)
from datasets.simulate import _road_under_wheels, start_time_ns
from datasets.toothed_wheel import (
    TIMEBASE_HZ,
    edge_times_ticks,
    teeth_of,
    teeth_table,
    tooth_errors_rad,
)
from datasets.vibration_runs import SPEED_WOBBLE_M_S, VibrationRunSpec
from datasets.wheel_speed_drive import WheelConditions, drive_four_wheels

FINE_RATE_HZ = 2000.0
CORNER_RATE_HZ = 1000.0
HUB_NOISE_M_S2 = 0.05
BODY_NOISE_M_S2 = 0.02
WOBBLE_CUTOFF_HZ = 0.1  # the driver's speed holding drifts this slowly


@dataclass(frozen=True)
class WheelVibration:
    """One wheel on the fine grid: the true angle (rad, unwrapped), angular speed (rad/s), the torsional
    mode's share of it (rad/s) and frequency (Hz); the tooth errors (rad) and the logged edge ticks
    (80 MHz) with their teeth."""

    angle_rad: np.ndarray
    omega_rad_s: np.ndarray
    torsional_rad_s: np.ndarray
    mode_hz: np.ndarray
    tooth_errors_rad: np.ndarray
    edge_ticks: np.ndarray
    edge_tooth: np.ndarray


@dataclass(frozen=True)
class VibrationState:
    """Everything simulated for one run: the 100 Hz model, the fine grid ``t_fine_s`` with each wheel's
    :class:`WheelVibration`, and the corners at :data:`CORNER_RATE_HZ` (``hub``, ``body``: true
    accelerations, m/s^2; ``kt``: tire stiffness, N/m)."""

    t_s: np.ndarray
    model: dict[str, np.ndarray]
    conditions: WheelConditions
    loss: dict[str, np.ndarray]
    t_fine_s: np.ndarray
    wheels: dict[str, WheelVibration]
    hub: dict[str, np.ndarray]
    body: dict[str, np.ndarray]
    kt: dict[str, np.ndarray]


def driver_speed_m_s(spec: VibrationRunSpec, t_s: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The scripted speed plus the driver's slow holding error (:data:`SPEED_WOBBLE_M_S` rms), m/s."""
    sos = signal.butter(2, WOBBLE_CUTOFF_HZ, fs=MODEL_RATE_HZ, output="sos")
    warm_up = round(4.0 * MODEL_RATE_HZ / WOBBLE_CUTOFF_HZ)
    wobble = signal.sosfilt(sos, rng.standard_normal(len(t_s) + warm_up))[warm_up:]
    return spec.target_speed_m_s(t_s) + wobble / max(float(np.std(wobble)), 1e-12) * SPEED_WOBBLE_M_S


def _asphalt(spec: VibrationRunSpec, t_s: np.ndarray) -> tuple[WheelConditions, dict[str, np.ndarray]]:
    pressure, loss = pressure_and_loss(spec, t_s)
    ground = surface("asphalt")
    n = len(t_s)
    conditions = WheelConditions(
        pressure,
        {w: np.full(n, ground.slip_slope) for w in WHEELS},
        {w: np.full(n, ground.mu_max) for w in WHEELS},
        dict.fromkeys(WHEELS, 1.0),
    )
    return conditions, loss


def _integral(t_s: np.ndarray, rate: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t_s))])


def _wheel(
    spec: VibrationRunSpec,
    wheel: str,
    t_fine: np.ndarray,
    omega: np.ndarray,
    pressure: np.ndarray,
    road_m: np.ndarray,
    campaign: Campaign,
    rng: np.random.Generator,
) -> WheelVibration:
    """One wheel's angle, speed and edges on the fine grid (inputs on that grid: omega rad/s, pressure kPa,
    road elevation m)."""
    errors = tooth_errors_rad(teeth_of(wheel), rng)
    mode = tire_model.torsional_mode_hz(pressure, campaign.tire)
    torsional = torsional_speed_rad_s(np.gradient(road_m, 1.0 / FINE_RATE_HZ), FINE_RATE_HZ, mode)
    angle = rng.uniform(0.0, 2.0 * np.pi) + _integral(t_fine, omega + torsional)
    phase = rng.uniform(0.0, 2.0 * np.pi)
    mass = spec.unbalance_kg.get(wheel, 0.0)
    if mass > 0.0:
        unbalance = unbalance_angle_rad(mass, omega, angle, phase, campaign.tire.nominal_radius_m)
        unbalance = unbalance * spec.unbalance_share(t_fine)  # the offset is linear in the mass
        angle = angle + unbalance
        speed = omega + torsional + np.gradient(unbalance, 1.0 / FINE_RATE_HZ)
    else:
        speed = omega + torsional
    ticks, tooth = edge_times_ticks(t_fine, angle, errors)
    return WheelVibration(angle, speed, torsional, mode, errors, ticks, tooth)


def simulate_vibration(
    spec: VibrationRunSpec, campaign: Campaign, rng: np.random.Generator
) -> tuple[VibrationState, dict[str, np.ndarray]]:
    """The physics of ``spec``: returns the state and the 100 Hz wheel angles (rad) the CAN bus reports."""
    vehicle = campaign.vehicle
    t = np.arange(round(spec.duration_s * MODEL_RATE_HZ)) / MODEL_RATE_HZ
    speed = driver_speed_m_s(spec, t, rng)
    conditions, loss = _asphalt(spec, t)
    model = drive_four_wheels(t, speed, np.zeros(len(t)), conditions, vehicle, campaign.tire)
    step = round(FINE_RATE_HZ / MODEL_RATE_HZ)
    t_fine = np.arange(len(t) * step) / FINE_RATE_HZ
    distance = _integral(t_fine, np.interp(t_fine, t, model["vx"]))
    roads = _road_under_wheels(distance, spec.road_class, vehicle.wheelbase_m, rng)
    corner = QuarterCar(sprung_mass_kg=vehicle.mass_kg / 4.0)
    decimate = round(FINE_RATE_HZ / CORNER_RATE_HZ)
    wheels, hub, body, kt = {}, {}, {}, {}
    for wheel in WHEELS:
        pressure = np.interp(t_fine, t, conditions.pressure_kpa[wheel])
        omega = np.interp(t_fine, t, model[f"omega_{wheel}"])
        wheels[wheel] = _wheel(spec, wheel, t_fine, omega, pressure, roads[wheel], campaign, rng)
        kt[wheel] = tire_stiffness_n_m(pressure[::decimate], campaign.tire)
        hub[wheel], body[wheel] = corner_accelerations(
            roads[wheel][::decimate], CORNER_RATE_HZ, kt[wheel], corner
        )
    state = VibrationState(t, model, conditions, loss, t_fine, wheels, hub, body, kt)
    return state, {w: wheels[w].angle_rad[::step] for w in WHEELS}


def logger_groups(state: VibrationState, rng: np.random.Generator) -> tuple[TimedGroup, ...]:
    """The MDF4 channel groups: one per wheel's edges (``<W>_Teeth``, uint32 cumulative count, master =
    edge time) and ``Corners`` at :data:`CORNER_RATE_HZ` (float32 accelerations with sensor noise)."""
    groups = []
    for wheel in WHEELS:
        ticks = state.wheels[wheel].edge_ticks
        count = DaqChannel(
            f"{wheel}_Teeth",
            np.arange(1, len(ticks) + 1, dtype=np.uint32),
            "counts",
            f"{wheel} ABS toothed wheel ({teeth_of(wheel)} teeth): edges counted since the start",
        )
        comment = f"{wheel} wheel-speed sensor, buffered edge timestamps on an 80 MHz timebase"
        groups.append(TimedGroup(f"{wheel}_Edges", ticks / TIMEBASE_HZ, (count,), comment))
    channels = []
    for wheel in WHEELS:
        n = len(state.hub[wheel])
        hub = state.hub[wheel] + rng.standard_normal(n) * HUB_NOISE_M_S2
        body = state.body[wheel] + rng.standard_normal(n) * BODY_NOISE_M_S2
        channels.append(DaqChannel(f"{wheel}_Hub_Acc", hub.astype(np.float32), "m/s^2", f"{wheel} hub, + up"))
        channels.append(
            DaqChannel(f"{wheel}_Body_Acc", body.astype(np.float32), "m/s^2", f"{wheel} body, + up")
        )
    corner_t = np.arange(len(state.hub["FL"])) / CORNER_RATE_HZ
    groups.append(
        TimedGroup("Corners", corner_t, tuple(channels), f"corner accelerometers, {CORNER_RATE_HZ:g} Hz")
    )
    return tuple(groups)


def _extra_signal_columns(state: VibrationState, spec: VibrationRunSpec, campaign: Campaign) -> dict:
    """Per wheel on the 100 Hz grid: torsional mode (Hz), unbalance (kg), tire stiffness (N/m) and the
    unsprung resonance (Hz)."""
    corner = QuarterCar(sprung_mass_kg=campaign.vehicle.mass_kg / 4.0)
    columns: dict[str, tuple[np.ndarray, str]] = {}
    for wheel in WHEELS:
        pressure = state.conditions.pressure_kpa[wheel]
        kt = tire_stiffness_n_m(pressure, campaign.tire)
        columns[f"{wheel}_torsional_mode_hz"] = (tire_model.torsional_mode_hz(pressure, campaign.tire), "Hz")
        columns[f"{wheel}_unbalance_kg"] = (
            spec.unbalance_kg.get(wheel, 0.0) * spec.unbalance_share(state.t_s),
            "kg",
        )
        columns[f"{wheel}_tire_stiffness_n_m"] = (kt, "N/m")
        columns[f"{wheel}_unsprung_resonance_hz"] = (unsprung_resonance_hz(corner, kt), "Hz")
    return columns


def vibration_signals_table(
    state: VibrationState, spec: VibrationRunSpec, campaign: Campaign, start_ns: int, steer_deg: np.ndarray
) -> pa.Table:
    """``truth/signals.parquet``: the road runs' columns and :func:`_extra_signal_columns`, 100 Hz."""
    table = road_signals_table(start_ns, state.t_s, state.model, state.conditions, steer_deg)
    for name, (values, unit) in _extra_signal_columns(state, spec, campaign).items():
        table = table.append_column(pa.field(name, pa.float64(), metadata={"unit": unit}), pa.array(values))
    return table


def imbalance_events(spec: VibrationRunSpec, start_ns: int) -> list[dict[str, object]]:
    """One ``imbalance`` row per unbalanced wheel: when it appears, magnitude = the mass, kg."""
    t_ns = start_ns + round(spec.unbalance_from_s * 1e9)
    return [
        {"event": "imbalance", "wheel": w, "t_ns": t_ns, "magnitude": m, "t_detectable_ns": None}
        for w, m in sorted(spec.unbalance_kg.items())
    ]


def _conditions(spec: VibrationRunSpec, state: VibrationState, errors: dict[str, float]) -> dict[str, object]:
    return {
        "maneuver": spec.maneuver,
        "speed_m_s": round(float(np.mean(state.model["vx"])), 3),
        "speed_kmh": list(spec.speed_kmh),
        "pressure_kpa": {w: round(p, 1) for w, p in spec.pressure_kpa.items()},
        "duration_s": spec.duration_s,
        "road_class": spec.road_class,
        "model_rate_hz": MODEL_RATE_HZ,
        "fine_rate_hz": FINE_RATE_HZ,
        "corner_rate_hz": CORNER_RATE_HZ,
        "edge_timebase_hz": TIMEBASE_HZ,
        "teeth": {w: teeth_of(w) for w in WHEELS},
        "description": spec.description,
        "deflations": [dataclasses.asdict(d) for d in spec.deflations],
        "unbalance_kg": dict(spec.unbalance_kg),
        "sensor_errors": errors,
    }


def simulate_vibration_run(
    spec: VibrationRunSpec, campaign: Campaign, run_index: int, seed: int
) -> SimulatedRun:
    """Simulate ``spec`` (the ``run_index``-th run of ``campaign``) with the campaign ``seed``."""
    rng = np.random.default_rng([seed, run_index])
    state, angles = simulate_vibration(spec, campaign, rng)
    start_ns = start_time_ns(campaign, run_index)
    bus, errors = road_vehicle_bus(spec, state.model, angles, campaign.vehicle, campaign, rng, start_ns)
    steer_deg = np.degrees(state.model["delta"]) * campaign.vehicle.steering_ratio
    events = deflation_events(spec, state.t_s, state.loss, start_ns) + imbalance_events(spec, start_ns)
    pressure = state.conditions.pressure_kpa
    return SimulatedRun(
        run_id=spec.run_id,
        formats=spec.formats,
        daq=GroupedDaq(start_ns, logger_groups(state, rng)),
        vehicle=bus,
        clock_offsets_s={"daq": 0.0, "can": 0.0, "nav": round(float(rng.uniform(-0.04, 0.04)), 6)},
        truth_revolutions=road_revolutions_table(
            start_ns, state.t_s, state.model, angles, pressure, campaign.tire
        ),
        truth_signals=vibration_signals_table(state, spec, campaign, start_ns, steer_deg),
        conditions=_conditions(spec, state, errors),
        can=CanSchedule(ROAD_MESSAGES, {}, CAN_JITTER_S, int(rng.integers(2**32))),
        truth_events=events_table(events),
        truth_tables={"teeth.parquet": teeth_table({w: state.wheels[w].tooth_errors_rad for w in WHEELS})},
    )
