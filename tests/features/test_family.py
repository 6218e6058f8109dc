"""Feature families are chosen by the roles a run has (features.family.plan)."""

from __future__ import annotations

from features import family as fam
from features.families import FAMILIES, family_tables
from features.tire import FAMILY as TIRE


def _plans(roles: set[str]) -> list[tuple[str, str, str, str]]:
    return [(p.family.name, p.wheel, p.status, p.reason) for p in fam.plan(frozenset(roles), [TIRE])]


def test_a_run_without_wheel_roles_skips_the_tire_family_once_and_says_what_it_needs():
    assert _plans({"vehicle.speed", "vehicle.ay", "FL.wheel_speed", "FR.wheel_speed"}) == [
        ("tire", "", "skipped", "needs <wheel>.acc_radial, <wheel>.acc_circ and <wheel>.acc_lat")
    ]
    assert _plans(set()) == _plans({"vehicle.speed"})


def test_a_wheel_with_some_tire_roles_is_skipped_naming_the_missing_ones():
    assert _plans({"FR.acc_radial"}) == [("tire", "FR", "skipped", "needs FR.acc_circ and FR.acc_lat")]
    assert _plans({"RL.encoder"}) == [
        ("tire", "RL", "skipped", "needs RL.acc_radial, RL.acc_circ and RL.acc_lat")
    ]


def test_the_tire_family_runs_on_each_wheel_with_its_accelerations_encoder_or_not():
    roles = {f"{w}.{k}" for w in ("FR", "RL") for k in ("acc_radial", "acc_circ", "acc_lat")}
    roles |= {"FR.encoder", "FL.acc_lat"}
    assert _plans(roles) == [
        ("tire", "FL", "skipped", "needs FL.acc_radial and FL.acc_circ"),
        ("tire", "FR", "ran", ""),
        ("tire", "RL", "ran", ""),
    ]


def test_a_family_of_the_whole_run_needs_its_roles_on_every_owner():
    def nothing(data, wheel, context):
        return {}

    speeds = fam.Family(
        "speeds", "run", tuple((f"{w}.wheel_speed",) for w in fam.WHEELS), ("speeds",), nothing
    )
    three = {"FL.wheel_speed", "FR.wheel_speed", "RL.wheel_speed"}
    (plan,) = fam.plan(frozenset(three), [speeds])
    assert (plan.wheel, plan.status, plan.reason) == ("", "skipped", "needs RR.wheel_speed")
    (plan,) = fam.plan(frozenset(three | {"RR.wheel_speed"}), [speeds])
    assert plan.status == "ran"


def test_any_one_of_alternative_roles_will_do():
    def nothing(data, wheel, context):
        return {}

    encoder = fam.Family("enc", "wheel", (("{wheel}.encoder", "{wheel}.encoder_count"),), (), nothing)
    assert [p.status for p in fam.plan(frozenset({"FR.encoder_count"}), [encoder])] == ["ran"]
    (plan,) = fam.plan(frozenset({"FR.encoder_index"}), [encoder])
    assert (plan.wheel, plan.status) == ("", "skipped")  # an index alone is none of the family's roles
    assert plan.reason == "needs <wheel>.encoder or <wheel>.encoder_count"


def test_the_registry_lists_the_tire_family_and_its_tables():
    assert TIRE in FAMILIES
    assert family_tables()[:3] == ("revolutions", "modes", "quality")
