"""The wheel-speed family: indirect TPMS, radius differences and road friction from the four wheel
speeds a CAN bus carries (seeds 000 §2.1, 002 §2 and §5).

Needs ``<W>.wheel_speed`` of all four wheels; uses the vehicle signals where logged (yaw rate, ax,
ay, engine torque and speed, brake pressure, GPS speed). Tables: ``wheel_speed`` (one row per step
of the estimators' grid: residuals, filter states with their variances, the surface) and
``tpms_alarms`` (one row per alarm: ``wheel``, ``event``, ``detected_ns``, ``estimate``, ``method``,
``surface``), which the report gathers into ``reports/tpms.parquet``.
"""

from __future__ import annotations

from collections.abc import Mapping

import pyarrow as pa

from features.family import Family, FamilyContext, RoleData, RolesMissing
from features.wheel_speed import estimate
from features.wheel_speed.params import Vehicle, WheelSpeedParams
from features.wheel_speed.signals import VEHICLE_ROLES

WHEELS = ("FL", "FR", "RL", "RR")
CALIBRATED_KEY = b"calibrated_ns"  # wheel_speed table metadata: end of the calibration, ns ("": none)


def compute(data: RoleData, wheel: str, context: FamilyContext) -> dict[str, pa.Table]:
    """The family's two tables for one run."""
    names = [f"{w}.wheel_speed" for w in WHEELS]
    series = data.load([*names, *VEHICLE_ROLES])
    short = [n for n in names if n not in series or len(series[n].values) < 2]
    if short:
        raise RolesMissing(f"{data.run_id}: no samples in {', '.join(short)}")
    vehicle = Vehicle.from_config(context.vehicle, context.radius_m)
    params = WheelSpeedParams.from_config(context.family_params.get("wheel_speed", {}))
    relative = series[names[0]].relative_time
    result = estimate.estimate(series, vehicle, params)
    clock = {b"time_reference": b"relative" if relative else b"unix"}
    calibration = {
        CALIBRATED_KEY: b"" if result.calibrated_ns is None else str(result.calibrated_ns).encode()
    }
    return {
        "wheel_speed": result.steps.replace_schema_metadata({**clock, **calibration}),
        "tpms_alarms": result.alarms.replace_schema_metadata(clock),
    }


def summary(tables: Mapping[str, pa.Table]) -> str:
    """``2999 steps, 3 alarms (2 deflation FL; 1 friction_change)``: the alarms counted per event,
    with the wheels a deflation named."""
    alarms = tables["tpms_alarms"]
    events = alarms.column("event").to_pylist()
    wheels = alarms.column("wheel").to_pylist()
    parts = []
    for event in dict.fromkeys(events):
        named = sorted({w for e, w in zip(events, wheels, strict=True) if e == event and w})
        text = f"{events.count(event)} {event}"
        parts.append(text + (f" {', '.join(named)}" if event == "deflation" and named else ""))
    table = tables["wheel_speed"]
    listed = f" ({'; '.join(parts)})" if parts else ""
    text = f"{table.num_rows} steps, {len(events)} alarm{'s' if len(events) != 1 else ''}{listed}"
    if not (table.schema.metadata or {}).get(CALIBRATED_KEY):
        text += "; no pressure decision: less driving than the calibration needs"
    return text


FAMILY = Family(
    name="wheel_speed",
    scope="run",
    needs=tuple((f"{w}.wheel_speed",) for w in WHEELS),
    uses=VEHICLE_ROLES,
    tables=("wheel_speed", "tpms_alarms"),
    compute=compute,
    summary=summary,
    description="CAN wheel speeds: indirect TPMS, radius differences, road friction (seeds 000, 002)",
)

__all__ = ["FAMILY", "Vehicle", "WheelSpeedParams", "compute"]
