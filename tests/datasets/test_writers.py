"""Round trips of the raw-format writers: every file is read back with its reference library."""

from __future__ import annotations

import csv
import dataclasses
import math
import pickle
import struct
from datetime import UTC, datetime, timedelta
from pathlib import Path

import can
import cantools
import numpy as np
import pyarrow as pa
import pytest
from asammdf import MDF
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from nptdms import TdmsFile
from rosbags.rosbag1 import Reader as Bag1Reader
from rosbags.typesys import Stores, get_typestore

from datasets.errors import DatasetError, WriterError
from datasets.model import (
    VEHICLE_SIGNALS,
    WHEELS,
    DaqChannel,
    DaqRecording,
    RunFormats,
    SimulatedRun,
    VehicleBus,
)
from datasets.writers import DBC_FILE_NAME, vehicle_dbc, write_raw_files
from datasets.writers import daq as daq_writers
from datasets.writers.atomic import atomic_path
from datasets.writers.can_bus import MESSAGES, encode_frames, write_asc, write_blf, write_can, write_dbc
from datasets.writers.daq import write_csv, write_mdf4, write_tdms
from datasets.writers.nav import REFERENCE_LAT_DEG, REFERENCE_LON_DEG, write_mcap, write_nav, write_ros1_bag

START_NS = 1_700_000_000_123_456_789  # deliberately not a whole microsecond
DAQ_RATE_HZ = 1000.0
DAQ_SAMPLES = 3500  # 3.5 s: three full 1 s TDMS segments and a partial one
BUS_RATE_HZ = 1000.0
BUS_SAMPLES = 3501  # 0 .. 3.5 s
ADC_STEP_V = 20.0 / 2**16
OFFSETS_S = {"daq": 0.0, "can": 0.0123457, "nav": -0.0042}
DBC_RESOLUTION = {  # signal -> (source signal, factor to DBC units, DBC scale)
    "WS_FL": ("wheel_speed_FL_kmh", 1.0, 0.01),
    "WS_RR": ("wheel_speed_RR_kmh", 1.0, 0.01),
    "SteerAngle": ("steer_wheel_angle_deg", 1.0, 0.1),
    "SteerRate": ("steer_wheel_rate_deg_s", 1.0, 1.0),
    "BrakePressure": ("brake_pressure_bar", 1.0, 0.1),
    "EngineTorque": ("engine_torque_nm", 1.0, 0.1),
    "EngineSpeed": ("engine_speed_rpm", 1.0, 0.25),
    "LongAccel": ("ax_m_s2", 1.0, 0.001),
    "LatAccel": ("ay_m_s2", 1.0, 0.001),
    "YawRate": ("yaw_rate_rad_s", 180.0 / math.pi, 0.01),
    "TirePressure_RL": ("tire_pressure_RL_kpa", 1.0, 0.5),
    "TireTemp_FR": ("tire_temp_FR_c", 1.0, 1.0),
    "WheelBasedVehicleSpeed": ("speed_m_s", 3.6, 1 / 256),
}


def _vehicle_signals(t: np.ndarray) -> dict[str, np.ndarray]:
    """Plausible made-up vehicle signals in the units of VEHICLE_SIGNALS."""
    w = 2 * np.pi
    speed = 13.4 + 2.0 * np.sin(w * 0.2 * t)
    yaw_rate = 0.3 * np.sin(w * 0.5 * t)
    sig = {
        "speed_m_s": speed,
        "ax_m_s2": 0.8 * np.sin(w * 0.2 * t + 1.0),
        "ay_m_s2": 3.0 * np.sin(w * 0.5 * t),
        "az_m_s2": 9.81 + 0.2 * np.sin(w * 7.0 * t),
        "roll_rate_rad_s": 0.05 * np.sin(w * 0.5 * t + 0.3),
        "pitch_rate_rad_s": 0.02 * np.sin(w * 1.1 * t),
        "yaw_rate_rad_s": yaw_rate,
        "yaw_rad": 0.4 + 0.3 / (w * 0.5) * (1 - np.cos(w * 0.5 * t)),
        "pos_x_m": 120.0 + speed * t,
        "pos_y_m": -35.0 + 2.0 * t,
        "steer_wheel_angle_deg": 45.0 * np.sin(w * 0.5 * t),
        "steer_wheel_rate_deg_s": 45.0 * w * 0.5 * np.cos(w * 0.5 * t),
        "brake_pressure_bar": np.clip(30.0 * np.sin(w * 0.3 * t), 0.0, None),
        "brake_switch": (np.sin(w * 0.3 * t) > 0.1).astype(np.float64),
        "engine_torque_nm": 80.0 * np.sin(w * 0.3 * t),
        "engine_speed_rpm": 2000.0 + 300.0 * np.sin(w * 0.2 * t),
    }
    for i, wheel in enumerate(WHEELS):
        sig[f"wheel_speed_{wheel}_kmh"] = speed * 3.6 * (1 + 0.01 * i) + 0.5 * np.sin(w * 3 * t)
        sig[f"tire_pressure_{wheel}_kpa"] = 206.8 + 5.0 * i + 1.5 * np.sin(w * 0.7 * t)
        sig[f"tire_temp_{wheel}_c"] = 30.0 + 2.0 * i + 0.4 * t
    return sig


def _adc(volts: np.ndarray) -> np.ndarray:
    """Volts quantised to the 16-bit step of a +-10 V input."""
    return np.round(volts / ADC_STEP_V) * ADC_STEP_V


def _daq_channels(t: np.ndarray) -> tuple[DaqChannel, ...]:
    """Six accelerometer channels and an encoder (volts) and one integer counter."""
    channels = []
    for i, (wheel, axis) in enumerate((w, a) for w in ("FL", "FR") for a in ("X", "Y", "Z")):
        volts = 2.0 * np.sin(2 * np.pi * (13.0 + 3 * i) * t) + 0.1 * i
        channels.append(DaqChannel(f"{wheel}_Acc_{axis}", _adc(volts), "V", f"{wheel} {axis}"))
    channels.append(DaqChannel("FR_Enc", _adc(5.0 * ((t * 7.3) % 1.0)), "V", "FR encoder"))
    pulses = (np.arange(len(t)) * 3 // 7).astype(np.int64)
    channels.append(DaqChannel("FR_Pulses", pulses, "counts", "pulses"))
    return tuple(channels)


@pytest.fixture(scope="module")
def run() -> SimulatedRun:
    """A 3.5 s synthetic run (DAQ and vehicle bus at 1 kHz)."""
    t_daq = np.arange(DAQ_SAMPLES) / DAQ_RATE_HZ
    t_bus = np.arange(BUS_SAMPLES) / BUS_RATE_HZ
    return SimulatedRun(
        run_id="sine_30mph_30psi",
        formats=RunFormats(),
        daq=DaqRecording("DAQ", START_NS, DAQ_RATE_HZ, _daq_channels(t_daq)),
        vehicle=VehicleBus(START_NS, BUS_RATE_HZ, _vehicle_signals(t_bus)),
        clock_offsets_s=dict(OFFSETS_S),
        truth_revolutions=pa.table({"rev": pa.array([], pa.int64())}),
        truth_signals=pa.table({"time_ns": pa.array([], pa.int64())}),
    )


def test_fixture_has_every_vehicle_signal(run: SimulatedRun) -> None:
    assert set(run.vehicle.signals) == set(VEHICLE_SIGNALS)


# --- DAQ ---------------------------------------------------------------------------------------


def _tdms_segment_count(path: Path) -> int:
    """Walk the TDMS lead-ins (28 bytes each: tag, ToC, version, next-segment offset, raw offset)."""
    data = path.read_bytes()
    pos, count = 0, 0
    while pos < len(data):
        tag, _toc, _version, next_offset, _raw = struct.unpack_from("<4siiQQ", data, pos)
        assert tag == b"TDSm"
        pos += 28 + next_offset
        count += 1
    return count


def test_tdms_round_trip(run: SimulatedRun, tmp_path: Path) -> None:
    path = write_tdms(run, tmp_path / "daq.tdms")
    assert _tdms_segment_count(path) == 4

    tdms = TdmsFile.read(path, raw_timestamps=True)
    assert tdms.properties["name"] == run.run_id
    assert "author" in tdms.properties
    assert [g.name for g in tdms.groups()] == ["DAQ"]
    group = tdms["DAQ"]
    assert "description" in group.properties
    assert [c.name for c in group.channels()] == [c.name for c in run.daq.channels]
    for source in run.daq.channels:
        channel = group[source.name]
        values = channel[:]
        assert values.dtype == source.values.dtype
        np.testing.assert_array_equal(values, source.values)
        props = channel.properties
        assert props["wf_start_time"].as_datetime64("ns") == np.datetime64(START_NS, "ns")
        assert props["wf_increment"] == pytest.approx(1.0 / DAQ_RATE_HZ, rel=1e-15)
        assert props["wf_start_offset"] == 0.0
        assert props["wf_samples"] == DAQ_SAMPLES
        assert props["unit_string"] == source.unit
        assert props["NI_ChannelName"] == source.name
        assert props["description"] == source.description
        track = channel.time_track(absolute_time=True, accuracy="ns")
        assert track[0] == np.datetime64(START_NS, "ns")
        assert track[-1] - track[0] == np.timedelta64(round((DAQ_SAMPLES - 1) * 1e9 / DAQ_RATE_HZ), "ns")

    # A reader that converts timestamps itself (µs) gets the start truncated to the µs.
    default = TdmsFile.read(path)
    start_us = default["DAQ"][run.daq.channels[0].name].properties["wf_start_time"]
    assert start_us == np.datetime64(START_NS // 1000, "us")


def test_mdf4_round_trip(run: SimulatedRun, tmp_path: Path) -> None:
    path = write_mdf4(run, tmp_path / "daq.mf4")
    with MDF(path) as mdf:
        assert mdf.version == "4.10"
        assert len(mdf.groups) == 1
        assert mdf.groups[0].channel_group.acq_name == "DAQ"
        assert mdf.header.abs_time == START_NS
        # asammdf converts abs_time (ns) to a datetime via float seconds, rounding to the µs.
        start = datetime.fromtimestamp(START_NS // 1000 / 1e6, tz=UTC)
        assert abs(mdf.header.start_time - start) <= timedelta(microseconds=1)
        assert [fh.abs_time for fh in mdf.file_history] == [START_NS]
        expected_t = np.arange(DAQ_SAMPLES) / DAQ_RATE_HZ
        for source in run.daq.channels:
            signal = mdf.get(source.name, group=0)
            assert signal.unit == source.unit
            assert signal.samples.dtype.kind == source.values.dtype.kind
            np.testing.assert_array_equal(signal.samples, source.values)
            np.testing.assert_allclose(signal.timestamps, expected_t, rtol=0, atol=1e-12)


def test_csv_round_trip(run: SimulatedRun, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(daq_writers, "CSV_BLOCK_ROWS", 1000)  # several blocks, one partial
    path = write_csv(run, tmp_path / "daq.csv")
    with path.open(newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    header, body = rows[0], rows[1:]
    assert header == ["time_s", *(c.name for c in run.daq.channels)]
    assert len(body) == DAQ_SAMPLES
    columns = list(zip(*body, strict=True))
    np.testing.assert_array_equal(np.array(columns[0], dtype=float), np.arange(DAQ_SAMPLES) / DAQ_RATE_HZ)
    for source, text in zip(run.daq.channels, columns[1:], strict=True):
        if source.values.dtype.kind in "iu":
            assert all(v.lstrip("-").isdigit() for v in text)
            np.testing.assert_array_equal(np.array(text, dtype=np.int64), source.values)
        else:
            np.testing.assert_array_equal(np.array(text, dtype=np.float64), source.values)


# --- CAN ---------------------------------------------------------------------------------------


def test_dbc_file(tmp_path: Path) -> None:
    path = write_dbc(tmp_path / DBC_FILE_NAME)
    db = cantools.database.load_file(path, strict=True)
    ids = {m.name: (m.frame_id, m.is_extended_frame, m.length) for m in db.messages}
    assert ids == {
        "WheelSpeeds": (0x4A0, False, 8),
        "SteeringWheel": (0x0C2, False, 8),
        "Brake": (0x1A0, False, 4),
        "Engine": (0x280, False, 8),
        "VehicleMotion": (0x130, False, 6),
        "TPMS": (0x3B0, False, 4),
        "CCVS1": (0x18FEF121, True, 8),
    }
    ccvs1 = db.get_message_by_name("CCVS1")
    assert ccvs1.protocol == "j1939"
    frame_id = cantools.j1939.frame_id_unpack(ccvs1.frame_id)
    assert cantools.j1939.pgn_pack(0, frame_id.data_page, frame_id.pdu_format, frame_id.pdu_specific) == 65265
    assert (frame_id.priority, frame_id.source_address) == (6, 0x21)
    speed = ccvs1.get_signal_by_name("WheelBasedVehicleSpeed")
    assert (speed.start, speed.length, speed.byte_order, speed.scale) == (8, 16, "little_endian", 1 / 256)
    steer = db.get_message_by_name("SteeringWheel").get_signal_by_name("SteerAngle")
    assert (steer.byte_order, steer.is_signed, steer.length, steer.scale) == ("big_endian", True, 16, 0.1)
    brake = db.get_message_by_name("Brake").get_signal_by_name("BrakePressure")
    assert (brake.byte_order, brake.length, brake.scale) == ("big_endian", 12, 0.1)
    tpms = db.get_message_by_name("TPMS")
    assert tpms.is_multiplexed()
    assert {s.name: s.multiplexer_ids for s in tpms.signals if s.name.startswith("TirePressure")} == {
        f"TirePressure_{w}": [i] for i, w in enumerate(WHEELS)
    }
    assert db.get_message_by_name("WheelSpeeds").get_signal_by_name("WS_FL").unit == "km/h"
    text = path.read_text(encoding="utf-8")
    assert 'BA_ "ProtocolType" "J1939";' in text
    assert 'BA_ "VFrameFormat" BO_ 2566844705 3;' in text
    assert [m.name for m in vehicle_dbc().messages] == [m.name for m in db.messages]


def _read_can(path: Path) -> list[can.Message]:
    if path.suffix == ".blf":
        return list(can.BLFReader(path))
    return list(can.ASCReader(path, relative_timestamp=False))


@pytest.mark.parametrize("fmt", ["blf", "asc"])
def test_can_log_round_trip(run: SimulatedRun, tmp_path: Path, fmt: str) -> None:
    path = tmp_path / f"can.{fmt}"
    (write_blf if fmt == "blf" else write_asc)(encode_frames(run), path)
    frames = _read_can(path)
    db = vehicle_dbc()
    # BLF keeps ns (within float64 precision of Unix seconds); ASC lines have µs.
    time_tol_s = 1e-6 if fmt == "blf" else 1.5e-6

    assert all(f.channel == 0 for f in frames)  # python-can 0 = "CAN 1" in the file
    stamps = np.array([f.timestamp for f in frames])
    assert np.all(np.diff(stamps) > 0)  # sorted, and each message has its own phase

    duration_s = (BUS_SAMPLES - 1) / BUS_RATE_HZ
    start_s = START_NS / 1e9 + OFFSETS_S["can"]
    by_id = {m.frame_id: m for m in db.messages}
    decoded: dict[str, list[tuple[float, dict]]] = {}
    for frame in frames:
        message = by_id[frame.arbitration_id]
        assert frame.is_extended_id == message.is_extended_frame
        assert frame.dlc == message.length
        decoded.setdefault(message.name, []).append((frame.timestamp, message.decode(frame.data)))

    for spec in MESSAGES:
        assert 0 < spec.phase_s < 1 / spec.rate_hz
        entries = decoded[spec.name]
        expected_count = math.floor((duration_s - spec.phase_s) * spec.rate_hz + 1e-9) + 1
        assert len(entries) == expected_count, spec.name
        true_t = np.array([ts for ts, _ in entries]) - start_s
        expected_t = spec.phase_s + np.arange(expected_count) / spec.rate_hz
        np.testing.assert_allclose(true_t, expected_t, rtol=0, atol=time_tol_s, err_msg=spec.name)

        bus_t = run.vehicle.time_s()
        for (ts, values), t in zip(entries, expected_t, strict=True):
            for sig, (source, factor, scale) in DBC_RESOLUTION.items():
                if sig in values:
                    # a frame carries the signal at its own send instant (linear between bus samples)
                    expected = np.interp(t, bus_t, run.vehicle.signals[source]) * factor
                    assert values[sig] == pytest.approx(expected, abs=scale / 2 + 1e-9), (spec.name, sig, ts)

    counters = [v["SteerCounter"] for _, v in decoded["SteeringWheel"]]
    assert counters == [k % 16 for k in range(len(counters))]
    muxes = [v["TPMS_WheelIndex"] for _, v in decoded["TPMS"]]
    assert muxes == [k % 4 for k in range(len(muxes))]
    assert {frozenset(v) for _, v in decoded["TPMS"]} == {
        frozenset({"TPMS_WheelIndex", f"TirePressure_{w}", f"TireTemp_{w}"}) for w in WHEELS
    }
    switch = [v["BrakeSwitch"] for _, v in decoded["Brake"]]
    assert set(switch) == {0, 1}


def test_asc_header_dates_follow_the_first_frame(run: SimulatedRun, tmp_path: Path) -> None:
    path = write_asc(encode_frames(run), tmp_path / "can.asc")
    lines = path.read_text(encoding="utf-8").splitlines()
    trigger = next(ln for ln in lines if ln.startswith("Begin Triggerblock "))
    assert lines[0] == "date " + trigger.removeprefix("Begin Triggerblock ")
    assert lines[1] == "base hex  timestamps absolute"


def test_can_values_are_clipped_to_the_dbc_range(run: SimulatedRun) -> None:
    signals = dict(run.vehicle.signals)
    signals["wheel_speed_FL_kmh"] = np.full(BUS_SAMPLES, 900.0)
    signals["brake_pressure_bar"] = np.full(BUS_SAMPLES, -5.0)
    clipped = dataclasses.replace(run, vehicle=dataclasses.replace(run.vehicle, signals=signals))
    db = vehicle_dbc()
    decoded = [db.decode_message(f.arbitration_id, f.data) for f in encode_frames(clipped, db)]
    assert {d["WS_FL"] for d in decoded if "WS_FL" in d} == {655.35}
    assert {d["BrakePressure"] for d in decoded if "BrakePressure" in d} == {0.0}


# --- IMU / GPS ---------------------------------------------------------------------------------

NAV_RATES_HZ = {"/imu/data": 100.0, "/vbox/velocity": 100.0, "/vbox/fix": 20.0}


def _expected_nav_ns(topic: str) -> np.ndarray:
    """Epoch ns of the topic's messages: every 1/rate s on the true clock, plus the nav offset."""
    rate = NAV_RATES_HZ[topic]
    count = math.floor((BUS_SAMPLES - 1) / BUS_RATE_HZ * rate + 1e-9) + 1
    return START_NS + np.rint((np.arange(count) / rate + OFFSETS_S["nav"]) * 1e9).astype(np.int64)


def _bus_index(stamp_ns: int) -> int:
    """Vehicle sample index of a nav stamp (undoing the nav clock offset)."""
    return round(((stamp_ns - START_NS) / 1e9 - OFFSETS_S["nav"]) * BUS_RATE_HZ)


def _check_nav_message(run: SimulatedRun, topic: str, msg: object, stamp_ns: int) -> None:
    """Field values of one decoded nav message against the vehicle signals."""
    s = run.vehicle.signals
    i = _bus_index(stamp_ns)
    assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == stamp_ns
    if topic == "/imu/data":
        assert msg.header.frame_id == "imu_link"
        acc, rate, q = msg.linear_acceleration, msg.angular_velocity, msg.orientation
        assert (acc.x, acc.y, acc.z) == (s["ax_m_s2"][i], s["ay_m_s2"][i], s["az_m_s2"][i])
        assert (rate.x, rate.y, rate.z) == (
            s["roll_rate_rad_s"][i],
            s["pitch_rate_rad_s"][i],
            s["yaw_rate_rad_s"][i],
        )
        assert math.atan2(2 * q.w * q.z, 1 - 2 * q.z**2) == pytest.approx(s["yaw_rad"][i], abs=1e-12)
        assert (q.x, q.y) == (0.0, 0.0)
        assert np.all(np.diag(np.reshape(msg.linear_acceleration_covariance, (3, 3))) > 0)
    elif topic == "/vbox/velocity":
        assert msg.twist.linear.x == s["speed_m_s"][i]
        assert msg.twist.angular.z == s["yaw_rate_rad_s"][i]
    else:
        # Flat earth around the reference point: ~111.0 km per degree of latitude here, and
        # cos(latitude) times ~111.3 km per degree of longitude.
        north_km = (msg.latitude - REFERENCE_LAT_DEG) * 110.99
        east_km = (msg.longitude - REFERENCE_LON_DEG) * 111.32 * math.cos(math.radians(REFERENCE_LAT_DEG))
        assert north_km * 1000 == pytest.approx(s["pos_y_m"][i], rel=2e-3)
        assert east_km * 1000 == pytest.approx(s["pos_x_m"][i], rel=2e-3)
        assert msg.altitude == 634.0
        assert msg.status.status == 0


def test_mcap_round_trip(run: SimulatedRun, tmp_path: Path) -> None:
    path = write_mcap(run, tmp_path / "nav.mcap")
    with path.open("rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2"
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        assert {t: s.name for t, s in schemas.items()} == {
            "/imu/data": "sensor_msgs/msg/Imu",
            "/vbox/velocity": "geometry_msgs/msg/TwistStamped",
            "/vbox/fix": "sensor_msgs/msg/NavSatFix",
        }
        assert all(s.encoding == "ros2msg" for s in schemas.values())
        assert b"MSG: std_msgs/Header" in schemas["/imu/data"].data
        assert all(c.message_encoding == "cdr" for c in summary.channels.values())
        stamps: dict[str, list[int]] = {t: [] for t in NAV_RATES_HZ}
        last_log_time = 0
        for _schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            assert message.log_time == message.publish_time
            assert message.log_time >= last_log_time  # written in time order
            last_log_time = message.log_time
            stamps[channel.topic].append(message.log_time)
            _check_nav_message(run, channel.topic, decoded, message.log_time)
    for topic, times in stamps.items():
        np.testing.assert_array_equal(times, _expected_nav_ns(topic), err_msg=topic)


def test_ros1_bag_round_trip(run: SimulatedRun, tmp_path: Path) -> None:
    path = write_ros1_bag(run, tmp_path / "nav.bag")
    typestore = get_typestore(Stores.ROS1_NOETIC)
    with Bag1Reader(path) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types == {
            "/imu/data": "sensor_msgs/msg/Imu",
            "/vbox/velocity": "geometry_msgs/msg/TwistStamped",
            "/vbox/fix": "sensor_msgs/msg/NavSatFix",
        }
        for connection in reader.connections:
            assert connection.digest == typestore.generate_msgdef(connection.msgtype)[1]
        stamps: dict[str, list[int]] = {t: [] for t in NAV_RATES_HZ}
        seqs: dict[str, list[int]] = {t: [] for t in NAV_RATES_HZ}
        for connection, timestamp, raw in reader.messages():
            msg = typestore.deserialize_ros1(raw, connection.msgtype)
            stamps[connection.topic].append(timestamp)
            seqs[connection.topic].append(msg.header.seq)
            _check_nav_message(run, connection.topic, msg, timestamp)
    for topic, times in stamps.items():
        np.testing.assert_array_equal(times, _expected_nav_ns(topic), err_msg=topic)
        assert seqs[topic] == list(range(len(times)))


# --- the whole run directory -------------------------------------------------------------------

FORMAT_CASES = [
    (RunFormats("tdms", "blf", "mcap"), ["can.blf", "daq.tdms", "nav.mcap", "vehicle.dbc"]),
    (RunFormats("mdf4", "asc", "ros1"), ["can.asc", "daq.mf4", "nav.bag", "vehicle.dbc"]),
    (RunFormats("csv", "blf", "ros1"), ["can.blf", "daq.csv", "nav.bag", "vehicle.dbc"]),
]


@pytest.mark.parametrize(("formats", "names"), FORMAT_CASES)
def test_write_raw_files_layout(run: SimulatedRun, tmp_path: Path, formats: RunFormats, names: list) -> None:
    run_dir = tmp_path / "logs" / run.run_id
    paths = write_raw_files(dataclasses.replace(run, formats=formats), run_dir)
    assert paths == sorted(paths)
    assert [p.name for p in paths] == names
    assert sorted(p.name for p in run_dir.iterdir()) == names  # no temporary files left


@pytest.mark.parametrize(("formats", "names"), FORMAT_CASES)
def test_output_is_deterministic(run: SimulatedRun, tmp_path: Path, formats: RunFormats, names: list) -> None:
    formatted = dataclasses.replace(run, formats=formats)
    first = write_raw_files(formatted, tmp_path / "a")
    second = write_raw_files(formatted, tmp_path / "b")
    for a, b in zip(first, second, strict=True):
        assert a.read_bytes() == b.read_bytes(), a.name


def test_write_can_returns_dbc_and_log(run: SimulatedRun, tmp_path: Path) -> None:
    paths = write_can(run, tmp_path)
    assert [p.name for p in paths] == [DBC_FILE_NAME, "can.blf"]


# --- errors and atomic writes ------------------------------------------------------------------


def test_unknown_format_writes_nothing(run: SimulatedRun, tmp_path: Path) -> None:
    bad = dataclasses.replace(run, formats=RunFormats(nav="rosbag3"))
    with pytest.raises(WriterError, match="rosbag3"):
        write_raw_files(bad, tmp_path / "run")
    assert not (tmp_path / "run").exists() or not any((tmp_path / "run").iterdir())


def test_failing_writer_leaves_no_file(run: SimulatedRun, tmp_path: Path) -> None:
    channels = (*run.daq.channels, DaqChannel("Short", np.zeros(10), "V"))
    broken = dataclasses.replace(run, daq=dataclasses.replace(run.daq, channels=channels))
    for writer, name in ((write_tdms, "daq.tdms"), (write_mdf4, "daq.mf4"), (write_csv, "daq.csv")):
        with pytest.raises(WriterError) as info:
            writer(broken, tmp_path / name)
        assert info.value.path == tmp_path / name
        assert "differ in length" in info.value.reason
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("formats", [RunFormats("csv", "blf", "mcap"), RunFormats("csv", "asc", "ros1")])
def test_missing_vehicle_signal_is_a_writer_error(
    run: SimulatedRun, tmp_path: Path, formats: RunFormats
) -> None:
    for missing, kind in (("speed_m_s", "can"), ("pos_x_m", "nav")):
        signals = {k: v for k, v in run.vehicle.signals.items() if k != missing}
        broken = dataclasses.replace(
            run, formats=formats, vehicle=dataclasses.replace(run.vehicle, signals=signals)
        )
        run_dir = tmp_path / kind
        run_dir.mkdir()
        with pytest.raises(WriterError, match=missing):
            (write_can if kind == "can" else write_nav)(broken, run_dir)
        assert all(p.name == DBC_FILE_NAME for p in run_dir.iterdir())


def test_atomic_path_keeps_the_old_file_on_error(tmp_path: Path) -> None:
    final = tmp_path / "data.bin"
    final.write_bytes(b"old")
    with pytest.raises(WriterError) as info, atomic_path(final) as tmp:
        assert not tmp.exists()
        assert tmp.parent == final.parent and tmp.suffix == final.suffix
        tmp.write_bytes(b"partial")
        raise RuntimeError("disk on fire")
    assert "disk on fire" in str(info.value)
    assert isinstance(info.value.__cause__, RuntimeError)
    assert final.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["data.bin"]

    with atomic_path(final) as tmp:
        tmp.write_bytes(b"new")
        assert final.read_bytes() == b"old"
    assert final.read_bytes() == b"new"
    assert [p.name for p in tmp_path.iterdir()] == ["data.bin"]


def test_atomic_path_requires_a_file(tmp_path: Path) -> None:
    with pytest.raises(WriterError, match="no file"), atomic_path(tmp_path / "x.csv"):
        pass
    assert list(tmp_path.iterdir()) == []


def test_writer_error_is_a_dataset_error_and_pickles(tmp_path: Path) -> None:
    error = WriterError(tmp_path / "can.blf", "bus off")
    assert isinstance(error, DatasetError)
    copy = pickle.loads(pickle.dumps(error))
    assert (copy.path, copy.reason, str(copy)) == (error.path, error.reason, str(error))
    assert "can.blf" in str(error) and "bus off" in str(error)


def test_asc_header_date_pads_milliseconds_to_three_digits(tmp_path):
    """14 ms must read back as 14 ms (python-can's own writer would write '.14', read as 140 ms)."""
    from datasets.writers.can_bus import write_asc

    start = 1_497_450_600.014
    frames = [
        can.Message(timestamp=start + 0.0005 + k * 0.01, arbitration_id=0x4A0, data=bytes(8), channel=0)
        for k in range(3)
    ]
    path = write_asc(frames, tmp_path / "can.asc")
    header = path.read_text().splitlines()[0]
    assert header.endswith(".014 2017") or ".014 " in header
    read = list(can.ASCReader(path, relative_timestamp=False))
    assert read[0].timestamp == pytest.approx(frames[0].timestamp, abs=2e-6)
