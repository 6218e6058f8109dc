"""IMU and GPS (VBox) logs: MCAP with ROS 2 messages, or a ROS 1 bag.

Topics (rates in Hz): ``/imu/data`` ``sensor_msgs/Imu`` (100), ``/vbox/velocity``
``geometry_msgs/TwistStamped`` (100), ``/vbox/fix`` ``sensor_msgs/NavSatFix`` (20). Each message
carries the :class:`~datasets.model.VehicleBus` signals at its true time (interpolated); header stamps,
MCAP log / publish times and bag record times are that time plus ``run.clock_offsets_s["nav"]``,
Unix epoch ns.

The messages of a topic are built at once as nested dicts of columns with ROS 2 field names
(``header.seq`` is kept for ROS 1 and left out of CDR, which has no such field): encoded to CDR as
whole columns for MCAP (:mod:`datasets.writers.cdr`, the bytes mcap-ros2-support's encoder writes)
and written with the mcap library as mcap-ros2-support's writer does, or converted message by
message to rosbags ROS 1 message objects for the bag.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mcap_ros2
import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER as MCAP_LIBRARY
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.interfaces import Nodetype
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from datasets.errors import WriterError
from datasets.model import SimulatedRun
from datasets.writers.atomic import atomic_path
from datasets.writers.cdr import Columns, encode_cdr
from datasets.writers.sampling import epoch_ns, frame_times_s, interleave, sample_signals, vehicle_duration_s

NAV_FILE_NAMES: dict[str, str] = {"mcap": "nav.mcap", "ros1": "nav.bag"}
MCAP_CHUNK_BYTES = 1024 * 1024

# Reference point of the test area's local east/north coordinates (WGS84).
REFERENCE_LAT_DEG = 37.2296
REFERENCE_LON_DEG = -80.4139
REFERENCE_ALT_M = 634.0

_WGS84_A_M = 6_378_137.0
_WGS84_E2 = 6.694379990141317e-3
_NS_PER_S = 1_000_000_000

# Fixed covariances (row-major 3x3, diagonal): IMU orientation rad^2, angular velocity (rad/s)^2,
# linear acceleration (m/s^2)^2; GPS position m^2 (east, north, up).
_ORIENTATION_COV = (1e-4, 1e-4, 4e-4)
_ANGULAR_VELOCITY_COV = (2.5e-5, 2.5e-5, 2.5e-5)
_LINEAR_ACCELERATION_COV = (1e-3, 1e-3, 1e-3)
_POSITION_COV = (4e-4, 4e-4, 2.5e-3)
_COVARIANCE_TYPE_DIAGONAL_KNOWN = 2
_STATUS_FIX = 0
_SERVICE_GPS = 1

Message = dict[str, Any]


def diagonal(values: tuple[float, float, float]) -> list[float]:
    """Row-major 3x3 matrix with ``values`` on the diagonal."""
    out = [0.0] * 9
    out[0], out[4], out[8] = values
    return out


def local_to_geodetic(east_m: np.ndarray, north_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flat-earth conversion of local east / north (m) around the reference point to lat / lon (deg).

    Uses the WGS84 meridian and prime-vertical radii of curvature at the reference latitude.
    """
    phi = math.radians(REFERENCE_LAT_DEG)
    w = 1.0 - _WGS84_E2 * math.sin(phi) ** 2
    r_meridian = _WGS84_A_M * (1.0 - _WGS84_E2) / w**1.5
    r_normal = _WGS84_A_M / math.sqrt(w)
    lat = REFERENCE_LAT_DEG + np.degrees(np.asarray(north_m) / r_meridian)
    lon = REFERENCE_LON_DEG + np.degrees(np.asarray(east_m) / (r_normal * math.cos(phi)))
    return lat, lon


def _header(stamps_ns: np.ndarray, frame_id: str) -> Columns:
    """``std_msgs/Header`` columns from Unix epoch ns stamps (``seq`` counts the topic's messages)."""
    sec, nanosec = np.divmod(stamps_ns, _NS_PER_S)
    return {"seq": np.arange(len(stamps_ns)), "stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame_id}


def _imu(v: dict[str, np.ndarray], stamps_ns: np.ndarray) -> Columns:
    """``sensor_msgs/Imu``: specific force m/s^2, body rates rad/s, orientation from the heading."""
    half_yaw = 0.5 * v["yaw_rad"]
    return {
        "header": _header(stamps_ns, "imu_link"),
        "orientation": {"x": 0.0, "y": 0.0, "z": np.sin(half_yaw), "w": np.cos(half_yaw)},
        "orientation_covariance": diagonal(_ORIENTATION_COV),
        "angular_velocity": {
            "x": v["roll_rate_rad_s"],
            "y": v["pitch_rate_rad_s"],
            "z": v["yaw_rate_rad_s"],
        },
        "angular_velocity_covariance": diagonal(_ANGULAR_VELOCITY_COV),
        "linear_acceleration": {"x": v["ax_m_s2"], "y": v["ay_m_s2"], "z": v["az_m_s2"]},
        "linear_acceleration_covariance": diagonal(_LINEAR_ACCELERATION_COV),
    }


def _velocity(v: dict[str, np.ndarray], stamps_ns: np.ndarray) -> Columns:
    """``geometry_msgs/TwistStamped``: ground speed m/s along x, yaw rate rad/s about z."""
    return {
        "header": _header(stamps_ns, "vbox"),
        "twist": {
            "linear": {"x": v["speed_m_s"], "y": 0.0, "z": 0.0},
            "angular": {"x": 0.0, "y": 0.0, "z": v["yaw_rate_rad_s"]},
        },
    }


def _fix(v: dict[str, np.ndarray], stamps_ns: np.ndarray) -> Columns:
    """``sensor_msgs/NavSatFix``: latitude / longitude deg, altitude m."""
    latitude, longitude = local_to_geodetic(v["pos_x_m"], v["pos_y_m"])
    return {
        "header": _header(stamps_ns, "gps"),
        "status": {"status": _STATUS_FIX, "service": _SERVICE_GPS},
        "latitude": latitude,
        "longitude": longitude,
        "altitude": REFERENCE_ALT_M,
        "position_covariance": diagonal(_POSITION_COV),
        "position_covariance_type": _COVARIANCE_TYPE_DIAGONAL_KNOWN,
    }


@dataclass(frozen=True)
class Topic:
    """One published topic: name, rosbags-normalised type name, rate (Hz) and the builder of its
    message columns from the vehicle signals at the message times and their stamps (Unix ns)."""

    name: str
    msgtype: str
    rate_hz: float
    build: Callable[[dict[str, np.ndarray], np.ndarray], Columns]


TOPICS: tuple[Topic, ...] = (
    Topic("/imu/data", "sensor_msgs/msg/Imu", 100.0, _imu),
    Topic("/vbox/velocity", "geometry_msgs/msg/TwistStamped", 100.0, _velocity),
    Topic("/vbox/fix", "sensor_msgs/msg/NavSatFix", 20.0, _fix),
)


@dataclass(frozen=True)
class TopicMessages:
    """Every message of one topic: Unix epoch ns stamps and the message columns."""

    stamps_ns: np.ndarray
    columns: Columns


def topic_messages(run: SimulatedRun) -> list[TopicMessages]:
    """The messages of each topic of :data:`TOPICS`, in that order."""
    vehicle = run.vehicle
    offset_s = run.clock_offsets_s.get("nav", 0.0)
    out = []
    for topic in TOPICS:
        times = frame_times_s(vehicle_duration_s(vehicle), topic.rate_hz, 0.0)
        stamps = epoch_ns(vehicle.start_time_ns, times, offset_s)
        out.append(TopicMessages(stamps, topic.build(sample_signals(vehicle, times), stamps)))
    return out


def log_order(topics: list[TopicMessages]) -> Iterator[tuple[int, int, int]]:
    """(stamp ns, topic index, message index) of every message as Python ints, by time, then topic."""
    return zip(*(a.tolist() for a in interleave([t.stamps_ns for t in topics])), strict=True)


def message_at(columns: Columns, row: int) -> Message:
    """Message ``row`` of the columns as a nested dict of Python values (constants as they are)."""
    return {
        k: message_at(v, row) if isinstance(v, dict) else v[row].item() if isinstance(v, np.ndarray) else v
        for k, v in columns.items()
    }


def write_mcap(run: SimulatedRun, path: Path) -> Path:
    """Write the nav topics as MCAP (ROS 2 profile, CDR, ``ros2msg`` schemas from rosbags Humble),
    as mcap-ros2-support's writer does (same library string, chunks and compression)."""
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    with atomic_path(path) as tmp:
        topics = topic_messages(run)
        payloads = [
            encode_cdr(typestore, t.msgtype, m.columns, len(m.stamps_ns))
            for t, m in zip(TOPICS, topics, strict=True)
        ]
        with tmp.open("wb") as handle:
            writer = McapWriter(handle, chunk_size=MCAP_CHUNK_BYTES, compression=CompressionType.ZSTD)
            writer.start(profile="ros2", library=f"{MCAP_LIBRARY} mcap-ros2-support/{mcap_ros2.__version__}")
            schemas = [
                writer.register_schema(
                    t.msgtype,
                    SchemaEncoding.ROS2,
                    typestore.generate_msgdef(t.msgtype, ros_version=2)[0].encode(),
                )
                for t in TOPICS
            ]
            channels: dict[int, int] = {}
            for stamp, index, row in log_order(topics):
                if index not in channels:  # registered at the topic's first message
                    channels[index] = writer.register_channel(
                        TOPICS[index].name, MessageEncoding.CDR, schemas[index]
                    )
                writer.add_message(
                    channels[index],
                    log_time=stamp,
                    data=payloads[index][row],
                    publish_time=stamp,
                    sequence=row,
                )
            writer.finish()
    return path


def ros1_message(typestore: Typestore, msgtype: str, values: Message) -> object:
    """Nested dict -> rosbags message object of ``msgtype`` (numeric arrays as numpy arrays)."""
    _, fields = typestore.fielddefs[msgtype]
    kwargs: dict[str, object] = {}
    for name, (node, spec) in fields:
        value = values[name]
        if node == Nodetype.NAME:
            kwargs[name] = ros1_message(typestore, spec, value)
        elif node in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            (subnode, (basetype, _)), _size = spec
            if subnode != Nodetype.BASE or basetype == "string":
                raise TypeError(f"{msgtype}.{name}: only numeric arrays are supported")
            kwargs[name] = np.asarray(value, dtype=np.dtype(basetype))
        else:
            kwargs[name] = value
    return typestore.types[msgtype](**kwargs)


def write_ros1_bag(run: SimulatedRun, path: Path) -> Path:
    """Write the nav topics as a ROS 1 bag (v2.0, uncompressed, rosbags Noetic type store)."""
    typestore = get_typestore(Stores.ROS1_NOETIC)
    with atomic_path(path) as tmp:
        topics = topic_messages(run)
        with Bag1Writer(tmp) as writer:
            connections = [writer.add_connection(t.name, t.msgtype, typestore=typestore) for t in TOPICS]
            for stamp, index, row in log_order(topics):
                msgtype = TOPICS[index].msgtype
                message = ros1_message(typestore, msgtype, message_at(topics[index].columns, row))
                writer.write(connections[index], stamp, typestore.serialize_ros1(message, msgtype))
    return path


_NAV_WRITERS = {"mcap": write_mcap, "ros1": write_ros1_bag}


def write_nav(run: SimulatedRun, run_dir: Path) -> Path:
    """Write the IMU / GPS log in ``run.formats.nav`` into ``run_dir``; returns the file path."""
    fmt = run.formats.nav
    if fmt not in _NAV_WRITERS:
        raise WriterError(run_dir, f"unknown nav format {fmt!r} (expected one of {sorted(_NAV_WRITERS)})")
    return _NAV_WRITERS[fmt](run, run_dir / NAV_FILE_NAMES[fmt])
