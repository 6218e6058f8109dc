"""The ABS toothed wheel and its edge timestamps, as a logger with buffered edge timestamping records them.

Each wheel carries a pole wheel of :func:`teeth_of` teeth (48 on the front wheels, 43 on the rear ones).
Edge ``j`` of the wheel sits at the angle 2 pi j / N + e_j (rad, in the wheel's frame), with per-tooth
manufacturing errors e_j drawn once per wheel: normal, std :data:`TOOTH_ERROR_STD_SHARE` of the pitch
2 pi / N, zero mean over the wheel (seed 002 section 4, figs. 3 and 6). The sensor reports an edge when
the wheel's unwrapped angle passes an edge; the logger stamps it on its :data:`TIMEBASE_HZ` timebase
(Vector / CSS loggers: 80 MHz, a 12.5 ns grid) and counts it (a cumulative uint32 counter). The sensor's
own threshold jitter is not modelled: the timebase is the only timing error.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from datasets.truth import crossing_times_s

FRONT_TEETH = 48
REAR_TEETH = 43
TOOTH_ERROR_STD_SHARE = 0.003  # of the tooth pitch 2 pi / N
TIMEBASE_HZ = 80e6  # edge timestamps are whole ticks of this clock
TICK_NS = 1e9 / TIMEBASE_HZ  # 12.5 ns

TEETH_SCHEMA = pa.schema(
    [
        pa.field("wheel", pa.string(), metadata={"unit": ""}),
        pa.field("tooth", pa.int32(), metadata={"unit": "1"}),
        pa.field("error_rad", pa.float64(), metadata={"unit": "rad"}),
    ]
)


def teeth_of(wheel: str) -> int:
    """Number of teeth of the toothed wheel of ``wheel`` (FL, FR: 48; RL, RR: 43)."""
    return FRONT_TEETH if wheel[0] == "F" else REAR_TEETH


def tooth_errors_rad(teeth: int, rng: np.random.Generator) -> np.ndarray:
    """Angular error of each tooth edge, rad, shape (teeth,): normal with std
    :data:`TOOTH_ERROR_STD_SHARE` of the pitch, its mean over the wheel removed."""
    errors = rng.standard_normal(teeth) * TOOTH_ERROR_STD_SHARE * 2.0 * np.pi / teeth
    return errors - errors.mean()


def edge_angles_rad(
    first_rad: float, last_rad: float, errors_rad: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The edges passed while the unwrapped wheel angle goes from ``first_rad`` to ``last_rad`` (rad).

    Returns (edge angle, rad; tooth index 0..N-1), in passing order: edge k (counted from the wheel's
    zero) is tooth k mod N at 2 pi k / N + e_(k mod N).
    """
    teeth = len(errors_rad)
    pitch = 2.0 * np.pi / teeth
    k = np.arange(int(np.floor(first_rad / pitch)) - 1, int(np.ceil(last_rad / pitch)) + 2)
    tooth = np.mod(k, teeth)
    angles = k * pitch + errors_rad[tooth]
    inside = (angles > first_rad) & (angles < last_rad)
    return angles[inside], tooth[inside]


def edge_times_ticks(
    t_s: np.ndarray, angle_rad: np.ndarray, errors_rad: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Logger ticks (int64, of :data:`TIMEBASE_HZ` since ``t_s`` = 0) at which the angle passes each edge,
    and the tooth of each edge.

    ``angle_rad`` is the unwrapped wheel angle (non-decreasing, rad) on the grid ``t_s`` (s); the edge
    instants come from inverting it (linear interpolation between grid points), rounded to the tick.
    """
    angles, tooth = edge_angles_rad(float(angle_rad[0]), float(angle_rad[-1]), errors_rad)
    times = crossing_times_s(t_s, angle_rad, angles)
    return np.round(times * TIMEBASE_HZ).astype(np.int64), tooth


def teeth_table(errors_by_wheel: dict[str, np.ndarray]) -> pa.Table:
    """``truth/teeth.parquet``: one row per wheel and tooth, ``error_rad`` the edge's angular error."""
    rows = {"wheel": [], "tooth": [], "error_rad": []}
    for wheel, errors in errors_by_wheel.items():
        rows["wheel"] += [wheel] * len(errors)
        rows["tooth"] += list(range(len(errors)))
        rows["error_rad"] += [float(e) for e in errors]
    return pa.Table.from_pydict(rows, schema=TEETH_SCHEMA)
