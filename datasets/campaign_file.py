"""The ``campaign.toml`` of a generated campaign (format of CONTRACT.md)."""

from __future__ import annotations

import math

from datasets.campaigns import Campaign, RunSpec
from datasets.model import WHEELS, SimulatedRun
from datasets.params import G
from datasets.simulate import AXES, daq_channel_name

ROLE_AXIS = {"radial": "acc_radial", "circ": "acc_circ", "lat": "acc_lat"}


def channel_roles(campaign: Campaign) -> dict[str, dict[str, object]]:
    """Role -> channel mapping with the scale from stored units to SI."""
    sensors = campaign.sensors
    roles: dict[str, dict[str, object]] = {}
    for wheel in campaign.instrumented_wheels:
        for axis in AXES:
            sign = sensors.accel_axis_sign[wheel][axis]
            scale = sign * G / sensors.accel_sensitivity_v_per_g[wheel][axis]
            roles[f"{wheel}.{ROLE_AXIS[axis]}"] = {
                "channel": daq_channel_name(wheel, axis),
                "scale": round(scale, 4),
                "offset": 0.0,
                "unit": "m/s^2",
            }
        roles[f"{wheel}.encoder"] = {
            "channel": f"{wheel}_Enc",
            "mode": "sawtooth",
            "full_scale": sensors.encoder_full_scale_v,
        }
        roles[f"{wheel}.encoder_count"] = {
            "channel": f"{wheel}_EncCount",
            "mode": "pulses",
            "ppr": sensors.encoder_ppr,
            "index_channel": f"{wheel}_EncIndex",
        }
    # the ECU reports omega * its own radius in km/h: the scale takes that to km/h at the wheel's
    # radius_m, which the unit table and radius_m turn into the angular speed, rad/s
    ecu_to_wheel = campaign.tire.nominal_radius_m / campaign.vehicle.abs_nominal_radius_m
    for wheel in WHEELS:
        roles[f"{wheel}.wheel_speed"] = {
            "channel": f"WheelSpeeds.WS_{wheel}",
            "scale": round(ecu_to_wheel, 7),
            "unit": "km/h",
        }
    roles["vehicle.speed"] = {"channel": "/vbox/velocity/twist.linear.x", "scale": 1.0, "unit": "m/s"}
    for axis in "xyz":
        roles[f"vehicle.a{axis}"] = {
            "channel": f"/imu/data/linear_acceleration.{axis}",
            "scale": 1.0,
            "unit": "m/s^2",
        }
    roles["vehicle.yaw_rate"] = {"channel": "/imu/data/angular_velocity.z", "scale": 1.0, "unit": "rad/s"}
    roles["vehicle.steer_angle"] = {
        "channel": "MSW_Angle",
        "scale": round(math.radians(sensors.msw_deg_per_v), 7),
        "unit": "rad",
    }
    roles["vehicle.brake_pressure"] = {"channel": "Brake.BrakePressure", "unit": "bar"}
    roles["vehicle.engine_torque"] = {"channel": "Engine.EngineTorque", "scale": 1.0, "unit": "N*m"}
    return roles


def _pressure_entry(spec: RunSpec) -> float | dict[str, float]:
    values = {w: round(p, 1) for w, p in spec.pressure_kpa.items()}
    unique = set(values.values())
    return unique.pop() if len(unique) == 1 else values


def run_entry(spec: RunSpec, run: SimulatedRun) -> dict[str, object]:
    entry: dict[str, object] = {
        "id": spec.run_id,
        "maneuver": spec.maneuver,
        "pressure_kpa": _pressure_entry(spec),
        "speed_m_s": round(spec.speed_m_s, 3),
        "daq_rate_hz": spec.daq_rate_hz,
        "duration_s": spec.duration_s,
        "road_class": spec.road_class,
        "formats": [run.formats.daq, run.formats.can, run.formats.nav],
    }
    if spec.steer_freq_hz:
        entry["steer_freq_hz"] = spec.steer_freq_hz
    if spec.lateral_g:
        entry["lateral_g"] = spec.lateral_g
    if spec.description:
        entry["description"] = spec.description
    return entry


def campaign_document(campaign: Campaign, seed: int, entries: list[dict[str, object]]) -> dict[str, object]:
    """The whole ``campaign.toml`` as a dict ready for ``tomli_w``."""
    veh, tire, sensors = campaign.vehicle, campaign.tire, campaign.sensors
    return {
        "campaign": {"name": campaign.name, "source": "tirepipe generate", "seed": seed},
        "vehicle": {
            "name": veh.name,
            "wheelbase_m": veh.wheelbase_m,
            "track_m": veh.track_m,
            "mass_kg": veh.mass_kg,
            "cg_height_m": veh.cg_height_m,
            "cg_to_front_m": veh.cg_to_front_m,
            "steering_ratio": veh.steering_ratio,
        },
        "wheels": {
            w: {
                "radius_m": tire.nominal_radius_m,
                "tire": tire.size,
                "instrumented": w in campaign.instrumented_wheels,
            }
            for w in WHEELS
        },
        "daq": {
            "full_scale_v": sensors.daq_full_scale_v,
            "bits": sensors.daq_bits,
            "mains_hz": sensors.mains_hz,
        },
        "channels": channel_roles(campaign),
        "runs": entries,
    }
