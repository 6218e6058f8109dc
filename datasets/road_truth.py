"""Ground truth of a road run (CONTRACT.md "Ground truth of a generated campaign").

- ``truth/signals.parquet`` on the model grid (100 Hz): ``time_ns``; per wheel ``<W>_pressure_kpa``,
  ``<W>_radius_m`` (effective rolling radius), ``<W>_slip_slope`` (the surface's k under the wheel),
  ``<W>_fz_n``, ``<W>_fx_n``, ``<W>_fy_n``, ``<W>_omega_rad_s``, ``<W>_slip_ratio``; and
  ``speed_m_s``, ``ax_m_s2``, ``ay_m_s2``, ``yaw_rate_rad_s``, ``steer_wheel_angle_deg``.
- ``truth/events.parquet``: ``event`` (``deflation``, ``friction_change``), ``wheel`` (``""`` for a
  vehicle-wide event: diffusion, a surface change under all four wheels), ``t_ns`` (start of the
  change), ``magnitude`` (lost fraction of the pressure, or the new slip slope), ``t_detectable_ns``
  (deflations: the first grid instant at which the loss reaches 15 %, 25 % for diffusion; null
  otherwise and where never reached).
- ``truth/revolutions.parquet``: one row per revolution of each wheel from its integrated angle.

Times are ns on the true clock, which the CAN logger keeps (no DAQ in these runs).
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from datasets import tire as tire_model
from datasets.model import WHEELS
from datasets.params import TireParams
from datasets.road_runs import RoadRunSpec
from datasets.truth import crossing_times_s, revolution_table, signals_table
from datasets.wheel_speed_drive import WheelConditions

REVOLUTION_START_RAD = np.pi
LOSS_TOLERANCE = 1e-9  # a loss within this of the threshold has reached it (float rounding)

EVENT_SCHEMA = pa.schema(
    [
        pa.field("event", pa.string(), metadata={"unit": ""}),
        pa.field("wheel", pa.string(), metadata={"unit": ""}),
        pa.field("t_ns", pa.int64(), metadata={"unit": "ns"}),
        pa.field("magnitude", pa.float64(), metadata={"unit": "1"}),
        pa.field("t_detectable_ns", pa.int64(), metadata={"unit": "ns"}),
    ]
)


def _ns(start_ns: int, t_s: float) -> int:
    return start_ns + round(t_s * 1e9)


def deflation_events(
    spec: RoadRunSpec, t_s: np.ndarray, loss: dict[str, np.ndarray], start_ns: int
) -> list[dict[str, object]]:
    """One row per deflated wheel, or one vehicle-wide row (wheel "") for a loss of all four."""
    rows: list[dict[str, object]] = []
    for deflation in spec.deflations:
        wheels = ("",) if set(deflation.wheels) == set(WHEELS) else deflation.wheels
        for wheel in wheels:
            track = loss[wheel or deflation.wheels[0]]
            reached = np.flatnonzero(track >= deflation.detectable_loss - LOSS_TOLERANCE)
            rows.append(
                {
                    "event": "deflation",
                    "wheel": wheel,
                    "t_ns": _ns(start_ns, deflation.start_s),
                    "magnitude": deflation.fraction,
                    "t_detectable_ns": _ns(start_ns, float(t_s[reached[0]])) if len(reached) else None,
                }
            )
    return rows


def friction_events(
    spec: RoadRunSpec,
    t_s: np.ndarray,
    slip_slope: dict[str, np.ndarray],
    wheel_times: dict[str, np.ndarray],
    start_ns: int,
) -> list[dict[str, object]]:
    """One row per surface change under a wheel (a patch's start and end), one vehicle-wide row
    (wheel "", at the front axle's instant) for a change under all four; magnitude = the new k.

    ``wheel_times``: per wheel, the front-axle time at which the front axle was where the wheel is
    (the time the surface patches are given in).
    """
    boundaries = sorted({b for p in spec.surfaces for b in (p.start_s, p.end_s) if 0.0 < b < t_s[-1]})
    rows: list[dict[str, object]] = []
    for boundary in boundaries:
        changed = [w for w in WHEELS if _changes_at(slip_slope[w], wheel_times[w], boundary)]
        labels = ("",) if set(changed) == set(WHEELS) else tuple(changed)
        for label in labels:
            wheel = label or "FL"
            t_change = (
                boundary
                if wheel[0] == "F"
                else float(crossing_times_s(t_s, wheel_times[wheel], np.array([boundary]))[0])
            )
            after = min(int(np.searchsorted(t_s, t_change)), len(t_s) - 1)
            rows.append(
                {
                    "event": "friction_change",
                    "wheel": label,
                    "t_ns": _ns(start_ns, t_change),
                    "magnitude": float(slip_slope[wheel][after]),
                    "t_detectable_ns": None,
                }
            )
    return rows


def _changes_at(track: np.ndarray, wheel_time: np.ndarray, boundary: float) -> bool:
    before = track[wheel_time < boundary]
    after = track[wheel_time >= boundary]
    return len(before) > 0 and len(after) > 0 and before[-1] != after[0]


def events_table(rows: list[dict[str, object]]) -> pa.Table:
    """The ``truth/events.parquet`` table of the rows (possibly none), sorted by ``t_ns``, then wheel."""
    ordered = sorted(rows, key=lambda r: (r["t_ns"], r["wheel"]))
    return pa.Table.from_pylist(ordered, schema=EVENT_SCHEMA)


def road_signals_table(
    start_ns: int,
    t_s: np.ndarray,
    model: dict[str, np.ndarray],
    wheels: WheelConditions,
    steer_wheel_deg: np.ndarray,
) -> pa.Table:
    """``truth/signals.parquet`` of a road run on the model grid ``t_s`` (s)."""
    columns: dict[str, tuple[np.ndarray, str]] = {}
    for wheel in WHEELS:
        columns[f"{wheel}_pressure_kpa"] = (wheels.pressure_kpa[wheel], "kPa")
        columns[f"{wheel}_radius_m"] = (model[f"radius_{wheel}"], "m")
        columns[f"{wheel}_slip_slope"] = (wheels.slip_slope[wheel], "1")
        columns[f"{wheel}_fz_n"] = (model[f"fz_{wheel}"], "N")
        columns[f"{wheel}_fx_n"] = (model[f"fx_{wheel}"], "N")
        columns[f"{wheel}_fy_n"] = (model[f"fy_{wheel}"], "N")
        columns[f"{wheel}_omega_rad_s"] = (model[f"omega_{wheel}"], "rad/s")
        columns[f"{wheel}_slip_ratio"] = (model[f"slip_ratio_{wheel}"], "1")
    columns["speed_m_s"] = (model["vx"], "m/s")
    columns["ax_m_s2"] = (model["ax"], "m/s^2")
    columns["ay_m_s2"] = (model["ay"], "m/s^2")
    columns["yaw_rate_rad_s"] = (model["yaw_rate"], "rad/s")
    columns["steer_wheel_angle_deg"] = (steer_wheel_deg, "deg")
    return signals_table(start_ns, t_s, columns)


def road_revolutions_table(
    start_ns: int,
    t_s: np.ndarray,
    model: dict[str, np.ndarray],
    wheel_angle: dict[str, np.ndarray],
    pressure_kpa: dict[str, np.ndarray],
    tire: TireParams,
) -> pa.Table:
    """``truth/revolutions.parquet``: every complete revolution of the four wheels, from the wheel's
    angle (0 = a reference point of the tire at the bottom; a revolution starts with it at the top,
    :data:`REVOLUTION_START_RAD`, so its contact patch lies inside), the patch from the contact length."""
    radius = tire.nominal_radius_m
    tables = []
    for wheel in WHEELS:
        fz = model[f"fz_{wheel}"]
        length = tire_model.contact_length_m(fz, pressure_kpa[wheel], tire)
        tables.append(
            revolution_table(
                wheel,
                t_s,
                wheel_angle[wheel],
                REVOLUTION_START_RAD,
                length / radius,
                start_ns,
                {
                    "contact_length_m": length,
                    "fz_n": fz,
                    "fx_n": model[f"fx_{wheel}"],
                    "fy_n": model[f"fy_{wheel}"],
                    "slip_angle_deg": np.degrees(model[f"slip_angle_{wheel}"]),
                    "slip_ratio": model[f"slip_ratio_{wheel}"],
                    "pressure_kpa": pressure_kpa[wheel],
                    "speed_m_s": model["vx"],
                    "omega_rad_s": model[f"omega_{wheel}"],
                    "radius_eff_m": model[f"radius_{wheel}"],
                },
                radius_m=radius,
            )
        )
    return pa.concat_tables(tables)
