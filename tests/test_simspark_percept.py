"""services.agent_io.simspark_percept over every recorded real-server perception and edge cases."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest

from services.agent_io.simspark_percept import (
    ParsedPerception,
    PerceptionError,
    parse_perception,
)
from shared.field import SIMSPARK_FIELD
from shared.schemas import AgentId, Heard, LandmarkSeen, Percept, decode

FIXTURES = Path(__file__).parent / "fixtures" / "simspark"
FIXTURE_FILES = sorted(FIXTURES.glob("*.jsonl"))
rad = math.radians


def _records(path: Path) -> list[dict]:
    with open(path) as f:
        return [json.loads(line) for line in f]


RECORDS = {path.name: _records(path) for path in FIXTURE_FILES}


def _agent(record: dict) -> AgentId:
    a = record["agent"]
    return AgentId(a["team"], a["unum"], a["side"])


def _parse(record: dict) -> ParsedPerception:
    return parse_perception(record["raw"].encode("ascii"), _agent(record))


def _see_text(raw: str) -> str:
    start = raw.index("(See ")
    depth = 0
    for i in range(start, len(raw)):
        depth += {"(": 1, ")": -1}.get(raw[i], 0)
        if depth == 0:
            return raw[start : i + 1]
    raise AssertionError("unclosed See")


def test_every_fixture_file_is_present():
    assert {p.name for p in FIXTURE_FILES} >= {
        "static_poses.jsonl",
        "rolling_ball.jsonl",
        "right_team.jsonl",
        "head_pan.jsonl",
        "hear.jsonl",
    }


# --- every recorded perception ------------------------------------------------


@pytest.mark.parametrize("name", sorted(RECORDS))
def test_every_record_parses_consistently(name):
    for record in RECORDS[name]:
        raw = record["raw"]
        parsed = _parse(record)
        p = parsed.percept
        where = f"{name} {record['block']} #{record['cycle_index']}"
        assert p.agent == _agent(record), where
        assert p.server_time_s == pytest.approx(record["sim_time"], abs=1e-9), where
        assert p.cycle == round(record["sim_time"] / 0.02), where
        assert p.play_mode == "PlayOn", where
        assert (p.score_left, p.score_right) == (0, 0), where
        assert 0.0 < p.game_time_s < p.server_time_s, where
        assert len(p.joints_rad) == raw.count("(HJ "), where
        assert {"hj1", "hj2"} <= p.joints_rad.keys(), where
        assert all(abs(v) <= math.pi for v in p.joints_rad.values()), where
        assert p.odometry is None, where
        assert parsed.truth is None and parsed.unknown == [], where
        assert (p.vision is not None) == record["has_see"], where
        if p.vision is not None:
            v = p.vision
            # every (pol ...) of the See ends up in exactly one place
            polars = len(v.landmarks) + (v.ball is not None) + 2 * len(v.lines)
            polars += sum(len(pl.parts) for pl in v.players)
            assert polars == _see_text(raw).count("(pol "), where
            assert len(v.lines) == _see_text(raw).count("(L "), where
            for lm in v.landmarks:
                assert SIMSPARK_FIELD.has_landmark(lm.name), where
                d, az, el = lm.polar
                assert d > 0 and abs(az) < rad(62) and abs(el) < rad(62), where
        # the wire message survives the project's own encoding
        assert decode(p.encode(), Percept) == p, where


@pytest.mark.parametrize("name", sorted(RECORDS))
def test_seen_landmarks_land_on_the_field_model(name):
    """head + d (cos el cos(yaw+az), cos el sin(yaw+az), sin el) is the landmark.

    Holds with the neck pitch at 0 and the torso upright, as in every
    recording; ``self_yaw_deg`` is the head's heading. This pins the degree
    to radian conversion and the sign conventions of the azimuth and
    elevation. The tolerance grows with the distance: vision noise (0.15 deg)
    and the truth's 2-decimal rounding give up to 0.24 m at 30 m over the
    recordings; a sign error gives metres.
    """
    checked = 0
    for record in RECORDS[name]:
        truth = record["truth"]
        if not record["has_see"] or truth["source"] != "server":
            continue
        field = SIMSPARK_FIELD.in_team_frame(record["agent"]["side"])
        hx, hy, hz = truth["self_xyz"]
        yaw = rad(truth["self_yaw_deg"])
        for lm in _parse(record).percept.vision.landmarks:
            d, az, el = lm.polar
            x = hx + d * math.cos(el) * math.cos(yaw + az)
            y = hy + d * math.cos(el) * math.sin(yaw + az)
            z = hz + d * math.sin(el)
            ref = field.landmark(lm.name)
            error = math.dist((x, y, z), (ref.x, ref.y, ref.z))
            assert error < 0.1 + 0.01 * d, (name, record["cycle_index"], lm, error)
            checked += 1
    assert checked > 0


def test_known_record_values_exactly():
    record = RECORDS["static_poses.jsonl"][0]
    parsed = _parse(record)
    p = parsed.percept
    assert (p.cycle, p.server_time_s, p.game_time_s) == (109, 2.18, 1.10)
    assert p.gyro_dps == (0.0, 0.0, 0.0)
    assert p.acc_mps2 == (0.0, 0.0, 9.81)
    assert p.joints_rad["hj1"] == 0.0 and math.copysign(1.0, p.joints_rad["hj1"]) == -1.0
    v = p.vision
    assert v.landmarks[:2] == [
        LandmarkSeen("G2R", (15.02, rad(-3.90), rad(0.97))),
        LandmarkSeen("G1R", (15.03, rad(4.10), rad(0.99))),
    ]
    assert [lm.name for lm in v.landmarks] == ["G2R", "G1R", "F1R", "F2R"]
    assert v.ball == (2.11, rad(14.22), rad(-12.89))
    assert [(pl.team, pl.unum) for pl in v.players] == [("Apollo3D", 1), ("Opp", 1)]
    assert v.players[0].parts == {
        "rlowerarm": (0.18, rad(-34.05), rad(-23.12)),
        "llowerarm": (0.19, rad(36.46), rad(-22.63)),
    }
    assert list(v.players[1].parts) == ["head", "rlowerarm", "llowerarm", "rfoot", "lfoot"]
    assert v.players[1].parts["head"] == (9.21, rad(49.14), rad(-0.13))
    assert len(v.lines) == 10
    assert v.lines[0].a == (18.02, rad(-33.64), rad(-1.81))
    assert v.lines[0].b == (18.04, rad(33.93), rad(-1.67))
    assert parsed.side is None and parsed.unum is None  # this server's GS omits them after the first


_HEAR = re.compile(r"\(hear (\S+) (\S+) (\S+) ([^()\s]+)\)")


def test_hear_records_match_the_raw_text():
    heard_total = self_total = 0
    for record in RECORDS["hear.jsonl"]:
        heard = _parse(record).percept.heard
        expected = [
            Heard(team, float(t), src == "self", None if src == "self" else float(src), msg)
            for team, t, src, msg in _HEAR.findall(record["raw"])
        ]
        assert heard == expected, record["cycle_index"]
        heard_total += len(heard)
        self_total += sum(h.is_self for h in heard)
    assert heard_total > 100 and 0 < self_total < heard_total


def test_hear_keeps_punctuation_and_direction():
    record = next(
        r for r in RECORDS["hear.jsonl"] if r["agent"]["unum"] == 1 and "A1s23_" in r["raw"] and r["agent"]["team"] == "Apollo3D"
    )
    heard = _parse(record).percept.heard
    assert Heard("Apollo3D", 54.42, True, None, "A1s23_;\\`|~*") in heard


# --- synthetic perceptions ----------------------------------------------------

AGENT = AgentId("Apollo3D", 7, "left")
BASE = b"(time (now 10.00))(GS (t 4.00) (pm PlayOn))"


def _p(extra: bytes = b"", base: bytes = BASE) -> ParsedPerception:
    return parse_perception(base + extra, AGENT)


def test_game_state_fields():
    parsed = _p(base=b"(time (now 1.00))(GS (unum 7) (team right) (t 0.00) (pm BeforeKickOff) (sl 2) (sr 1))")
    p = parsed.percept
    assert (parsed.side, parsed.unum) == ("right", 7)
    assert (p.cycle, p.game_time_s, p.play_mode, p.score_left, p.score_right) == (50, 0.0, "BeforeKickOff", 2, 1)


def test_game_state_subset_and_verbatim_play_mode():
    p = _p(base=b"(time (now 1.00))(GS (pm goal_kick_left))").percept
    assert (p.play_mode, p.game_time_s, p.score_left, p.score_right) == ("goal_kick_left", 0.0, 0, 0)


def test_cycle_uses_the_cycle_length():
    parsed = parse_perception(b"(time (now 3.00))", AGENT, cycle_s=0.04)
    assert parsed.percept.cycle == 75


def test_imu_and_joints():
    p = _p(b"(GYR (n torso) (rt 1.5 -2 3))(ACC (n torso) (a 0.1 0.2 9.7))(HJ (n hj1) (ax 90))(HJ (n llj7) (ax -45.5))").percept
    # SimSpark's torso axes (x right, y forward, z up) turned into ours (x forward, y left, z up)
    assert p.gyro_dps == (-2.0, -1.5, 3.0)
    assert p.acc_mps2 == (0.2, -0.1, 9.7)
    assert p.joints_rad == {"hj1": rad(90), "llj7": rad(-45.5)}


def test_foot_force_is_accepted_and_ignored():
    parsed = _p(b"(FRP (n lf) (c 0.00 -0.01 -0.01) (f -0.00 0.00 22.59))")
    assert parsed.unknown == [] and parsed.percept == _p().percept


def test_other_field_marker_names_are_landmarks():
    v = _p(b"(See (X7 (pol 3 -10 2)) (F1L (pol 1 2 3)))").percept.vision
    assert [lm.name for lm in v.landmarks] == ["X7", "F1L"]
    assert v.landmarks[0].polar == (3.0, rad(-10), rad(2))
    assert v.ball is None and v.players == [] and v.lines == []


def test_empty_see_is_an_empty_vision():
    assert _p(b"(See)").percept.vision.landmarks == []


def test_old_hear_form_without_team():
    heard = _p(b"(hear 4.00 self abc)(hear 4.00 -12.5 xyz)").percept.heard
    assert heard == [Heard("", 4.0, True, None, "abc"), Heard("", 4.0, False, -12.5, "xyz")]


def test_odometry_extension():
    assert _p(b"(ODO (p 1.5 -0.25 90))").percept.odometry == (1.5, -0.25, rad(90))


@pytest.mark.parametrize(
    "injected",
    [
        b"(mypos 1 2 0.5)",
        b"(See (mypos 1 2 0.5) (G1R (pol 15.03 4.10 0.99)))",
        b"(See (G1R (pol 15.03 4.10 0.99)) (myorien 90) (mypos 1 2 0.5) (ballpos -1 0 0.04))",
    ],
)
def test_ground_truth_goes_to_truth_never_to_the_percept(injected):
    parsed = _p(injected)
    assert parsed.truth["self_xyz"] == (1.0, 2.0, 0.5)
    # what the Percept holds is exactly what it holds without the truth
    honest = _p(re.sub(rb" ?\((mypos|myorien|ballpos)[^()]*\)", b"", injected)).percept
    assert parsed.percept == honest
    assert "mypos" not in repr(parsed.percept)


def test_all_ground_truth_keys():
    truth = _p(b"(See (myorien 90) (ballpos -1 0 0.04))(mypos 1 2 0.5)").truth
    assert truth == {"self_xyz": (1.0, 2.0, 0.5), "self_yaw_rad": rad(90), "ball_xyz": (-1.0, 0.0, 0.04)}


def test_unknown_perceptors_are_counted_and_skipped():
    parsed = _p(b"(AgentState (temp 48) (battery 100))(TCH n bumper val 0)(AgentState (temp 49))")
    assert parsed.unknown == ["AgentState", "TCH", "AgentState"]
    assert parsed.percept == _p().percept


def test_another_bodys_gyro_is_not_the_torsos():
    assert _p(b"(GYR (n head) (rt 5 5 5))").percept.gyro_dps == (0.0, 0.0, 0.0)


def test_a_non_finite_number_drops_that_object_only_and_names_it():
    """The real server sends (pol nan nan nan) at times: the other objects of the perception stay."""
    parsed = _p(
        b"(GYR (n torso) (rt 1 2 nan))(ACC (n torso) (a 0 0 9.8))(HJ (n hj1) (ax nan))(HJ (n hj2) (ax 10))"
        b"(See (G1R (pol 15.03 4.10 0.99)) (B (pol 1 nan 2)) (L (pol nan nan nan) (pol 2 3 -20))"
        b"(L (pol 3 4 -10) (pol 4 5 -12)) (F1L (pol inf 1 1))"
        b"(P (team Opp) (id 3) (head (pol 5 nan 1)) (lfoot (pol 5 1 -5))) (P (team Opp) (id 4) (head (pol nan 1 1))))"
        b"(hear Opp nan self hello)(hear Opp 1.00 self hi)"
    )
    p = parsed.percept
    assert [lm.name for lm in p.vision.landmarks] == ["G1R"]
    assert p.vision.ball is None
    assert len(p.vision.lines) == 1
    assert [(pl.unum, sorted(pl.parts)) for pl in p.vision.players] == [(3, ["lfoot"])]
    assert p.joints_rad == {"hj2": rad(10)}
    assert p.gyro_dps == (0.0, 0.0, 0.0) and p.acc_mps2 == (0.0, 0.0, 9.8)
    assert [h.message for h in p.heard] == ["hi"]
    assert sorted(parsed.dropped) == sorted(
        ["GYR", "HJ hj1", "See B", "See L", "See F1L", "See P Opp 3 head", "See P Opp 4 head", "hear"]
    )


def test_a_non_finite_time_still_refuses_the_perception():
    with pytest.raises(PerceptionError, match="non-finite"):
        parse_perception(b"(time (now nan))", AGENT)


@pytest.mark.parametrize(
    "extra, reason",
    [
        (b"(HJ (n hj1) (ax abc))", "malformed HJ"),
        (b"(HJ (n hj1) (ax (1)))", "malformed HJ"),
        (b"(HJ (n hj1))", "malformed HJ"),
        (b"(See (G1R (pol 15.03 4.10)))", "expected (pol"),
        (b"(See G1R)", "See entry is not a named expression"),
        (b"(See (G1R))", "expected (G1R (pol d h v))"),
        (b"(See (L (pol 1 2 3)))", "two (pol ...) end points"),
        (b"(See (P (team Opp) (head (pol 1 2 3))))", "needs (team T) and (id n)"),
        (b"(See (P (team Opp) (id x)))", "malformed See"),
        (b"(GS (team middle))", "team side"),
        (b"(GS (sl one))", "malformed GS"),
        (b"(GYR (n torso) (rt 1 2))", "expected (rt <number> <number> <number>)"),
        (b"(ACC (n torso))", "missing (a ...)"),
        (b"(hear Apollo3D self)", "expected (hear"),
        (b"(hear Apollo3D 1.0 self)", "malformed hear"),  # read as the old form: time 'Apollo3D'
        (b"(hear Apollo3D 1.0 left msg)", "malformed hear"),
        (b"(ODO (p 1 2))", "expected (p"),
        (b"(mypos 1 2)", "expected (mypos"),
        (b"(() 1)", "must start with its name"),
    ],
)
def test_malformed_content_raises_a_clear_error(extra, reason):
    with pytest.raises(PerceptionError) as info:
        _p(extra)
    assert reason in str(info.value)
    assert info.value.offset is None


def test_perception_without_time_is_rejected():
    with pytest.raises(PerceptionError, match=r"without \(time"):
        parse_perception(b"(GS (t 1.00) (pm PlayOn))", AGENT)


def test_bad_sexpr_keeps_its_offset():
    raw = RECORDS["static_poses.jsonl"][0]["raw"].encode()
    with pytest.raises(PerceptionError) as info:
        parse_perception(raw[:-3], AGENT)  # truncated inside the last HJ
    assert info.value.offset == raw.rindex(b"(HJ ")
    assert f"at offset {info.value.offset}" in str(info.value)
    assert isinstance(info.value, ValueError)
    with pytest.raises(PerceptionError, match=f"non-ASCII character 0xc3 at offset {len(BASE) + 5}$"):
        parse_perception(BASE + b"(say \xc3\xa9)", AGENT)
