"""Vehicle CAN bus: the DBC, encoding of the vehicle signals into frames, BLF and ASC logs.

Each DBC message is sent periodically at its own rate with a fixed phase within its period (so the
frames of different messages do not share instants). A frame carries the
:class:`~datasets.model.VehicleBus` signals at its true send time (interpolated); its log timestamp is
the true time plus ``run.clock_offsets_s["can"]`` (plus the jitter of ``run.can``, if any) as absolute
Unix seconds. All frames are on bus 1 (python-can ``channel=0``: the BLF and ASC writers add 1, their
readers subtract it again). ``run.can`` chooses the messages and may change their rates: the
instrumented car sends every message of :data:`MESSAGES`; a production car no direct TPMS.

The payloads of a message are encoded for all its frames at once (:func:`encode_payloads`, the bytes
cantools encodes frame by frame), and the frames are streamed to the log writer in time order.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import can
import cantools
import numpy as np
from cantools.database.can import Database, Message, Signal

from datasets.errors import WriterError
from datasets.model import WHEELS, CanSchedule, SimulatedRun
from datasets.writers.atomic import atomic_path
from datasets.writers.sampling import epoch_ns, frame_times_s, interleave, sample_signals, vehicle_duration_s

DBC_FILE_NAME = "vehicle.dbc"
CAN_FILE_NAMES: dict[str, str] = {"blf": "can.blf", "asc": "can.asc"}
CAN_CHANNEL = 0  # python-can channel number; bus "1" (CAN 1) in the BLF / ASC file

_NS_PER_S = 1_000_000_000

VEHICLE_DBC = """\
VERSION "tirepipe-vehicle-1.0"


NS_ :
	NS_DESC_
	CM_
	BA_DEF_
	BA_
	VAL_
	BA_DEF_DEF_
	SIG_VALTYPE_
	BO_TX_BU_
	SG_MUL_VAL_

BS_:

BU_: ABS EPS ESC ECM TPMS BCM DAQ


BO_ 1184 WheelSpeeds: 8 ABS
 SG_ WS_FL : 0|16@1+ (0.01,0) [0|655.35] "km/h" DAQ
 SG_ WS_FR : 16|16@1+ (0.01,0) [0|655.35] "km/h" DAQ
 SG_ WS_RL : 32|16@1+ (0.01,0) [0|655.35] "km/h" DAQ
 SG_ WS_RR : 48|16@1+ (0.01,0) [0|655.35] "km/h" DAQ

BO_ 194 SteeringWheel: 8 EPS
 SG_ SteerAngle : 7|16@0- (0.1,0) [-3276.8|3276.7] "deg" DAQ
 SG_ SteerRate : 23|16@0- (1,0) [-32768|32767] "deg/s" DAQ
 SG_ SteerCounter : 51|4@0+ (1,0) [0|15] "" DAQ

BO_ 416 Brake: 4 ESC
 SG_ BrakePressure : 7|12@0+ (0.1,0) [0|409.5] "bar" DAQ
 SG_ BrakeSwitch : 16|1@1+ (1,0) [0|1] "" DAQ

BO_ 640 Engine: 8 ECM
 SG_ EngineTorque : 0|16@1- (0.1,0) [-3276.8|3276.7] "N*m" DAQ
 SG_ EngineSpeed : 16|16@1+ (0.25,0) [0|16383.75] "rpm" DAQ

BO_ 304 VehicleMotion: 6 ESC
 SG_ LongAccel : 0|16@1- (0.001,0) [-32.768|32.767] "m/s^2" DAQ
 SG_ LatAccel : 16|16@1- (0.001,0) [-32.768|32.767] "m/s^2" DAQ
 SG_ YawRate : 32|16@1- (0.01,0) [-327.68|327.67] "deg/s" DAQ

BO_ 944 TPMS: 4 TPMS
 SG_ TPMS_WheelIndex M : 0|2@1+ (1,0) [0|3] "" DAQ
 SG_ TirePressure_FL m0 : 8|10@1+ (0.5,0) [0|511.5] "kPa" DAQ
 SG_ TireTemp_FL m0 : 24|8@1+ (1,-40) [-40|215] "degC" DAQ
 SG_ TirePressure_FR m1 : 8|10@1+ (0.5,0) [0|511.5] "kPa" DAQ
 SG_ TireTemp_FR m1 : 24|8@1+ (1,-40) [-40|215] "degC" DAQ
 SG_ TirePressure_RL m2 : 8|10@1+ (0.5,0) [0|511.5] "kPa" DAQ
 SG_ TireTemp_RL m2 : 24|8@1+ (1,-40) [-40|215] "degC" DAQ
 SG_ TirePressure_RR m3 : 8|10@1+ (0.5,0) [0|511.5] "kPa" DAQ
 SG_ TireTemp_RR m3 : 24|8@1+ (1,-40) [-40|215] "degC" DAQ

BO_ 2566844705 CCVS1: 8 BCM
 SG_ WheelBasedVehicleSpeed : 8|16@1+ (0.00390625,0) [0|250.996] "km/h" DAQ


CM_ "Vehicle CAN bus of the tirepipe synthetic test car (bus 1). Standard 11-bit frames plus one \
J1939 parameter group (CCVS1) on a 29-bit identifier.";
CM_ BU_ DAQ "Test-car data logger (receives everything).";
CM_ BO_ 1184 "ABS wheel speeds (wheel angular speed x nominal radius), 100 Hz.";
CM_ BO_ 194 "Steering wheel angle and rate, positive to the left, 100 Hz.";
CM_ SG_ 194 SteerCounter "Rolling counter, +1 per frame modulo 16.";
CM_ BO_ 416 "Brake master-cylinder pressure and brake-light switch, 50 Hz.";
CM_ SG_ 416 BrakeSwitch "0 = released, 1 = pressed.";
CM_ BO_ 640 "Engine torque and speed, 50 Hz.";
CM_ BO_ 304 "ESC inertial sensor (ISO 8855: x forward, y left, z up), 100 Hz.";
CM_ BO_ 944 "Direct TPMS. One frame every 62.5 ms; the multiplexer TPMS_WheelIndex cycles \
0, 1, 2, 3 = FL, FR, RL, RR, so each wheel is updated every 250 ms. Each multiplexer value has \
its own signal pair named after the wheel (TirePressure_<wheel>, TireTemp_<wheel>), which cantools \
encodes and decodes as standard DBC multiplexing.";
CM_ SG_ 944 TPMS_WheelIndex "Multiplexer: 0 = FL, 1 = FR, 2 = RL, 3 = RR.";
CM_ BO_ 2566844705 "J1939 CCVS1 (PGN 65265 = 0xFEF1, priority 6, source address 0x21), 10 Hz.";
CM_ SG_ 2566844705 WheelBasedVehicleSpeed "J1939 SPN 84.";
BA_DEF_  "ProtocolType" STRING ;
BA_DEF_  "BusType" STRING ;
BA_DEF_ BO_  "VFrameFormat" ENUM  "StandardCAN","ExtendedCAN","reserved","J1939PG";
BA_DEF_ BO_  "GenMsgCycleTime" INT 0 65535;
BA_DEF_ SG_  "SPN" INT 0 524287;
BA_DEF_DEF_  "ProtocolType" "";
BA_DEF_DEF_  "BusType" "CAN";
BA_DEF_DEF_  "VFrameFormat" "StandardCAN";
BA_DEF_DEF_  "GenMsgCycleTime" 0;
BA_DEF_DEF_  "SPN" 0;
BA_ "ProtocolType" "J1939";
BA_ "BusType" "CAN";
BA_ "GenMsgCycleTime" BO_ 1184 10;
BA_ "GenMsgCycleTime" BO_ 194 10;
BA_ "GenMsgCycleTime" BO_ 416 20;
BA_ "GenMsgCycleTime" BO_ 640 20;
BA_ "GenMsgCycleTime" BO_ 304 10;
BA_ "VFrameFormat" BO_ 2566844705 3;
BA_ "GenMsgCycleTime" BO_ 2566844705 100;
BA_ "SPN" SG_ 2566844705 WheelBasedVehicleSpeed 84;
"""


def vehicle_dbc() -> Database:
    """The vehicle bus database (a new, independent object on every call)."""
    return cantools.database.load_string(VEHICLE_DBC, database_format="dbc", strict=True)


# Physical signal values (DBC units) of one message, from the vehicle arrays sampled at the frames.
SignalFn = Callable[[dict[str, np.ndarray], np.ndarray], dict[str, np.ndarray]]


@dataclass(frozen=True)
class PeriodicMessage:
    """How one DBC message is sent.

    Attributes:
        name: DBC message name.
        rate_hz: frames per second.
        phase_s: true time of the first frame after the first vehicle sample, s (< 1 / rate_hz).
        signals: physical signal values from ``(vehicle arrays at the frames, frame numbers)``.
    """

    name: str
    rate_hz: float
    phase_s: float
    signals: SignalFn


def _wheel_speeds(v: dict[str, np.ndarray], _k: np.ndarray) -> dict[str, np.ndarray]:
    """ABS wheel speeds, km/h."""
    return {f"WS_{w}": v[f"wheel_speed_{w}_kmh"] for w in WHEELS}


def _steering(v: dict[str, np.ndarray], k: np.ndarray) -> dict[str, np.ndarray]:
    """Steering wheel angle (deg), rate (deg/s) and the rolling counter."""
    return {
        "SteerAngle": v["steer_wheel_angle_deg"],
        "SteerRate": v["steer_wheel_rate_deg_s"],
        "SteerCounter": k % 16,
    }


def _brake(v: dict[str, np.ndarray], _k: np.ndarray) -> dict[str, np.ndarray]:
    """Brake pressure (bar) and switch (0/1)."""
    return {"BrakePressure": v["brake_pressure_bar"], "BrakeSwitch": np.rint(v["brake_switch"])}


def _engine(v: dict[str, np.ndarray], _k: np.ndarray) -> dict[str, np.ndarray]:
    """Engine torque (N*m) and speed (rpm)."""
    return {"EngineTorque": v["engine_torque_nm"], "EngineSpeed": v["engine_speed_rpm"]}


def _motion(v: dict[str, np.ndarray], _k: np.ndarray) -> dict[str, np.ndarray]:
    """Longitudinal / lateral acceleration (m/s^2) and yaw rate (deg/s)."""
    return {
        "LongAccel": v["ax_m_s2"],
        "LatAccel": v["ay_m_s2"],
        "YawRate": np.degrees(v["yaw_rate_rad_s"]),
    }


def _ccvs1(v: dict[str, np.ndarray], _k: np.ndarray) -> dict[str, np.ndarray]:
    """J1939 wheel-based vehicle speed, km/h."""
    return {"WheelBasedVehicleSpeed": v["speed_m_s"] * 3.6}


def _tpms(v: dict[str, np.ndarray], k: np.ndarray) -> dict[str, np.ndarray]:
    """TPMS: frame ``k`` carries wheel ``k % 4``; pressure kPa, temperature degC.

    Every wheel's columns are returned; :func:`_frame_values` keeps only the multiplexed wheel's.
    """
    out: dict[str, np.ndarray] = {"TPMS_WheelIndex": k % len(WHEELS)}
    for w in WHEELS:
        out[f"TirePressure_{w}"] = v[f"tire_pressure_{w}_kpa"]
        out[f"TireTemp_{w}"] = v[f"tire_temp_{w}_c"]
    return out


MESSAGES: tuple[PeriodicMessage, ...] = (
    PeriodicMessage("WheelSpeeds", 100.0, 0.0011, _wheel_speeds),
    PeriodicMessage("SteeringWheel", 100.0, 0.0034, _steering),
    PeriodicMessage("VehicleMotion", 100.0, 0.0057, _motion),
    PeriodicMessage("Brake", 50.0, 0.0073, _brake),
    PeriodicMessage("Engine", 50.0, 0.0152, _engine),
    PeriodicMessage("TPMS", 16.0, 0.0216, _tpms),
    PeriodicMessage("CCVS1", 10.0, 0.0431, _ccvs1),
)


def scheduled_messages(schedule: CanSchedule) -> tuple[PeriodicMessage, ...]:
    """The messages a run sends: those of ``schedule.messages`` (all of :data:`MESSAGES` if None),
    each at its ``schedule.rates_hz`` rate where one is given."""
    known = {spec.name for spec in MESSAGES}
    unknown = sorted(set(schedule.messages or ()) - known) + sorted(set(schedule.rates_hz) - known)
    if unknown:
        raise ValueError(f"unknown CAN message(s) {unknown} in the schedule (known: {sorted(known)})")
    chosen = [spec for spec in MESSAGES if schedule.messages is None or spec.name in schedule.messages]
    return tuple(
        dataclasses.replace(spec, rate_hz=schedule.rates_hz[spec.name])
        if spec.name in schedule.rates_hz
        else spec
        for spec in chosen
    )


def bit_positions(signal: Signal) -> np.ndarray:
    """Payload bit of each raw bit of ``signal``, least significant first (bit b of byte i = 8 i + b).

    Intel (little-endian) signals run upwards from their start bit; Motorola (big-endian) signals
    start at their most significant bit and run down within a byte, then on from bit 7 of the next.
    """
    if signal.byte_order == "little_endian":
        return signal.start + np.arange(signal.length)
    positions = [signal.start]
    for _ in range(signal.length - 1):
        last = positions[-1]
        positions.append(last - 1 if last % 8 else last + 15)
    return np.array(positions[::-1])


def raw_values(signal: Signal, physical: np.ndarray) -> np.ndarray:
    """Raw integers of physical values (DBC units), clipped to the signal's range first, rounded
    half to even as cantools does (``round((value - offset) / scale)``), as two's complement bits."""
    if signal.is_float:
        raise ValueError(f"signal {signal.name}: float signals are not supported")
    clipped = np.clip(np.asarray(physical, dtype=np.float64), signal.minimum, signal.maximum)
    raw = np.rint((clipped - signal.offset) / signal.scale).astype(np.int64)
    return raw & ((1 << signal.length) - 1)


def encode_payloads(message: Message, physical: dict[str, np.ndarray]) -> np.ndarray:
    """Payloads of ``n`` frames of ``message``, shape (n, message.length), uint8: the bytes
    ``message.encode`` gives frame by frame for the same (clipped) values.

    ``physical`` maps every signal name to ``n`` values in DBC units. Of a multiplexed message, each
    multiplexed signal is written only into the frames whose multiplexer value selects it.
    """
    n = len(next(iter(physical.values())))
    payload = np.zeros((n, message.length), dtype=np.uint8)
    raws = {sig.name: raw_values(sig, physical[sig.name]) for sig in message.signals}
    mux = next((sig for sig in message.signals if sig.is_multiplexer), None)
    for sig in message.signals:
        raw = raws[sig.name]
        if sig.multiplexer_ids is not None and mux is not None:
            raw = np.where(np.isin(raws[mux.name], sig.multiplexer_ids), raw, 0)
        for bit, position in enumerate(bit_positions(sig).tolist()):
            payload[:, position // 8] |= (((raw >> bit) & 1) << (position % 8)).astype(np.uint8)
    return payload


@dataclass(frozen=True)
class EncodedMessage:
    """Every frame of one periodic message: log timestamps (Unix ns, CAN clock) and payloads."""

    frame_id: int
    is_extended: bool
    dlc: int
    stamps_ns: np.ndarray
    data: list[bytes]


def _encode_message(
    run: SimulatedRun, db: Database, spec: PeriodicMessage, rng: np.random.Generator | None
) -> EncodedMessage:
    """Encode every frame of one periodic message; ``rng`` draws the timestamp jitter (None: none)."""
    vehicle = run.vehicle
    times = frame_times_s(vehicle_duration_s(vehicle), spec.rate_hz, spec.phase_s)
    physical = spec.signals(sample_signals(vehicle, times), np.arange(len(times)))
    message = db.get_message_by_name(spec.name)
    flat = encode_payloads(message, physical).tobytes()
    size = message.length
    if rng is not None:
        jitter = rng.uniform(-run.can.jitter_s, run.can.jitter_s, len(times))
        times = times + jitter
    return EncodedMessage(
        frame_id=message.frame_id,
        is_extended=message.is_extended_frame,
        dlc=size,
        stamps_ns=epoch_ns(vehicle.start_time_ns, times, run.clock_offsets_s.get("can", 0.0)),
        data=[flat[i : i + size] for i in range(0, len(flat), size)],
    )


def encode_messages(run: SimulatedRun, db: Database | None = None) -> list[EncodedMessage]:
    """Encode every frame of every message the run's CAN schedule sends (raises ``ValueError`` or
    ``KeyError`` on a signal the vehicle bus lacks or the DBC cannot take)."""
    db = db or vehicle_dbc()
    rng = np.random.default_rng(run.can.jitter_seed) if run.can.jitter_s > 0.0 else None
    return [_encode_message(run, db, spec, rng) for spec in scheduled_messages(run.can)]


def ordered_frames(encoded: list[EncodedMessage]) -> Iterator[can.Message]:
    """The frames of ``encoded`` in log-timestamp order (absolute Unix s, CAN clock); frames of one
    instant in the order of ``encoded``."""
    if not encoded:
        return
    stamps, which, rows = interleave([e.stamps_ns for e in encoded])
    for time_ns, index, row in zip(stamps.tolist(), which.tolist(), rows.tolist(), strict=True):
        message = encoded[index]
        yield can.Message(
            timestamp=time_ns / _NS_PER_S,
            arbitration_id=message.frame_id,
            is_extended_id=message.is_extended,
            data=message.data[row],
            dlc=message.dlc,
            channel=CAN_CHANNEL,
            is_rx=True,
            check=True,
        )


def encode_frames(run: SimulatedRun, db: Database | None = None) -> list[can.Message]:
    """All frames of the run, sorted by log timestamp (absolute Unix s, CAN clock)."""
    return list(ordered_frames(encode_messages(run, db)))


def write_dbc(path: Path) -> Path:
    """Write :data:`VEHICLE_DBC` and check that cantools loads the written file."""
    with atomic_path(path) as tmp:
        tmp.write_text(VEHICLE_DBC, encoding="utf-8")
        cantools.database.load_file(tmp, database_format="dbc", strict=True)
    return path


def write_blf(frames: Iterable[can.Message], path: Path) -> Path:
    """Write frames as a Vector BLF log (absolute timestamps; header times from the frames)."""
    with atomic_path(path) as tmp, can.BLFWriter(tmp) as writer:
        for frame in frames:
            writer.on_message_received(frame)
    return path


def _asc_start_s(first: can.Message | None) -> float:
    """Measurement start for the ASC header: the first frame's time floored to the ms, Unix s.

    The ASC header date has ms resolution and frame times are relative to it, so starting on a
    whole ms keeps the absolute frame times exact to the µs of the frame lines.
    """
    first_ns = round(first.timestamp * _NS_PER_S) if first is not None else 0
    return (first_ns // 1_000_000) / 1000


def _asc_header_date(start_s: float) -> str:
    """ASC header date of a start time (local time, as CANoe writes it), ms zero-padded to 3 digits.

    python-can's writer leaves the ms unpadded (14 ms becomes ``.14``), which every reader,
    python-can's included, takes as 140 ms.
    """
    moment = datetime.fromtimestamp(start_s)
    return moment.strftime(f"%a %b %d %H:%M:%S.{moment.microsecond // 1000:03d} %Y")


def _set_asc_header_dates(path: Path, start_s: float) -> None:
    """Write the measurement start into the ``date`` and ``Begin Triggerblock`` lines."""
    date = _asc_header_date(start_s)
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    for index, line in enumerate(lines):
        if line.startswith("date "):
            lines[index] = f"date {date}\n"
        elif line.startswith("Begin Triggerblock "):
            lines[index] = f"Begin Triggerblock {date}\n"
    path.write_text("".join(lines), encoding="utf-8")


def write_asc(frames: Iterable[can.Message], path: Path) -> Path:
    """Write frames as a Vector ASC log (hex, times relative to the ms-aligned start).

    The ASC dates are local time, as python-can (and CANoe) write and read them.
    """
    frames = iter(frames)
    first = next(frames, None)
    with atomic_path(path) as tmp:
        start_s = _asc_start_s(first)
        with can.ASCWriter(tmp) as writer:
            writer.log_event(f"Trigger: bus 1 vehicle CAN, database {DBC_FILE_NAME}", start_s)
            for frame in itertools.chain([first] if first is not None else [], frames):
                writer.on_message_received(frame)
        _set_asc_header_dates(tmp, start_s)
    return path


def write_can(run: SimulatedRun, run_dir: Path) -> list[Path]:
    """Write ``vehicle.dbc`` and the bus log in ``run.formats.can`` into ``run_dir``."""
    fmt = run.formats.can
    if fmt not in CAN_FILE_NAMES:
        raise WriterError(run_dir, f"unknown CAN format {fmt!r} (expected one of {sorted(CAN_FILE_NAMES)})")
    dbc_path = write_dbc(run_dir / DBC_FILE_NAME)
    log_path = run_dir / CAN_FILE_NAMES[fmt]
    try:
        encoded = encode_messages(run)
    except (ValueError, KeyError) as exc:
        raise WriterError(log_path, f"cannot encode the vehicle signals: {exc}") from exc
    writer = write_blf if fmt == "blf" else write_asc
    return [dbc_path, writer(ordered_frames(encoded), log_path)]
