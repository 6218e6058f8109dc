"""Data objects passed from the simulation to the format writers.

The simulation (``datasets.simulate``) fills a :class:`SimulatedRun`; the writers in
``datasets.writers`` turn it into the files a test car produces. All times are seconds on the
*true* clock, which is also the DAQ clock; each other device adds its own offset
(``clock_offsets_s``) to the timestamps it writes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa

WHEELS: tuple[str, ...] = ("FL", "FR", "RL", "RR")


@dataclass(frozen=True)
class DaqChannel:
    """One analog (or counter) channel of the DAQ.

    ``values`` holds what the DAQ stored: volts already quantised to the 16-bit ADC step
    (counter channels hold integer counts, ``unit`` = "counts").
    """

    name: str
    values: np.ndarray
    unit: str
    description: str = ""


@dataclass(frozen=True)
class DaqRecording:
    """Everything the NI DAQ logged during one run, sampled synchronously.

    Attributes:
        group: TDMS group / MDF channel-group name (``"DAQ"``).
        start_time_ns: Unix epoch time of the first sample, ns, on the DAQ clock.
        sample_rate_hz: sampling rate, Hz.
        channels: the channels, all of the same length.
    """

    group: str
    start_time_ns: int
    sample_rate_hz: float
    channels: tuple[DaqChannel, ...]

    @property
    def n_samples(self) -> int:
        return len(self.channels[0].values)

    def time_s(self) -> np.ndarray:
        """Sample times in seconds since ``start_time_ns``."""
        return np.arange(self.n_samples) / self.sample_rate_hz


@dataclass(frozen=True)
class TimedGroup:
    """One channel group of a logger with its own sample times (irregular allowed: one sample per
    event, e.g. a toothed wheel's edges).

    Attributes:
        name: MDF channel-group (acquisition) name.
        time_s: sample times, s since the recording's ``start_time_ns`` (float64, increasing).
        channels: the channels, each with one value per sample time.
        comment: description of the group.
    """

    name: str
    time_s: np.ndarray
    channels: tuple[DaqChannel, ...]
    comment: str = ""


@dataclass(frozen=True)
class GroupedDaq:
    """A logger recording of several channel groups on one clock, each with its own time base.

    ``start_time_ns``: Unix epoch ns of the recording's start (the groups' time 0), logger clock.
    """

    start_time_ns: int
    groups: tuple[TimedGroup, ...]


@dataclass(frozen=True)
class VehicleBus:
    """Vehicle signals on the true clock at ``rate_hz``, the source for CAN, IMU and GPS writers.

    Attributes:
        start_time_ns: Unix epoch time of sample 0, ns, true clock.
        rate_hz: sample rate of the arrays, Hz (the writers resample to each message's rate).
        signals: name -> array; the names and units are listed in ``VEHICLE_SIGNALS``.
    """

    start_time_ns: int
    rate_hz: float
    signals: dict[str, np.ndarray]

    def time_s(self) -> np.ndarray:
        n = len(next(iter(self.signals.values())))
        return np.arange(n) / self.rate_hz


# name -> unit of the arrays in VehicleBus.signals (ISO 8855: x forward, y left, z up).
VEHICLE_SIGNALS: dict[str, str] = {
    "speed_m_s": "m/s",  # GPS (VBox) ground speed
    "ax_m_s2": "m/s^2",  # IMU specific force, vehicle x
    "ay_m_s2": "m/s^2",  # IMU specific force, vehicle y
    "az_m_s2": "m/s^2",  # IMU specific force, vehicle z (about +9.81 at rest)
    "roll_rate_rad_s": "rad/s",
    "pitch_rate_rad_s": "rad/s",
    "yaw_rate_rad_s": "rad/s",
    "yaw_rad": "rad",  # heading, integrated yaw rate
    "pos_x_m": "m",  # position on the test area, local east
    "pos_y_m": "m",  # local north
    "steer_wheel_angle_deg": "deg",  # measuring steering wheel, + to the left
    "steer_wheel_rate_deg_s": "deg/s",
    "brake_pressure_bar": "bar",
    "brake_switch": "1",
    "engine_torque_nm": "N*m",
    "engine_speed_rpm": "rpm",
    "wheel_speed_FL_kmh": "km/h",  # ABS wheel speed = omega * nominal radius
    "wheel_speed_FR_kmh": "km/h",
    "wheel_speed_RL_kmh": "km/h",
    "wheel_speed_RR_kmh": "km/h",
    "tire_pressure_FL_kpa": "kPa",  # direct TPMS reading
    "tire_pressure_FR_kpa": "kPa",
    "tire_pressure_RL_kpa": "kPa",
    "tire_pressure_RR_kpa": "kPa",
    "tire_temp_FL_c": "degC",
    "tire_temp_FR_c": "degC",
    "tire_temp_RL_c": "degC",
    "tire_temp_RR_c": "degC",
}


NO_DAQ = "none"


@dataclass(frozen=True)
class RunFormats:
    """Which file formats a run is written in."""

    daq: str = "tdms"  # tdms | mdf4 | csv | none (a car without in-tire sensors: no DAQ file)
    can: str = "blf"  # blf | asc
    nav: str = "mcap"  # mcap (ROS 2 messages) | ros1 (ROS 1 .bag)


@dataclass(frozen=True)
class CanSchedule:
    """What the CAN log of a run holds.

    Attributes:
        messages: names of the DBC messages sent; None: every message of the writer's table (the
            instrumented test car, direct TPMS included).
        rates_hz: message name -> rate (Hz) replacing the table's rate (e.g. WheelSpeeds at 50 Hz).
        jitter_s: half-width of the uniform jitter of each frame's log timestamp around its send
            time, s (bus arbitration); 0: none.
        jitter_seed: seed of that jitter.
    """

    messages: tuple[str, ...] | None = None
    rates_hz: dict[str, float] = field(default_factory=dict)
    jitter_s: float = 0.0
    jitter_seed: int = 0


@dataclass(frozen=True)
class SimulatedRun:
    """One simulated test run: raw sources plus ground truth.

    ``daq`` is None for a run without in-tire sensors (``formats.daq`` = ``none``), a
    :class:`GroupedDaq` for a logger of several time bases (MDF4 only); ``truth_events`` is the
    ``truth/events.parquet`` table of runs with discrete events (None: no such file); ``truth_tables``
    more truth tables by file name (``teeth.parquet``).
    """

    run_id: str
    formats: RunFormats
    daq: DaqRecording | GroupedDaq | None
    vehicle: VehicleBus
    clock_offsets_s: dict[str, float]  # device -> offset added to true time: "daq", "can", "nav"
    truth_revolutions: pa.Table
    truth_signals: pa.Table
    conditions: dict[str, object] = field(default_factory=dict)
    can: CanSchedule = field(default_factory=CanSchedule)
    truth_events: pa.Table | None = None
    truth_tables: dict[str, pa.Table] = field(default_factory=dict)
