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
    return {
        "wheel_speed": result.steps.replace_schema_metadata(clock),
        "tpms_alarms": result.alarms.replace_schema_metadata(clock),
    }


def summary(tables: Mapping[str, pa.Table]) -> str:
    """``6012 steps, 2 alarms (deflation FL, friction_change)``."""
    alarms = tables["tpms_alarms"]
    events = [
        f"{event} {wheel}".strip()
        for event, wheel in zip(
            alarms.column("event").to_pylist(), alarms.column("wheel").to_pylist(), strict=True
        )
    ]
    steps = tables["wheel_speed"].num_rows
    listed = f" ({', '.join(events)})" if events else ""
    return f"{steps} steps, {len(events)} alarm{'s' if len(events) != 1 else ''}{listed}"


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
