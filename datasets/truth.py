"""Ground-truth tables of a simulated run (CONTRACT.md "Ground truth of a generated campaign").

Revolutions are the intervals between encoder resets; the contact-patch edges are the instants
the sensor angle crosses -/+ half the contact angle around the patch centre. Both are found by
inverting the (monotonic) sensor angle, not by looking at any signal.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from datasets.model import WHEELS

TWO_PI = 2.0 * np.pi


def _strictly_increasing(values: np.ndarray) -> np.ndarray:
    """Make a non-decreasing array strictly increasing (a stopped wheel holds its angle)."""
    return np.maximum.accumulate(values) + np.arange(len(values)) * 1e-12


def crossing_times_s(t_s: np.ndarray, angle_rad: np.ndarray, levels_rad: np.ndarray) -> np.ndarray:
    """Times at which a non-decreasing angle reaches each level, by linear interpolation."""
    return np.interp(levels_rad, _strictly_increasing(angle_rad), t_s)


def revolution_table(
    wheel: str,
    t_s: np.ndarray,
    theta_rad: np.ndarray,
    reset_angle_rad: float,
    contact_angle_rad: np.ndarray,
    start_time_ns: int,
    values_at_centre: dict[str, np.ndarray],
    radius_m: float = 1.0,
) -> pa.Table:
    """Truth per complete revolution of one wheel.

    Args:
        t_s: sample times, s since ``start_time_ns``.
        theta_rad: unwrapped sensor angle (0 at the bottom, increasing while rolling forward).
        reset_angle_rad: sensor angle at which the encoder resets (start of a revolution).
        contact_angle_rad: contact angle L / R on ``t_s``.
        values_at_centre: column name -> array on ``t_s``, sampled at the patch-centre instant;
            ``contact_length_m`` becomes the length of the patch the sensor traversed,
            R * (half contact angle at entry + half contact angle at exit), and the patch-centre value
            is kept as ``contact_length_centre_m``.
        radius_m: the declared wheel radius that turns contact angles into lengths.
    """
    turns = (theta_rad - reset_angle_rad) / TWO_PI
    first, last = int(np.ceil(turns[0])), int(np.floor(turns[-1]))
    columns: dict[str, list] = {
        "wheel": [],
        "rev": [],
        "t_start_ns": [],
        "t_end_ns": [],
        "t_lead_ns": [],
        "t_trail_ns": [],
    }
    if last - first < 1:
        return _to_table(columns, {name: np.empty(0) for name in values_at_centre})
    ks = np.arange(first, last)
    t_start = crossing_times_s(t_s, turns, ks.astype(float))
    t_end = crossing_times_s(t_s, turns, ks + 1.0)
    patch = np.ceil((reset_angle_rad + TWO_PI * ks) / TWO_PI)  # first patch centre after the reset
    centre_angle = TWO_PI * patch
    t_centre = crossing_times_s(t_s, theta_rad, centre_angle)
    t_lead = crossing_times_s(t_s, theta_rad + 0.5 * contact_angle_rad, centre_angle)
    t_trail = crossing_times_s(t_s, theta_rad - 0.5 * contact_angle_rad, centre_angle)
    inside = (t_lead > t_start) & (t_trail < t_end)
    ks, t_start, t_end, t_centre, t_lead, t_trail = (
        a[inside] for a in (ks, t_start, t_end, t_centre, t_lead, t_trail)
    )

    def ns(t: np.ndarray) -> np.ndarray:
        return start_time_ns + np.round(t * 1e9).astype(np.int64)

    columns = {
        "wheel": [wheel] * len(ks),
        "rev": np.arange(len(ks), dtype=np.int64),
        "t_start_ns": ns(t_start),
        "t_end_ns": ns(t_end),
        "t_lead_ns": ns(t_lead),
        "t_trail_ns": ns(t_trail),
    }
    centre_values = {name: np.interp(t_centre, t_s, arr) for name, arr in values_at_centre.items()}
    # the patch the sensor traversed: from the leading edge where it entered to the trailing edge
    # where it left (the patch length changes while the sensor crosses it on a rough road)
    half_at_lead = 0.5 * np.interp(t_lead, t_s, contact_angle_rad)
    half_at_trail = 0.5 * np.interp(t_trail, t_s, contact_angle_rad)
    centre_values["contact_angle_deg"] = np.degrees(half_at_lead + half_at_trail)
    if "contact_length_m" in centre_values:
        centre_values["contact_length_centre_m"] = centre_values["contact_length_m"]
        centre_values["contact_length_m"] = radius_m * (half_at_lead + half_at_trail)
    return _to_table(columns, centre_values)


REVOLUTION_UNITS = {
    "wheel": "",
    "rev": "1",
    "t_start_ns": "ns",
    "t_end_ns": "ns",
    "t_lead_ns": "ns",
    "t_trail_ns": "ns",
    "contact_length_m": "m",
    "contact_angle_deg": "deg",
    "fz_n": "N",
    "fx_n": "N",
    "fy_n": "N",
    "slip_angle_deg": "deg",
    "slip_ratio": "1",
    "pressure_kpa": "kPa",
    "speed_m_s": "m/s",
    "omega_rad_s": "rad/s",
    "radius_eff_m": "m",
}


def _to_table(columns: dict, values: dict[str, np.ndarray]) -> pa.Table:
    data = dict(columns)
    data.update({k: np.asarray(v, dtype=float) for k, v in values.items()})
    fields = []
    arrays = []
    for name, col in data.items():
        arr = pa.array(col, type=pa.string() if name == "wheel" else None)
        if name in ("rev", "t_start_ns", "t_end_ns", "t_lead_ns", "t_trail_ns"):
            arr = arr.cast(pa.int64())
        fields.append(pa.field(name, arr.type, metadata={"unit": REVOLUTION_UNITS.get(name, "")}))
        arrays.append(arr)
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields))


def signals_table(
    start_time_ns: int, t_s: np.ndarray, columns: dict[str, tuple[np.ndarray, str]]
) -> pa.Table:
    """The ``truth/signals.parquet`` table: ``time_ns`` plus (array, unit) columns."""
    fields = [pa.field("time_ns", pa.int64(), metadata={"unit": "ns"})]
    arrays = [pa.array(start_time_ns + np.round(t_s * 1e9).astype(np.int64))]
    for name, (values, unit) in columns.items():
        fields.append(pa.field(name, pa.float64(), metadata={"unit": unit}))
        arrays.append(pa.array(np.asarray(values, dtype=float)))
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields))


def force_columns(vehicle_out: dict[str, np.ndarray]) -> dict[str, tuple[np.ndarray, str]]:
    """Per-wheel ``<W>_fz_n``, ``<W>_fx_n``, ``<W>_fy_n`` (+ slip angle) from the vehicle model output."""
    cols: dict[str, tuple[np.ndarray, str]] = {}
    for wheel in WHEELS:
        cols[f"{wheel}_fz_n"] = (vehicle_out[f"fz_{wheel}"], "N")
        cols[f"{wheel}_fx_n"] = (vehicle_out[f"fx_{wheel}"], "N")
        cols[f"{wheel}_fy_n"] = (vehicle_out[f"fy_{wheel}"], "N")
        cols[f"{wheel}_slip_angle_deg"] = (np.degrees(vehicle_out[f"slip_angle_{wheel}"]), "deg")
        cols[f"{wheel}_omega_rad_s"] = (vehicle_out[f"omega_{wheel}"], "rad/s")
    return cols
