"""campaign.toml parsing and the clock-offset estimator."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ingest import clock
from pipeline.config import ConfigError, load_config, parse_config

MINIMAL = {
    "wheels": {"FR": {"radius_m": 0.316}},
    "channels": {
        "FR.acc_radial": {"channel": "DAQ/FR_Acc_Z", "scale": -981.0},
        "FR.encoder": {"channel": "FR_Enc", "mode": "sawtooth", "full_scale": 5.0},
        "vehicle.speed": "VBox_Speed",
    },
    "runs": [
        {"id": "a", "maneuver": "straight", "pressure_kpa": {"FR": 206.8, "RL": 155.1}, "speed_m_s": 13.4},
        {"id": "b", "pressure_kpa": 200.0},
    ],
}


def test_parse_minimal_config():
    config = parse_config(MINIMAL)
    assert config.wheels["FR"].radius_m == 0.316
    roles = {r.role: r for r in config.channels}
    assert roles["FR.acc_radial"].scale == -981.0 and roles["FR.acc_radial"].channel == "DAQ/FR_Acc_Z"
    assert roles["FR.encoder"].options["mode"] == "sawtooth"
    assert roles["vehicle.speed"].channel == "VBox_Speed" and roles["vehicle.speed"].scale == 1.0
    assert config.run("a").pressure_kpa["RL"] == 155.1
    assert config.run("b").pressure_kpa["FL"] == 200.0
    assert config.run("unknown").maneuver == ""


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"wheels": {"XX": {"radius_m": 0.3}}}, "wheels.XX"),
        ({"wheels": {"FR": {"radius_m": "big"}}}, "wheels.FR.radius_m"),
        ({"wheels": {"FR": {"radius_m": 3.0}}}, "wheels.FR.radius_m"),
        ({"channels": {"FR.acc_radial": {"scale": 1.0}}}, "channels.'FR.acc_radial'.channel"),
        ({"channels": {"FRONT.acc": "x"}}, "channels.'FRONT.acc'"),
        ({"channels": {"FR.encoder": {"channel": "e", "mode": "pulses"}}}, "channels.'FR.encoder'.ppr"),
        ({"channels": {"FR.encoder": {"channel": "e", "mode": "steps"}}}, "channels.'FR.encoder'.mode"),
        ({"runs": [{"maneuver": "x"}]}, "runs[0].id"),
        ({"runs": [{"id": "a"}, {"id": "a"}]}, "runs[1].id"),
        ({"runs": [{"id": "a", "pressure_kpa": {"ZZ": 1.0}}]}, "runs[0].pressure_kpa"),
    ],
)
def test_config_errors_name_the_key(change, key):
    document = {**MINIMAL, **change}
    with pytest.raises(ConfigError) as info:
        parse_config(document)
    assert key in str(info.value)
    assert info.value.exit_code == 2


def test_load_config_reports_bad_toml_and_missing_file(tmp_path: Path):
    bad = tmp_path / "campaign.toml"
    bad.write_text("[vehicle\nname = 1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "missing.toml")
    assert load_config(tmp_path / "missing.toml", required=False).channels == ()


def test_sawtooth_angle_unwraps_and_pulses_wrap():
    turns = np.linspace(0, 5.5, 5501)
    volts = 5.0 * (turns % 1.0)
    angle = clock.sawtooth_angle_rad(volts, 5.0)
    np.testing.assert_allclose(angle, 2 * np.pi * turns, atol=1e-9)
    counts = (np.arange(0, 3000, 7) + (1 << 32) - 1000) % (1 << 32)
    np.testing.assert_allclose(np.diff(clock.pulse_angle_rad(counts, 512)), 2 * np.pi * 7 / 512)


@pytest.mark.parametrize("offset_s", [-0.0371, 0.0, 0.0123, 0.2504])
def test_offset_is_recovered_to_a_fraction_of_a_millisecond(offset_s):
    rng = np.random.default_rng(4)
    t_ref = np.arange(0, 20, 1 / 1000.0)
    # a wheel speed: slow driver changes plus a 12 Hz wheel-hop fluctuation of the rolling radius
    slow = np.cumsum(rng.standard_normal(t_ref.size)) * 1e-3
    fast = np.convolve(rng.standard_normal(t_ref.size), np.hanning(40), mode="same") * 0.01
    omega = 40 + slow + fast
    t_dev_true = np.arange(0.003, 20, 1 / 100.0)  # a 100 Hz device
    sample = np.interp(t_dev_true, t_ref, omega) * 0.3075 * 3.6
    quantised = np.round(sample / 0.01) * 0.01
    estimate = clock.estimate_offset(t_ref, omega, t_dev_true + offset_s, quantised)
    assert estimate is not None and estimate.reliable
    assert estimate.offset_s == pytest.approx(offset_s, abs=2e-4)


def test_unrelated_signals_are_not_reliable():
    rng = np.random.default_rng(5)
    t = np.arange(0, 10, 1e-3)
    estimate = clock.estimate_offset(t, rng.standard_normal(t.size), t, rng.standard_normal(t.size))
    assert estimate is not None and not estimate.reliable
