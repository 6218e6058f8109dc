"""The one unit table: a unit name -> its SI unit and the linear map to it.

``SI = value * factor + offset``. A role's calibration in campaign.toml takes the raw value to a
unit of this table (``scale``/``offset``), then this table takes it to SI (``ingest.roles``).
Names are matched exactly (``kPa``, not ``kpa``); aliases spell the same unit another common way.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Unit:
    """``name`` as written in the table, its SI unit ``si`` and ``SI = value * factor + offset``."""

    name: str
    si: str
    factor: float = 1.0
    offset: float = 0.0

    def to_si(self, value: float) -> float:
        """``value`` (in this unit) in the SI unit."""
        return value * self.factor + self.offset


# one line per unit: (name, SI unit, factor, offset, aliases)
_TABLE: tuple[tuple[str, str, float, float, tuple[str, ...]], ...] = (
    ("m/s", "m/s", 1.0, 0.0, ()),
    ("km/h", "m/s", 1.0 / 3.6, 0.0, ("kph", "kmh")),
    ("mph", "m/s", 0.44704, 0.0, ()),
    ("m/s^2", "m/s^2", 1.0, 0.0, ("m/s2", "m/s²")),
    ("g", "m/s^2", 9.80665, 0.0, ()),
    ("rad", "rad", 1.0, 0.0, ()),
    ("deg", "rad", math.pi / 180.0, 0.0, ("°", "degree")),
    ("rad/s", "rad/s", 1.0, 0.0, ()),
    ("deg/s", "rad/s", math.pi / 180.0, 0.0, ("°/s",)),
    ("rpm", "rad/s", 2.0 * math.pi / 60.0, 0.0, ("1/min", "rev/min")),
    ("Pa", "Pa", 1.0, 0.0, ()),
    ("hPa", "Pa", 100.0, 0.0, ("mbar",)),
    ("kPa", "Pa", 1e3, 0.0, ()),
    ("MPa", "Pa", 1e6, 0.0, ()),
    ("bar", "Pa", 1e5, 0.0, ()),
    ("psi", "Pa", 6894.757293168361, 0.0, ()),
    ("N*m", "N*m", 1.0, 0.0, ("Nm", "N m", "N.m", "N·m")),
    ("V", "V", 1.0, 0.0, ()),
    ("mV", "V", 1e-3, 0.0, ()),
    ("K", "K", 1.0, 0.0, ()),
    ("degC", "K", 1.0, 273.15, ("°C",)),
    ("1", "1", 1.0, 0.0, ("-", "count", "counts")),
)


def _index() -> dict[str, Unit]:
    units = {}
    for name, si, factor, offset, aliases in _TABLE:
        for spelling in (name, *aliases):
            units[spelling] = Unit(name, si, factor, offset)
    return units


UNITS: dict[str, Unit] = _index()  # every spelling (name or alias) -> its unit

SI_UNITS: tuple[str, ...] = tuple(dict.fromkeys(si for _, si, *_ in _TABLE))


def lookup(name: str) -> Unit | None:
    """The unit spelled ``name`` (a name or an alias of the table), or None."""
    return UNITS.get(name)


def of_si(si: str) -> list[str]:
    """The names of the table's units whose SI unit is ``si`` (``"Pa"`` -> Pa, hPa, kPa ...)."""
    return [name for name, unit_si, *_ in _TABLE if unit_si == si]


def closest(name: str, candidates: list[str]) -> list[str]:
    """The candidates closest to ``name``, case-insensitively (for a "did you mean")."""
    folded = {c.casefold(): c for c in candidates}
    return [folded[c] for c in difflib.get_close_matches(name.casefold(), list(folded), n=3, cutoff=0.5)]
