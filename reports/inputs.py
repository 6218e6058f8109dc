"""What the reports are made from: plain tables, filled by the pipeline (reports never read files)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import pandas as pd


@dataclass
class ReportInputs:
    """``revolutions``: one row per feature revolution (``run``, ``wheel``, the features, and the
    targets ``fz_n``, ``fx_n``, ``fy_n`` (NaN without reference forces), ``ax_m_s2``, ``ay_m_s2``,
    ``vehicle_speed_m_s``, ``steer_rad``, ``yaw_rate_rad_s``, ``pressure_kpa``, ``maneuver``);
    ``modes`` and ``quality`` the feature tables with ``run`` / ``wheel``; ``runs`` the conditions."""

    revolutions: pd.DataFrame
    modes: pd.DataFrame
    quality: pd.DataFrame
    runs: pd.DataFrame
    config: Any  # the campaign configuration (runs, wheels, vehicle)
    reference: str  # where fz/fx/fy come from


class SignalSource(Protocol):
    """Logged signals of the runs, provided by the pipeline (the reports never read files).

    ``vehicle`` returns role -> an object with ``time_ns`` and ``values`` (SI) for the roles that
    exist; ``wheel`` an object with ``time_ns``, ``sample_rate_hz``, ``radial``, ``circ``, ``lat``
    (m/s^2), raising LookupError when the wheel has no signals.
    """

    def vehicle(self, run: str, roles: Sequence[str]) -> Mapping[str, Any]: ...

    def wheel(self, run: str, wheel: str) -> Any: ...
