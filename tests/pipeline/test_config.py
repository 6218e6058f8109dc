"""Strict campaign.toml: every mistake found at parse time (exit 2, before OUT exists) with its
file, line, key and closest known name; the role catalogue and the unit table; SI role columns."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from datasets.maneuvers import MANEUVERS as GENERATED_MANEUVERS
from features.tables import FeatureParams
from ingest import roles, units
from pipeline import config as cfg
from pipeline.cli import main
from pipeline.config import ConfigError, check_run_folders, load_config, parse_config
from pipeline.features_stage import _clip_levels, feature_params

SEED = 7


@pytest.fixture(scope="module")
def logdir(smoke_campaign) -> Path:
    """A generated smoke campaign (4 runs, every format)."""
    return smoke_campaign(SEED)


@pytest.fixture(scope="module")
def ingested(logdir: Path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("config_out") / "out"
    assert main(["ingest", str(logdir), "--out", str(out)]) == 0
    return out


def _section(text: str, header: str) -> tuple[int, int]:
    """Start and end offsets of the table ``header`` (``[channels."FR.acc_circ"]``) in ``text``."""
    start = text.index(header)
    following = re.compile(r"^\[", re.MULTILINE).search(text, start + len(header))
    return start, following.start() if following else len(text)


def _in_section(text: str, header: str, old: str, new: str) -> str:
    start, end = _section(text, header)
    body = text[start:end]
    assert old in body, (header, old)
    return text[:start] + body.replace(old, new, 1) + text[end:]


# each typo of issue 10: (name, edit of the generated campaign.toml, key and suggestion in the error,
# text of the line the error must point at)
TYPOS = {
    "unknown role": (
        lambda t: t.replace('[channels."FR.acc_radial"]', '[channels."FR.acc_rad"]'),
        ["channels.'FR.acc_rad'", "did you mean 'FR.acc_radial'"],
        '[channels."FR.acc_rad"]',
    ),
    "unknown option": (
        lambda t: _in_section(t, '[channels."FR.acc_circ"]', "scale = ", "scal = "),
        ["channels.'FR.acc_circ'.scal", "did you mean 'scale'"],
        "scal = ",
    ),
    "unknown section": (
        lambda t: t.replace("[wheels.FR]", "[wheel.FR]"),
        ["wheel: unknown section 'wheel'", "did you mean 'wheels'", "wheels.FR.radius_m: missing"],
        "[wheel.FR]",
    ),
    "unknown maneuver": (
        lambda t: t.replace('maneuver = "straight"', 'maneuver = "straigth"'),
        ["runs[1].maneuver", "'straigth'", "did you mean 'straight'"],
        'maneuver = "straigth"',
    ),
    "missing radius": (
        lambda t: _in_section(t, "[wheels.FR]", "radius_m = 0.316\n", ""),
        ["wheels.FR.radius_m: missing"],
        "[wheels.FR]",
    ),
    "unit of another dimension": (
        lambda t: _in_section(t, '[channels."vehicle.speed"]', 'unit = "m/s"', 'unit = "bar"'),
        ["channels.'vehicle.speed'.unit", "'bar' is not a unit of m/s", "km/h", "mph"],
        'unit = "bar"',
    ),
    "unknown unit": (
        lambda t: _in_section(t, '[channels."FR.wheel_speed"]', 'unit = "km/h"', 'unit = "km/hr"'),
        ["channels.'FR.wheel_speed'.unit", "unknown unit 'km/hr'", "did you mean 'km/h'"],
        'unit = "km/hr"',
    ),
    "unknown vehicle key": (
        lambda t: t.replace("wheelbase_m = ", "wheel_base_m = "),
        ["vehicle.wheel_base_m", "did you mean 'wheelbase_m'"],
        "wheel_base_m = ",
    ),
    "unknown encoder option": (
        lambda t: t.replace('index_channel = "FR_EncIndex"', 'index_chanel = "FR_EncIndex"'),
        ["channels.'FR.encoder_count'.index_chanel", "did you mean 'index_channel'"],
        "index_chanel = ",
    ),
}


def _line_of(text: str, fragment: str) -> int:
    return text[: text.index(fragment)].count("\n") + 1


def _logdir_with(tmp_path: Path, logdir: Path, text: str) -> Path:
    """A log folder with the runs of ``logdir`` (linked) and ``text`` as its campaign.toml."""
    folder = tmp_path / "logs"
    folder.mkdir()
    for run in sorted(p for p in logdir.iterdir() if p.is_dir()):
        (folder / run.name).symlink_to(run, target_is_directory=True)
    (folder / "campaign.toml").write_text(text)
    return folder


def test_generated_campaign_passes_the_strict_check(logdir: Path):
    config = load_config(logdir / "campaign.toml")
    check_run_folders(config, [p.name for p in logdir.iterdir() if p.is_dir()])
    by_role = {s.role: s for s in config.channels}
    assert set(by_role) <= set(roles.known_roles())
    assert by_role["FR.wheel_speed"].si_unit == "rad/s" and by_role["FR.wheel_speed"].unit == "km/h"
    assert by_role["FR.encoder_index"].channel == "FR_EncIndex"  # from encoder_count's index_channel
    assert {r.maneuver for r in config.runs.values()} <= set(cfg.MANEUVERS)


def test_generator_maneuvers_are_documented():
    assert set(GENERATED_MANEUVERS) <= set(cfg.MANEUVERS)


@pytest.mark.parametrize("case", sorted(TYPOS))
def test_typo_is_found_at_parse_time_with_file_line_key_and_suggestion(case, logdir: Path, tmp_path: Path):
    edit, expected, line_text = TYPOS[case]
    text = edit((logdir / "campaign.toml").read_text())
    path = tmp_path / "campaign.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    for fragment in expected:
        assert fragment in message, (fragment, message)
    assert f"{path}:{_line_of(text, line_text)}: " in message, message
    assert info.value.exit_code == 2


@pytest.mark.parametrize("case", sorted(TYPOS))
def test_typo_exits_2_from_ingest_before_out_exists(case, logdir: Path, tmp_path: Path, capsys):
    edit, expected, _ = TYPOS[case]
    folder = _logdir_with(tmp_path, logdir, edit((logdir / "campaign.toml").read_text()))
    out = tmp_path / "out"
    assert main(["ingest", str(folder), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    for fragment in expected:
        assert fragment in err, (fragment, err)
    assert not out.exists()


def test_run_without_folder_exits_2_from_ingest_before_out_exists(logdir: Path, tmp_path: Path, capsys):
    text = (logdir / "campaign.toml").read_text().replace('id = "braking_30mph"', 'id = "braking_30mhp"')
    folder = _logdir_with(tmp_path, logdir, text)
    out = tmp_path / "out"
    assert main(["ingest", str(folder), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "runs[3].id" in err and "did you mean 'braking_30mph'" in err, err
    assert not out.exists()


def test_check_run_folders_names_each_missing_run_with_its_line(tmp_path: Path):
    path = tmp_path / "campaign.toml"
    path.write_text('[[runs]]\nid = "a"\n\n[[runs]]\nid = "sine_30mph"\n\n[[runs]]\nid = "zzz"\n')
    config = load_config(path)
    check_run_folders(config, ["a", "sine_30mph", "zzz"])
    with pytest.raises(ConfigError) as info:
        check_run_folders(config, ["a", "sine_30_mph"])
    assert len(info.value.problems) == 2
    first, second = info.value.problems
    assert first.startswith(f"{path}:5: runs[1].id") and "did you mean 'sine_30_mph'" in first
    assert second.startswith(f"{path}:8: runs[2].id") and "did you mean" not in second


def test_every_mistake_of_a_file_is_reported_at_once(logdir: Path, tmp_path: Path):
    text = (logdir / "campaign.toml").read_text()
    for case in ("unknown role", "unknown option", "unknown maneuver", "unknown unit", "unknown vehicle key"):
        text = TYPOS[case][0](text)
    path = tmp_path / "campaign.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    problems = info.value.problems
    assert len(problems) == 5, problems
    assert all(p.startswith(f"{path}:") for p in problems)
    assert str(info.value).startswith(f"5 configuration errors in {path}:")
    assert str(info.value).count("\n") == 5  # one line per mistake


MINIMAL = {
    "wheels": {"FR": {"radius_m": 0.3}},
    "channels": {"FR.acc_radial": {"channel": "FR_Acc_Z", "scale": 100.0, "unit": "g"}},
}


PARSE_CASES = [
    (
        {"channels": {"FR.wheel_speed": {"channel": "WS", "unit": "km/h"}}, "wheels": {}},
        ["wheels.FR.radius_m"],
    ),
    ({"channels": {"RL.acc_radial": "RL_Acc_Z"}}, ["wheels.RL.radius_m: missing", "RL.acc_radial"]),
    ({"channels": {"vehicle.speed": {"channel": "v", "mode": "pulses"}}}, ["'vehicle.speed'.mode"]),
    ({"channels": {"FR.encoder": {"channel": "e", "mode": "pulses", "ppr": 0}}}, ["'FR.encoder'.ppr"]),
    ({"channels": {"FR.encoder": {"channel": "e", "index_channel": "i"}}}, ["'FR.encoder'.index_channel"]),
    ({"channels": {"FR.encoder_count": {"channel": "c", "mode": "sawtooth"}}}, ["'FR.encoder_count'.mode"]),
    ({"features": {"min_sped_m_s": 2.0}}, ["features.min_sped_m_s", "did you mean 'min_speed_m_s'"]),
    ({"features": {"min_speed_m_s": "fast"}}, ["features.min_speed_m_s: expected a finite number"]),
    ({"recordings": {"decimate_hz": 100}}, ["recordings.decimate_hz", "did you mean 'decimate_to_hz'"]),
    ({"recordings": {"decimate_to_hz": -1}}, ["recordings.decimate_to_hz: expected a positive number"]),
    ({"ingest": {"csv": {"sample_rate": 1000}}}, ["ingest.csv.sample_rate", "did you mean 'sample_rate_hz'"]),
    ({"ingest": {"cvs": {"sample_rate_hz": 1000}}}, ["ingest.cvs", "did you mean 'csv'"]),
    ({"daq": {"full_scale": 5.0}}, ["daq.full_scale", "did you mean 'full_scale_v'"]),
    ({"can": {"dbcs": ["a.dbc"]}}, ["can.dbcs", "did you mean 'dbc'"]),
    ({"runs": [{"id": "a", "speed": 3.0}]}, ["runs[0].speed", "did you mean 'speed_m_s'"]),
    ({"runs": [{"id": "a", "formats": "tdms"}]}, ["runs[0].formats: expected a list of strings"]),
    ({"wheels": {"FR": {"radius_m": 0.3, "tyre": "x"}}}, ["wheels.FR.tyre", "did you mean 'tire'"]),
    ({"campaign": {"nmae": "x"}}, ["campaign.nmae", "did you mean 'name'"]),
    (
        {"runs": [{"id": "a", "roles": ["FR.acc_radiall"]}]},
        ["runs[0].roles", "matches no role of [channels]"],
    ),
    ({"runs": [{"id": "a", "roles": "FR.*"}]}, ["runs[0].roles: expected a non-empty list"]),
    ({"channels": {"FL.tooth_count": "FL_Teeth"}}, ["'FL.tooth_count'.teeth: a toothed-wheel counter needs"]),
    (
        {"channels": {"FL.tooth_count": {"channel": "t", "teeth": 0}}},
        ["'FL.tooth_count'.teeth: teeth of the toothed wheel: expected a positive integer, got 0"],
    ),
    ({"vehicle": {"driven_axle": "fornt"}}, ["vehicle.driven_axle", "did you mean 'front'"]),
    ({"wheel_speed": {"calibration": 60}}, ["wheel_speed.calibration", "did you mean 'calibration_s'"]),
    ({"wheel_speed": {"warn_loss": 1.5}}, ["wheel_speed.warn_loss: expected a number between 0 and 1"]),
    ({"wheel_speed": {"clear_loss": 0.2}}, ["wheel_speed.clear_loss: clear_loss must be below warn_loss"]),
]


@pytest.mark.parametrize(("change", "fragments"), PARSE_CASES)
def test_parse_time_checks(change, fragments):
    with pytest.raises(ConfigError) as info:
        parse_config({**MINIMAL, **change})
    for fragment in fragments:
        assert fragment in str(info.value), (fragment, str(info.value))


def test_a_run_has_the_roles_its_patterns_select():
    channels = {
        "FR.acc_radial": "FR_Acc_Z",
        "FL.wheel_speed": {"channel": "WS_FL", "unit": "km/h"},
        "FR.wheel_speed": {"channel": "WS_FR", "unit": "km/h"},
        "vehicle.speed": "v",
    }
    runs = [{"id": "tire_run"}, {"id": "can_run", "roles": ["*.wheel_speed", "vehicle.speed"]}]
    wheels = {"FL": {"radius_m": 0.3}, "FR": {"radius_m": 0.3}}
    config = parse_config({"wheels": wheels, "channels": channels, "runs": runs})
    assert {s.role for s in config.channels_for("tire_run")} == set(channels)
    assert {s.role for s in config.channels_for("can_run")} == {
        "FL.wheel_speed",
        "FR.wheel_speed",
        "vehicle.speed",
    }
    assert {s.role for s in config.channels_for("unlisted")} == set(channels)


def test_every_parameter_of_the_families_has_a_rule():
    from features.vibration.params import VibrationParams
    from features.wheel_speed.params import WheelSpeedParams

    assert set(cfg.FEATURE_RULES) == {f.name for f in dataclasses.fields(FeatureParams)}
    assert set(cfg.WHEEL_SPEED_RULES) == {f.name for f in dataclasses.fields(WheelSpeedParams)}
    assert set(cfg.VIBRATION_RULES) == {f.name for f in dataclasses.fields(VibrationParams)}


def test_wheel_speed_section_and_driven_axle_are_read():
    config = parse_config({**MINIMAL, "vehicle": {"driven_axle": "rear"}, "wheel_speed": {"warn_loss": 0.12}})
    assert config.vehicle["driven_axle"] == "rear" and config.wheel_speed["warn_loss"] == 0.12


def test_index_channel_becomes_the_encoder_index_role():
    channels = {
        "FR.encoder_count": {"channel": "c", "ppr": 4},
        "FR.encoder_index": "x",
        "RL.encoder_count": {"channel": "d", "ppr": 4, "index_channel": "y"},
    }
    config = parse_config({**MINIMAL, "channels": channels})
    index = {s.role: s for s in config.channels}
    assert index["FR.encoder_index"].channel == "x" and index["RL.encoder_index"].channel == "y"
    assert index["RL.encoder_count"].options["mode"] == "pulses"  # the default mode is filled in


def test_conflicting_index_channel_is_an_error():
    channels = {"FR.encoder_count": {"channel": "c", "ppr": 4, "index_channel": "i"}, "FR.encoder_index": "j"}
    with pytest.raises(
        ConfigError, match=r"channels.'FR.encoder_count'.index_channel: 'i' differs from the channel 'j'"
    ):
        parse_config({**MINIMAL, "channels": channels})


def test_features_are_checked_at_parse_time_and_still_read():
    config = parse_config({**MINIMAL, "features": {"min_speed_m_s": 3, "steady_window_s": 2.5}})
    params = feature_params(config)
    assert params.min_speed_m_s == 3.0 and params.steady_window_s == 2.5
    assert params.clip_fraction == FeatureParams().clip_fraction


def test_clip_levels_use_the_volt_to_si_factor():
    config = parse_config({**MINIMAL, "daq": {"full_scale_v": 5.0}})
    # 5 V at 100 g/V (10 mV/g) is 500 g
    assert _clip_levels(config, "FR")["radial"] == pytest.approx(500 * 9.80665)
    assert _clip_levels(config, "FR")["circ"] is None


# one known value per unit of the table: (unit, value in it, the same value in SI)
CONVERSIONS = [
    ("m/s", 3.0, 3.0),
    ("km/h", 100.0, 27.777777777777778),
    ("kph", 36.0, 10.0),
    ("kmh", 72.0, 20.0),
    ("mph", 60.0, 26.8224),
    ("m/s^2", 2.0, 2.0),
    ("m/s2", 2.0, 2.0),
    ("m/s²", 2.0, 2.0),
    ("g", 1.0, 9.80665),
    ("rad", 1.5, 1.5),
    ("deg", 90.0, math.pi / 2),
    ("°", 180.0, math.pi),
    ("degree", 45.0, math.pi / 4),
    ("rad/s", 4.0, 4.0),
    ("deg/s", 180.0, math.pi),
    ("°/s", 90.0, math.pi / 2),
    ("rpm", 60.0, 2 * math.pi),
    ("1/min", 30.0, math.pi),
    ("rev/min", 120.0, 4 * math.pi),
    ("Pa", 101325.0, 101325.0),
    ("hPa", 1013.25, 101325.0),
    ("mbar", 1013.25, 101325.0),
    ("kPa", 206.8, 206800.0),
    ("MPa", 0.2, 200000.0),
    ("bar", 1.0, 1e5),
    ("psi", 30.0, 206842.71879505),
    ("N*m", 150.0, 150.0),
    ("Nm", 150.0, 150.0),
    ("N m", 150.0, 150.0),
    ("N.m", 150.0, 150.0),
    ("N·m", 150.0, 150.0),
    ("V", 2.5, 2.5),
    ("mV", 10.0, 0.01),
    ("K", 300.0, 300.0),
    ("degC", 20.0, 293.15),
    ("°C", -273.15, 0.0),
    ("1", 7.0, 7.0),
    ("-", 7.0, 7.0),
    ("count", 512.0, 512.0),
    ("counts", 512.0, 512.0),
]


@pytest.mark.parametrize(("unit", "value", "si"), CONVERSIONS)
def test_unit_table_converts_a_known_value(unit, value, si):
    assert units.lookup(unit).to_si(value) == pytest.approx(si, rel=1e-9, abs=1e-12)


def test_every_spelling_of_the_unit_table_is_checked():
    assert {c[0] for c in CONVERSIONS} == set(units.UNITS)


def test_role_conversion_follows_the_documented_formula():
    # SI = ((raw * scale + offset) * factor + unit_offset), a linear wheel speed divided by the radius
    conv = roles.conversion("FR.wheel_speed", 2.0, 1.0, "km/h", radius_m=0.3)
    assert conv.si_unit == "rad/s" and conv.radius_m == 0.3
    assert 10.0 * conv.scale + conv.offset == pytest.approx((10.0 * 2.0 + 1.0) / 3.6 / 0.3)
    rpm = roles.conversion("FR.wheel_speed", 1.0, 0.0, "rpm")
    assert rpm.scale == pytest.approx(2 * math.pi / 60) and rpm.radius_m is None
    steer = roles.conversion("vehicle.steer_angle", 90.0, 0.0, "deg")  # 90 deg per V
    assert steer.si_unit == "rad" and steer.scale == pytest.approx(math.pi / 2)
    assert roles.conversion("FR.encoder", 1.0, 0.0, mode="pulses").si_unit == "1"


def test_every_catalogue_role_has_an_si_unit_of_the_table():
    for kind in roles.CATALOGUE:
        for mode in [m for m, _ in kind.modes] or [None]:
            assert units.lookup(kind.si_unit(mode)).si == kind.si_unit(mode), kind
    assert len(roles.known_roles()) == len(set(roles.known_roles()))


def test_km_h_wheel_speed_is_written_in_rad_s(logdir: Path, ingested: Path):
    run = "straight_30mph_30psi"
    config = load_config(logdir / "campaign.toml")
    spec = next(s for s in config.channels if s.role == "FR.wheel_speed")
    folder = ingested / "ingested" / f"run={run}"
    raw = pq.read_table(folder / "stream=WheelSpeeds").column("WS_FR").to_numpy()  # km/h, as decoded
    table = pq.read_table(folder / "stream=roles.WheelSpeeds")
    np.testing.assert_allclose(table.column("FR.wheel_speed").to_numpy(), raw * spec.scale / 3.6 / 0.316)
    meta = table.schema.field("FR.wheel_speed").metadata
    assert meta[b"unit"] == b"rad/s" and meta[b"source_unit"] == b"km/h" and meta[b"radius_m"] == b"0.316"
    truth = pq.read_table(logdir / run / "truth" / "signals.parquet").column("FR_omega_rad_s").to_numpy()
    assert np.median(table.column("FR.wheel_speed").to_numpy()) == pytest.approx(np.median(truth), rel=0.005)


def test_every_role_column_carries_its_si_unit(ingested: Path):
    checked = 0
    for path in sorted((ingested / "ingested").glob("run=*/stream=roles.*/*.parquet")):
        schema = pq.read_schema(path)
        for field in schema:
            if field.name == "time_ns":
                continue
            meta = {k.decode(): v.decode() for k, v in field.metadata.items()}
            mode = json.loads(meta["options"]).get("mode")
            assert meta["unit"] == roles.role_kind(field.name).si_unit(mode) != "", (path, field.name)
            assert meta["source_unit"] and "si_scale" in meta and "scale" in meta, (path, field.name)
            checked += 1
    assert checked >= 4 * 15
