"""What the reports are made from: plain tables, filled by the pipeline (reports never read files)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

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
