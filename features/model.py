"""Results passed between the feature functions.

Positions are fractional sample indices into the wheel's signals (sample k at time
``t0 + k / fs``), so sub-sample edge and boundary estimates keep their precision; the table builder
turns them into ``t_*_ns`` at the edge. Missing values are NaN.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Revolutions:
    """Wheel revolutions cut from an encoder (or from the contact signature).

    Attributes:
        start: fractional sample index where each revolution starts, shape (n,).
        end: fractional sample index where it ends, shape (n,); equals the next start when the
            revolutions are contiguous.
        glitch: True where the boundary was repaired (a missing reset bridged, a spurious one
            removed) or the encoder misbehaved inside the revolution, shape (n,).
        method: ``"sawtooth"``, ``"pulses"`` or ``"contact"``.
    """

    start: np.ndarray
    end: np.ndarray
    glitch: np.ndarray
    method: str

    def __len__(self) -> int:
        return len(self.start)


@dataclass(frozen=True)
class ContactEdges:
    """Leading and trailing contact-patch edges per revolution (fractional sample indices).

    ``lead`` / ``trail`` are the fused estimates; ``by_method`` holds each method's own
    (``"circ"``, ``"jerk"``, ``"zero"``) as (lead, trail) arrays.
    """

    lead: np.ndarray
    trail: np.ndarray
    by_method: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
