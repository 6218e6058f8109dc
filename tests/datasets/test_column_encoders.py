"""The column-wise encoders of the writers give the bytes of the reference libraries' per-message encoders."""

from __future__ import annotations

import numpy as np
import pytest
from mcap_ros2._dynamic import serialize_dynamic
from rosbags.typesys import Stores, get_typestore

from datasets.model import VEHICLE_SIGNALS
from datasets.writers.can_bus import MESSAGES, bit_positions, encode_payloads, vehicle_dbc
from datasets.writers.cdr import encode_cdr
from datasets.writers.nav import TOPICS, message_at

FRAMES = 400


def _random_physical(message, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Values over (and a little beyond) each signal's range, some exactly on a half step."""
    values = {}
    for signal in message.signals:
        low, high = signal.minimum, signal.maximum
        span = high - low
        raw = rng.uniform(low - 0.05 * span, high + 0.05 * span, FRAMES)
        raw[:20] = low + (np.arange(20) + 0.5) * signal.scale  # ties: round half to even
        values[signal.name] = raw
    if message.is_multiplexed():
        mux = next(s for s in message.signals if s.is_multiplexer)
        values[mux.name] = np.arange(FRAMES) % 4
    return values


@pytest.mark.parametrize("name", [spec.name for spec in MESSAGES])
def test_vectorised_payloads_are_the_bytes_cantools_encodes(name: str) -> None:
    db = vehicle_dbc()
    message = db.get_message_by_name(name)
    physical = _random_physical(message, np.random.default_rng(len(name)))
    payloads = encode_payloads(message, physical)
    mux = next((s for s in message.signals if s.is_multiplexer), None)
    for k in range(FRAMES):
        values = {}
        for signal in message.signals:
            if (
                mux is not None
                and signal.multiplexer_ids
                and physical[mux.name][k] not in signal.multiplexer_ids
            ):
                continue
            value = float(np.clip(physical[signal.name][k], signal.minimum, signal.maximum))
            integral = signal.scale == 1 and signal.offset == 0
            values[signal.name] = round(value) if integral else value
        assert bytes(payloads[k]) == db.encode_message(name, values, strict=True), (name, k, values)


def test_motorola_bits_run_down_and_on_to_the_next_byte() -> None:
    steer = vehicle_dbc().get_message_by_name("SteeringWheel").get_signal_by_name("SteerAngle")
    # start bit 7 (MSB of byte 0), 16 bits: byte 0 bits 7..0 then byte 1 bits 7..0, LSB at bit 8
    assert bit_positions(steer).tolist() == [*range(8, 16), *range(0, 8)]


def _bus(n: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(4)
    return {key: rng.normal(0.0, 3.0, n) for key in VEHICLE_SIGNALS}


@pytest.mark.parametrize("topic", TOPICS, ids=[t.name for t in TOPICS])
def test_cdr_columns_are_the_bytes_of_the_mcap_ros2_encoder(topic) -> None:
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    n = 50
    stamps = 1_700_000_000_123_456_789 + np.arange(n) * 9_999_937
    columns = topic.build(_bus(n), stamps)
    payloads = encode_cdr(typestore, topic.msgtype, columns, n)
    msgdef = typestore.generate_msgdef(topic.msgtype, ros_version=2)[0]
    encoder = serialize_dynamic(topic.msgtype, msgdef)[topic.msgtype]
    for k in range(n):
        assert payloads[k] == encoder(message_at(columns, k)), (topic.name, k)


def test_cdr_refuses_a_string_that_changes_between_messages() -> None:
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    stamps = np.arange(3)
    columns = TOPICS[1].build(_bus(3), stamps)
    columns["header"]["frame_id"] = np.array(["a", "b", "c"])
    with pytest.raises(ValueError, match="frame_id"):
        encode_cdr(typestore, TOPICS[1].msgtype, columns, 3)
