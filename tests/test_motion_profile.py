"""The motion capability profile: validated, read by the coordinator's limits and the embedded world's parameters,
and written from a benchmark result."""

from __future__ import annotations

import math

import pytest

from shared.motion_profile import MotionProfile, behaviour_limits, load_profile, world_overrides

BASE = dict(robot="T1", forward_mps=0.58, backward_mps=0.37, sideways_mps=0.28, turn_rps=1.04,
            accel_mps2=0.4, turn_accel_rps2=1.0)


def test_a_profile_refuses_missing_negative_and_unknown_figures():
    with pytest.raises(ValueError, match="forward_mps must be a positive number"):
        MotionProfile(**{**BASE, "forward_mps": -0.1})
    with pytest.raises(ValueError, match="getup_front_s"):
        MotionProfile(**BASE, getup_front_s=float("nan"))
    with pytest.raises(ValueError, match="unknown motion profile keys"):
        MotionProfile.from_dict({**BASE, "speed": 1})
    with pytest.raises(ValueError, match="needs"):
        MotionProfile.from_dict({"robot": "T1"})


def test_the_world_and_the_coordinator_take_the_measured_figures():
    p = MotionProfile(**BASE, getup_front_s=3.0, getup_back_s=5.0, kick_max_speed_mps=4.0, kick_duration_s=1.2)
    w = world_overrides(p)
    assert w["max_forward_mps"] == 0.58 and w["max_turn_rps"] == 1.04 and w["get_up_s"] == 4.0
    assert w["kick_max_speed_mps"] == 4.0 and w["kick_duration_s"] == 1.2
    assert behaviour_limits(p) == {"max_speed": 0.58, "max_turn": 1.04}
    assert "get_up_s" not in world_overrides(MotionProfile(**BASE))

    from services.simulator.world import WorldParams

    WorldParams(**w)  # every override is a world parameter


def test_the_coordinator_plans_no_faster_than_the_measured_t1():
    from services.coordinator.service import CoordinatorService, CoordinatorSettings

    profile = load_profile("T1")
    if profile is None:
        pytest.skip("no T1 profile measured (apollo3d bench walk --write-profile)")
    c = CoordinatorService(CoordinatorSettings(platform="rcssservermj"))
    assert c.params.max_speed <= profile.forward_mps and c.params.max_turn <= profile.turn_rps
    s = CoordinatorService(CoordinatorSettings(platform="simspark"))
    assert s.params.max_speed > profile.forward_mps  # the Nao keeps its own limits


def test_a_benchmark_result_becomes_a_profile():
    from bench.walk import profile_of

    result = {
        "robot": "T1", "seed": 0, "server": "rcssservermj (sync)",
        "profile": {"acc_x": 0.4, "acc_omega": 1.0},
        "scenarios": {"forward": {"speed_mps": 0.58}, "backward": {"speed_mps": 0.37},
                      "sideways": {"speed_mps": 0.28}, "turn": {"turn_dps": 60.0}},
        "getup": {"front": {"median_s": 3.1}, "back": {"median_s": None}},
        "kick": None,
    }
    p = profile_of(result, ["--seed", "0"])
    assert p.turn_rps == pytest.approx(math.radians(60.0), abs=1e-4)
    assert p.getup_front_s == 3.1 and p.getup_back_s is None and p.kick_max_speed_mps is None
    assert p.measured_by["command"] == "apollo3d bench walk --seed 0"
    result["scenarios"]["turn"]["turn_dps"] = None
    with pytest.raises(ValueError, match="turn"):
        profile_of(result)


def test_the_hero_rule_of_robots_with_a_measured_motion():
    from deploy.evaluation import HeroRule

    p = MotionProfile(**BASE, kick_duration_s=2.7, kick_spot_m=(0.39, 0.11), kick_max_speed_mps=3.5)
    r = HeroRule.for_profile(p)
    assert r.walk_speed_mps == 0.58 and r.kick_hold_s == 2.7
    assert r.contact_m == pytest.approx(math.hypot(0.39, 0.11) + 0.05)
    assert HeroRule.for_profile(MotionProfile(**BASE)).kick_hold_s == HeroRule().kick_hold_s
    assert HeroRule.for_profile(p, kick_hold_s=1.0).kick_hold_s == 1.0  # an explicit value stays
