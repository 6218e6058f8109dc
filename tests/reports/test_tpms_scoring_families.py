"""Scoring across families: a lost balance weight is scored as an imbalance event, and a method is
scored only on the runs its family ran on (a vibration method is not "missed" on a CAN-only run)."""

from __future__ import annotations

import pandas as pd

from reports import tpms

T0 = 1_700_000_000_000_000_000


def _events() -> pd.DataFrame:
    return pd.DataFrame(
        [
            {
                "run": "vib",
                "event": "imbalance",
                "wheel": "FR",
                "t_ns": T0 + 90e9,
                "magnitude": 0.03,
                "t_detectable_ns": pd.NA,
            },
            {
                "run": "vib",
                "event": "deflation",
                "wheel": "RR",
                "t_ns": T0 + 90e9,
                "magnitude": 0.15,
                "t_detectable_ns": T0 + 95e9,
            },
            {
                "run": "can",
                "event": "deflation",
                "wheel": "FL",
                "t_ns": T0 + 90e9,
                "magnitude": 0.2,
                "t_detectable_ns": T0 + 100e9,
            },
        ]
    )


def _alarms() -> pd.DataFrame:
    rows = [
        ("vib", "FR", "imbalance", T0 + 94e9, 2e-4, "tooth_pattern"),
        ("vib", "RR", "deflation", T0 + 100e9, 0.1, "kalman"),
        ("can", "FL", "deflation", T0 + 120e9, 0.2, "wheel_radius"),
    ]
    return pd.DataFrame(rows, columns=["run", "wheel", "event", "detected_ns", "estimate", "method"]).assign(
        surface=""
    )


def test_an_imbalance_is_scored_with_its_delay():
    per_event, per_method = tpms.score_alarms(_alarms(), _events(), {"vib": 0.05, "can": 0.05}, None)
    row = per_event[(per_event.event == "imbalance") & (per_event.method == "tooth_pattern")].iloc[0]
    assert row.delay_s == 4.0 and bool(row.within_goal)
    imbalance = per_method[per_method.event == "imbalance"].iloc[0]
    assert (imbalance.detected, imbalance.missed, imbalance.false_alarms) == (1, 0, 0)


def test_a_method_is_scored_only_where_its_family_ran():
    hours = {"vib": 0.05, "can": 0.05}
    everywhere, _ = tpms.score_alarms(_alarms(), _events(), hours, None)
    assert ((everywhere.run == "can") & (everywhere.method == "kalman")).any()  # counted as missed
    families = pd.DataFrame(
        [
            {"run": "vib", "family": "vibration", "wheel": "RR", "status": "ran"},
            {"run": "vib", "family": "wheel_speed", "wheel": "", "status": "ran"},
            {"run": "can", "family": "wheel_speed", "wheel": "", "status": "ran"},
            {"run": "can", "family": "vibration", "wheel": "", "status": "skipped"},
        ]
    )
    scoped, per_method = tpms.score_alarms(_alarms(), _events(), hours, None, tpms.family_runs(families))
    assert not ((scoped.run == "can") & (scoped.method == "kalman")).any()
    kalman = per_method[(per_method.method == "kalman") & (per_method.event == "deflation")].iloc[0]
    assert (kalman.detected, kalman.missed) == (1, 0)
    radius = per_method[(per_method.method == "wheel_radius") & (per_method.event == "deflation")].iloc[0]
    assert (radius.detected, radius.missed) == (1, 1)  # the vib run's RR deflation, missed by the CAN method
