"""DBC decoding throughput: the vectorised DbcDecoder against a per-frame cantools loop."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import cantools
import numpy as np
import pyarrow as pa

from ingest.can.dbc import DbcDecoder
from ingest.model import CAN_RAW_SCHEMA

BENCH_DBC = """VERSION ""

NS_ :

BS_:

BU_: Ecu

BO_ 256 Engine: 8 Ecu
 SG_ Speed : 0|16@1+ (0.125,0) [0|8000] "rpm" Ecu
 SG_ Torque : 16|12@1- (0.5,-100) [-1000|1000] "Nm" Ecu
 SG_ Coolant : 32|8@1+ (1,-40) [-40|215] "degC" Ecu
 SG_ Throttle : 40|10@1+ (0.1,0) [0|100] "%" Ecu
 SG_ Gear : 52|4@1+ (1,0) [0|15] "" Ecu

BO_ 512 Wheels: 8 Ecu
 SG_ FL : 7|16@0- (0.01,0) [-300|300] "km/h" Ecu
 SG_ FR : 23|16@0- (0.01,0) [-300|300] "km/h" Ecu
 SG_ RL : 39|16@0- (0.01,0) [-300|300] "km/h" Ecu
 SG_ RR : 55|16@0- (0.01,0) [-300|300] "km/h" Ecu

BO_ 768 Diag: 8 Ecu
 SG_ Page M : 0|8@1+ (1,0) [0|3] "" Ecu
 SG_ Volts m0 : 8|16@1+ (0.001,0) [0|65] "V" Ecu
 SG_ Amps m0 : 24|16@1- (0.01,0) [-300|300] "A" Ecu
 SG_ Temp m1 : 8|12@1- (0.1,0) [-200|200] "degC" Ecu
 SG_ Pressure m1 : 20|20@1+ (0.01,0) [0|10000] "kPa" Ecu
 SG_ Odometer m2 : 8|32@1+ (0.1,0) [0|400000000] "km" Ecu

BO_ 2566844926 Imu: 8 Ecu
 SG_ Ax : 0|32@1- (1,0) [0|0] "m/s2" Ecu
 SG_ Ay : 39|32@0- (1,0) [0|0] "m/s2" Ecu

SIG_VALTYPE_ 2566844926 Ax : 1;
SIG_VALTYPE_ 2566844926 Ay : 1;
"""

_IDS = np.array([256, 512, 768, 0x18FEF1FE], dtype=np.uint32)
_EXTENDED = np.array([False, False, False, True])


def synthetic_frames(n: int, seed: int = 0) -> pa.Table:
    """``n`` frames of the four benchmark messages in random order, random 8-byte payloads."""
    rng = np.random.default_rng(seed)
    which = rng.integers(0, len(_IDS), n)
    payloads = rng.integers(0, 256, (n, 8), dtype=np.uint8)
    diag = which == 2
    payloads[diag, 0] = rng.integers(0, 3, int(diag.sum()))
    offsets = np.arange(0, 8 * n + 1, 8, dtype=np.int32)
    data = pa.Array.from_buffers(
        pa.binary(), n, [None, pa.py_buffer(offsets), pa.py_buffer(payloads.tobytes())]
    )
    false = pa.array(np.zeros(n, dtype=bool))
    columns = [
        pa.array(np.arange(n, dtype=np.int64) * 100_000 + 1_700_000_000_000_000_000),
        pa.array(np.zeros(n, dtype=np.int32)),
        pa.array(_IDS[which]),
        pa.array(_EXTENDED[which]),
        false,
        false,
        false,
        pa.array(np.full(n, 8, dtype=np.uint8)),
        data,
    ]
    return pa.Table.from_arrays(columns, schema=CAN_RAW_SCHEMA)


def _cantools_loop(db: cantools.database.can.Database, frames: pa.Table) -> int:
    """Decode frame by frame the way a plain cantools script does; returns the signal values decoded."""
    count = 0
    ids = frames.column("arbitration_id").to_pylist()
    extended = frames.column("is_extended").to_pylist()
    for frame_id, is_extended, data in zip(ids, extended, frames.column("data").to_pylist(), strict=True):
        message = db.get_message_by_frame_id(frame_id, force_extended_id=is_extended)
        decoded = message.decode(
            data, decode_choices=False, scaling=True, allow_truncated=True, allow_excess=True
        )
        count += len(decoded)
    return count


def bench_decode(n: int = 1_000_000, loop_n: int = 50_000) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.dbc"
        path.write_text(BENCH_DBC)
        decoder = DbcDecoder.from_files([path])
        db = cantools.database.load_file(path)
    frames = synthetic_frames(n)
    vectorised = float("inf")
    for _ in range(3):
        started = time.perf_counter()
        chunks = decoder.decode(frames)
        vectorised = min(vectorised, time.perf_counter() - started)
    values = sum(
        chunk.table.num_rows * (chunk.table.num_columns - 1)
        - sum(chunk.table.column(i).null_count for i in range(1, chunk.table.num_columns))
        for chunk in chunks
    )
    subset = frames.slice(0, loop_n)
    started = time.perf_counter()
    _cantools_loop(db, subset)
    loop = (time.perf_counter() - started) * n / loop_n
    print(
        f"DBC decode, {n} frames of 4 messages (one multiplexed, one big-endian signed, one float), "
        f"{values} values: DbcDecoder {vectorised:.2f} s (best of 3) = {n / vectorised:,.0f} frames/s"
    )
    print(
        f"cantools decode loop timed on {loop_n} frames and scaled to {n}: {loop:.1f} s = "
        f"{n / loop:,.0f} frames/s -> DbcDecoder is {loop / vectorised:.0f}x faster"
    )


def main() -> None:
    bench_decode()


if __name__ == "__main__":
    main()
