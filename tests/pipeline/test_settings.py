"""Every setting of campaign.toml is validated up front (type, range, finite): a nonsense value is one
``FILE:LINE: key: what`` line of a ConfigError (exit 2), and OUT is not created."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from features.tables import FeatureParams
from pipeline.cli import main
from pipeline.config import FEATURE_RULES, RUN_NUMBER_KEYS, RUN_RULES, ConfigError, load_config

BASE = '[wheels.FR]\nradius_m = 0.3\n\n[channels]\n"FR.acc_radial" = "FR_Acc_Z"\n\n'
RUN = '[[runs]]\nid = "r"\n'

# (the TOML added to BASE, its last line being the bad value; the key named in the error)
BAD = [
    ("[ingest.csv]\nsample_rate_hz = -1000", "ingest.csv.sample_rate_hz"),
    ("[ingest.csv]\nsample_rate_hz = nan", "ingest.csv.sample_rate_hz"),
    ("[ingest.csv]\nsample_rate_hz = inf", "ingest.csv.sample_rate_hz"),
    ("[ingest.csv]\nsample_rate_hz = 0", "ingest.csv.sample_rate_hz"),
    ('[ingest.csv]\nsample_rate_hz = "abc"', "ingest.csv.sample_rate_hz"),
    ("[ingest.tdms]\nsample_rate_hz = -inf", "ingest.tdms.sample_rate_hz"),
    (RUN + "daq_rate_hz = -1000", "runs[0].daq_rate_hz"),
    (RUN + "duration_s = 0", "runs[0].duration_s"),
    (RUN + "speed_m_s = -1.0", "runs[0].speed_m_s"),
    (RUN + "speed_m_s = nan", "runs[0].speed_m_s"),
    (RUN + "pressure_kpa = 0", "runs[0].pressure_kpa"),
    (RUN + "pressure_kpa = { FL = 200.0, FR = -5.0 }", "runs[0].pressure_kpa.FR"),
    (RUN + "steer_freq_hz = nan", "runs[0].steer_freq_hz"),
    (RUN + "lateral_g = -0.1", "runs[0].lateral_g"),
    ("[vehicle]\nmass_kg = -1540.0", "vehicle.mass_kg"),
    ("[vehicle]\nwheelbase_m = 0", "vehicle.wheelbase_m"),
    ('[vehicle]\nsteering_ratio = "16"', "vehicle.steering_ratio"),
    ("[vehicle]\ncg_height_m = inf", "vehicle.cg_height_m"),
    ("[daq]\nbits = 0", "daq.bits"),
    ("[daq]\nbits = 16.5", "daq.bits"),
    ("[daq]\nfull_scale_v = nan", "daq.full_scale_v"),
    ("[daq]\nmains_hz = -60", "daq.mains_hz"),
    ("[campaign]\nseed = -1", "campaign.seed"),
    ('[campaign]\nseed = "one"', "campaign.seed"),
    ("[campaign]\nname = 3", "campaign.name"),
    ('[channels."FR.acc_circ"]\nchannel = "X"\nscale = 0', "channels.'FR.acc_circ'.scale"),
    ('[channels."FR.acc_circ"]\nchannel = "X"\nscale = nan', "channels.'FR.acc_circ'.scale"),
    ('[channels."FR.acc_circ"]\nchannel = "X"\noffset = inf', "channels.'FR.acc_circ'.offset"),
    ('[channels."FR.encoder"]\nchannel = "E"\nfull_scale = 0', "channels.'FR.encoder'.full_scale"),
    ('[channels."FR.encoder_count"]\nchannel = "C"\nppr = 0', "channels.'FR.encoder_count'.ppr"),
    ('[channels."FR.encoder_count"]\nchannel = "C"\nppr = 1.5', "channels.'FR.encoder_count'.ppr"),
    ("[features]\nmin_speed_m_s = -1", "features.min_speed_m_s"),
    ("[features]\nmin_contact_angle_deg = 0", "features.min_contact_angle_deg"),
    ("[features]\nmax_contact_angle_deg = 180", "features.max_contact_angle_deg"),
    ("[features]\nmax_contact_angle_deg = 3.0", "features.max_contact_angle_deg"),
    (
        "[features]\nmin_contact_angle_deg = 30.0\nmax_contact_angle_deg = 20.0",
        "features.max_contact_angle_deg",
    ),
    ("[features]\nclip_fraction = 1.5", "features.clip_fraction"),
    ("[features]\nclip_fraction = 0", "features.clip_fraction"),
    ("[features]\nsawtooth_hysteresis = 1.0", "features.sawtooth_hysteresis"),
    ("[features]\nlateral_cutoff_hz = -200", "features.lateral_cutoff_hz"),
    ("[features]\nsteady_window_s = 0", "features.steady_window_s"),
    ("[features]\nsteady_max_speed_change_m_s = nan", "features.steady_max_speed_change_m_s"),
    ("[features]\nsteady_max_steer_rad = -0.05", "features.steady_max_steer_rad"),
    ("[features]\nsteady_min_speed_m_s = -3", "features.steady_min_speed_m_s"),
    ('[features]\nmin_speed_m_s = "fast"', "features.min_speed_m_s"),
    ("[recordings]\nmax_full_rate_s = nan", "recordings.max_full_rate_s"),
    ("[recordings]\nmax_full_rate_s = -1", "recordings.max_full_rate_s"),
    ("[recordings]\ndecimate_to_hz = 0", "recordings.decimate_to_hz"),
    ("[recordings]\ndecimate_to_hz = inf", "recordings.decimate_to_hz"),
    ("[recordings]\nfull_rate_windows_s = [[2.0, 1.0]]", "recordings.full_rate_windows_s"),
    ("[recordings]\nfull_rate_windows_s = [[nan, 1.0]]", "recordings.full_rate_windows_s"),
    ("[recordings]\nfull_rate_windows_s = [[-1.0, 1.0]]", "recordings.full_rate_windows_s"),
    ('[recordings]\nevents = "yes"', "recordings.events"),
    ("[wheels.RL]\nradius_m = nan", "wheels.RL.radius_m"),
]

GOOD = [
    "[recordings]\nmax_full_rate_s = inf\nfull_rate_windows_s = [[0.0, 1.0], [2.0, 2.0]]\nevents = false",
    RUN + "speed_m_s = 0.0\nlateral_g = 0.0\npressure_kpa = { FR = 220.0 }\ndaq_rate_hz = 1000",
    "[features]\nmin_speed_m_s = 0\nclip_fraction = 1.0\nmax_contact_angle_deg = 90",
    "[daq]\nbits = 24\nfull_scale_v = 10.0\nmains_hz = 50",
    '[campaign]\nseed = 0\nname = "x"',
    '[channels."FR.acc_circ"]\nchannel = "X"\nscale = -0.5\noffset = -2.0',
]


def _write(folder: Path, snippet: str) -> Path:
    path = folder / "campaign.toml"
    path.write_text(BASE + snippet + "\n", encoding="utf-8")
    return path


@pytest.mark.parametrize(("snippet", "key"), BAD, ids=[f"{k}={s.splitlines()[-1]}" for s, k in BAD])
def test_a_nonsense_setting_is_one_error_naming_file_line_and_key(tmp_path, snippet, key):
    path = _write(tmp_path, snippet)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    line = (BASE + snippet).count("\n") + 1  # the snippet's last line holds the bad value
    assert info.value.problems == (str(info.value),), info.value.problems
    assert str(info.value).startswith(f"{path}:{line}: {key}: "), str(info.value)
    assert info.value.exit_code == 2


@pytest.mark.parametrize("snippet", GOOD)
def test_sensible_settings_at_the_edges_of_their_rules_pass(tmp_path, snippet):
    config = load_config(_write(tmp_path, snippet))
    assert config.channels[0].role == "FR.acc_radial"


def test_every_feature_parameter_and_run_number_has_a_rule():
    assert set(FEATURE_RULES) == {f.name for f in dataclasses.fields(FeatureParams)}
    assert set(RUN_NUMBER_KEYS) | {"speed_m_s", "pressure_kpa"} == set(RUN_RULES)
    defaults = FeatureParams()
    for name, rule in FEATURE_RULES.items():  # the defaults obey their own rules
        assert rule.accepts(getattr(defaults, name)), name


def test_all_mistakes_are_listed_at_once(tmp_path):
    path = _write(tmp_path, "[daq]\nbits = 0\nmains_hz = nan\n\n" + RUN + "daq_rate_hz = -1000")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert [p.split(": ")[1] for p in info.value.problems] == [
        "runs[0].daq_rate_hz",
        "daq.mains_hz",
        "daq.bits",
    ]


@pytest.fixture(scope="module")
def smoke_logs(smoke_campaign) -> Path:
    """One generated smoke campaign for the command-line cases of this module."""
    return smoke_campaign(5)


def _bad_copy(logdir: Path, folder: Path, old: str, new: str) -> Path:
    text = (logdir / "campaign.toml").read_text(encoding="utf-8")
    assert old in text
    path = folder / "bad.toml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("command", "old", "new", "key"),
    [
        ("ingest", "[daq]\n", "[ingest.csv]\nsample_rate_hz = -1000\n\n[daq]\n", "ingest.csv.sample_rate_hz"),
        ("run", "[daq]\n", "[ingest.csv]\nsample_rate_hz = nan\n\n[daq]\n", "ingest.csv.sample_rate_hz"),
        ("run", "daq_rate_hz = 5000.0", "daq_rate_hz = -1000", "runs[0].daq_rate_hz"),
        ("ingest", "ppr = 512", "ppr = 0", "channels.'FR.encoder_count'.ppr"),
        ("run", "scale = 1.0276423", "scale = 0.0", "channels.'FL.wheel_speed'.scale"),
    ],
)
def test_the_commands_exit_2_naming_the_key_and_create_no_out(
    smoke_logs, tmp_path, capsys, command, old, new, key
):
    logdir = smoke_logs  # only read: the bad configuration is a copy passed with --config
    config = _bad_copy(logdir, tmp_path, old, new)
    out = tmp_path / "out"
    assert main([command, str(logdir), "--out", str(out), "--config", str(config)]) == 2
    err = capsys.readouterr().err
    assert f"{config}:" in err and f": {key}: " in err, err
    assert "Traceback" not in err
    assert not out.exists()
