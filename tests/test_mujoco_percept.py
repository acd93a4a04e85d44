"""rcssservermj groundwork without a server: the perception parser over the
recorded real-server perceptions (tests/fixtures/mujoco) and hand-written
ones, the effector messages and their guard, the T1 robot model and the
rcssservermj field models (checked against the installed rcsssmj package
where it is installed, and against the spec's tables always).
"""

from __future__ import annotations

import base64
import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from services.agent_io.mujoco_effectors import (
    EffectorError,
    EncodeError,
    agent_message,
    beam,
    check_message,
    init_message,
    joint_command,
    say,
    standing_command,
)
from services.agent_io.mujoco_percept import (
    ParsedPerception,
    PerceptionError,
    heard_payload,
    parse_mujoco_perception,
)
from shared.field import (
    RCSSSERVERMJ_FIELDS,
    SIMSPARK_FIELD,
    _MJ_RULES,
    _mj_markers_by_rule,
    field_by_name,
    rcssservermj_markers_from_package,
)
from shared.geometry import camera_in_body, polar_to_xyz
from shared.robots import NAO, T1, robot_by_name
from shared.schemas import AgentId, Heard, LandmarkSeen, Percept, decode
from shared.sexpr import parse

FIXTURES = Path(__file__).parent / "fixtures" / "mujoco"
SETS = ("static", "head_scan", "rolling_ball", "hear", "kick_off")
rad = math.radians


def _records(name: str) -> list[dict]:
    with open(FIXTURES / f"{name}.jsonl") as f:
        return [json.loads(line) for line in f]


RECORDS = {name: _records(name) for name in SETS}
ALL = [r for name in SETS for r in RECORDS[name]]


def _agent(record: dict) -> AgentId:
    a = record["agent"]
    return AgentId(a["team"], a["unum"], a["side"])


def _parse(record: dict) -> ParsedPerception:
    return parse_mujoco_perception(record["raw"].encode("ascii"), _agent(record))


def _see_text(raw: str) -> str:
    start = raw.index("(See ")
    depth = 0
    for i in range(start, len(raw)):
        depth += {"(": 1, ")": -1}.get(raw[i], 0)
        if depth == 0:
            return raw[start : i + 1]
    raise AssertionError("unclosed See")


def _with_truth(record: dict) -> str:
    """The record's perception with its ground truth put back, as the server sends it."""
    q = " ".join(repr(v) for v in record["truth"]["torso_quat"])
    p = " ".join(repr(v) for v in record["truth"]["torso_xyz"])
    raw = record["raw"]
    cut = raw.index("(GYR ")
    return f"{raw[:cut]}(quat (n torso_quat) (q {q}))(pos (n torso_pos) (p {p})){raw[cut:]}"


def _quat_matrix(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


# --- every recorded perception ------------------------------------------------


def test_every_fixture_set_is_present_and_sizeable():
    assert all(RECORDS[name] for name in SETS)
    assert 200 <= len(ALL) <= 400
    assert {r["agent"]["side"] for r in ALL} == {"left", "right"}


@pytest.mark.parametrize("name", SETS)
def test_every_record_parses_consistently(name):
    field = field_by_name("rcssservermj_7v7")
    for record in RECORDS[name]:
        raw = record["raw"]
        where = f"{name} {record['block']} #{record['cycle_index']}"
        parsed = _parse(record)
        p = parsed.percept
        assert p.agent == _agent(record), where
        assert parsed.side == record["agent"]["side"], where  # from GS tl/tr
        assert parsed.unum is None and parsed.unknown == [], where
        assert parsed.truth is None, where  # the fixtures' raw has the truth stripped
        assert p.server_time_s == record["sim_time"], where
        # cycle k prints as 0.02 k or 0.02 k - 0.01 (a truncated float clock)
        assert 0.0 <= p.cycle * 0.02 - p.server_time_s < 0.0101, where
        assert p.play_mode == ("KickOff_Left" if name == "kick_off" else "BeforeKickOff"), where
        assert (p.score_left, p.score_right) == (0, 0), where
        assert (p.game_time_s > 0.0) == (name == "kick_off"), where
        assert list(p.joints_rad) == list(T1.joints), where
        assert len(p.joints_rad) == raw.count("(HJ "), where
        assert all(abs(v) < math.pi for v in p.joints_rad.values()), where
        assert p.acc_mps2[2] == pytest.approx(9.81, abs=1.0), where  # standing (the head scan shakes it)
        assert p.odometry is None, where
        assert (p.vision is not None) == record["has_see"] == (p.cycle % 2 == 0), where
        if p.vision is not None:
            v = p.vision
            # every (pol ...) of the See ends up in exactly one place; no lines
            polars = len(v.landmarks) + (v.ball is not None) + sum(len(pl.parts) for pl in v.players)
            assert polars == _see_text(raw).count("(pol "), where
            assert v.lines == [], where
            for lm in v.landmarks:
                assert field.has_landmark(lm.name), where
                d, az, el = lm.polar
                assert d > 0 and abs(az) <= rad(60) and abs(el) <= rad(60), where
            for pl in v.players:
                assert pl.team in ("Apollo3D", "Opp") and 1 <= pl.unum <= 2, where
                assert set(pl.parts) <= {"head", "lfoot", "rfoot"}, where
        assert decode(p.encode(), Percept) == p, where


def test_truth_is_parsed_into_truth_and_never_into_the_percept():
    for record in ALL[::7]:
        with_truth = _with_truth(record)
        parsed = parse_mujoco_perception(with_truth.encode("ascii"), _agent(record))
        assert parsed.truth == {
            "torso_xyz": tuple(record["truth"]["torso_xyz"]),
            "torso_quat": tuple(record["truth"]["torso_quat"]),
        }
        # the Percept is the same with and without the truth in the message
        assert parsed.percept == _parse(record).percept
        encoded = parsed.percept.encode()
        assert b"torso" not in encoded and b"truth" not in encoded


@pytest.mark.parametrize("name", ("static", "head_scan", "rolling_ball", "hear"))
def test_seen_markers_land_on_the_field_model_through_the_t1_chain(name):
    """truth torso pose + T1 chain (pan q_hj1, tilt -q_hj2) + polar = the field model's marker.

    The quaternion's 0.001 truncation turns the view by up to ~0.2 deg
    (3.5 mm per metre); near markers land within 2 cm. A wrong sign of the
    tilt or pan, or a chain offset wrong by a centimetre, fails this (the
    live-server test measures the offsets more finely).
    """
    field = field_by_name("rcssservermj_7v7")
    checked = near = 0
    for record in RECORDS[name]:
        if not record["has_see"]:
            continue
        p = _parse(record).percept
        pan = p.joints_rad[T1.pan_joint]
        tilt = T1.tilt_joint_sign * p.joints_rad[T1.tilt_joint]
        position, rotation = camera_in_body(T1, pan, tilt, torso_height=0.0)
        r_torso = _quat_matrix(record["truth"]["torso_quat"])
        cam = np.asarray(record["truth"]["torso_xyz"]) + r_torso @ position
        cam_rot = r_torso @ rotation
        for lm in p.vision.landmarks:
            seen = cam + cam_rot @ polar_to_xyz(lm.polar)
            ref = field.landmark(lm.name)
            error = float(np.linalg.norm(seen - (ref.x, ref.y, ref.z)))
            assert error < 0.02 + 0.0035 * lm.polar[0], (record["block"], record["cycle_index"], lm, error)
            checked += 1
            near += lm.polar[0] < 10.0
        if p.vision.ball is not None and "ball_xyz" in record["truth"]:
            seen = cam + cam_rot @ polar_to_xyz(p.vision.ball)
            assert np.linalg.norm(seen - record["truth"]["ball_xyz"]) < 0.03, record["cycle_index"]
    assert checked > 50 and near > 0


def test_a_right_team_agent_is_mirrored_in_nothing_but_its_beam():
    """Opp #1 beamed to (-8, 3, 150 deg) of its team frame stands at (8, -3, -30 deg) globally."""
    record = next(r for r in RECORDS["static"] if r["agent"]["side"] == "right")
    x, y, z = record["truth"]["torso_xyz"]
    r = _quat_matrix(record["truth"]["torso_quat"])
    assert (x, y) == pytest.approx((8.0, -3.0), abs=0.05)
    assert math.degrees(math.atan2(r[1, 0], r[0, 0])) == pytest.approx(-30.0, abs=2.0)
    assert record["setup"]["beam_team_frame"] == [-8.0, 3.0, 150.0]


def test_known_record_values_exactly():
    record = RECORDS["hear"][0]
    parsed = _parse(record)
    p = parsed.percept
    assert (p.cycle, p.server_time_s, p.game_time_s) == (179, 3.57, 0.0)  # 3.58 s, truncated
    assert p.gyro_dps == (-0.0, -0.12, -0.01)
    assert p.acc_mps2 == (-0.57, 0.0, 9.79)
    assert p.joints_rad["q_hj2"] == rad(17.66)
    assert p.joints_rad["q_laj2"] == rad(-76.12)
    assert p.vision is None and p.heard == []
    see = next(r for r in RECORDS["static"] if r["has_see"] and r["block"] == "Apollo3D_1")
    v = _parse(see).percept.vision
    first = re.search(r"\(See \((\w+) \(pol (\S+) (\S+) (\S+)\)\)", see["raw"])
    name, d, az, el = first.groups()
    assert v.landmarks[0] == LandmarkSeen(name, (float(d), rad(float(az)), rad(float(el))))
    ball = re.search(r"\(B \(pol (\S+) (\S+) (\S+)\)\)", see["raw"]).groups()
    assert v.ball == (float(ball[0]), rad(float(ball[1])), rad(float(ball[2])))


def test_hear_records_match_what_was_said():
    """Said with the reply to k, heard in k + 2 by every other agent (opponents too), never by the speaker."""
    said = {r["cycle_offset"]: r["said"] for r in RECORDS["hear"] if r["said"]}
    payloads = {off: base64.b64decode(t[0].split()[-1].rstrip(")")) for off, t in said.items()}
    assert payloads == {171: b"\x00\x01Apollo\xfe\xff", 175: b"elevenbytes", 177: b"A1"}
    heard = {(r["block"], r["cycle_offset"]): _parse(r).percept.heard for r in RECORDS["hear"]}
    for (block, offset), got in heard.items():
        payloads_heard = [heard_payload(h) for h in got]
        if block == "Apollo3D_1" or offset not in (173, 179):
            assert payloads_heard == [], (block, offset)
        else:
            assert payloads_heard == [payloads[offset - 2]], (block, offset)
            (h,) = got
            assert h.team == "" and h.is_self is False and h.game_time_s == 0.0
            assert h.direction_deg == float(int(h.direction_deg))  # integer degrees
    assert heard[("Apollo3D_2", 173)][0] == Heard("", 0.0, False, 95.0, "AAFBcG9sbG/+/w==")


# --- hand-written perceptions --------------------------------------------------

AGENT = AgentId("Apollo3D", 3, "left")
BASE = "(time (now 10.0))(GS (t 4.5)(pm PlayOn)(tl Apollo3D)(tr Opp)(sl 2)(sr 1))"


def _p(extra: str = "", base: str = BASE, agent: AgentId = AGENT) -> ParsedPerception:
    return parse_mujoco_perception((base + extra).encode("ascii"), agent)


def test_game_state_and_side_from_the_team_names():
    parsed = _p()
    p = parsed.percept
    assert (p.cycle, p.game_time_s, p.play_mode, p.score_left, p.score_right) == (500, 4.5, "PlayOn", 2, 1)
    assert parsed.side == "left" and parsed.unum is None
    assert _p(agent=AgentId("Opp", 1, "left")).side == "right"
    assert _p(agent=AgentId("Other", 1, "left")).side is None
    assert _p(base="(time (now 0.08))(GS (t 0.0)(pm BeforeKickOff)(sl 0)(sr 0))").side is None


def test_cycle_from_the_truncated_clock():
    for text, cycle in (("0.08", 4), ("0.05", 3), ("0.06", 3), ("3.89", 195), ("3.9", 195), ("1.0", 50)):
        assert _p(base=f"(time (now {text}))").percept.cycle == cycle, text


def test_absent_game_state_reads_as_defaults():
    p = _p(base="(time (now 1.0))").percept
    assert (p.game_time_s, p.play_mode, p.score_left, p.score_right) == (0.0, "", 0, 0)
    assert p.acc_mps2 == (0.0, 0.0, 9.81) and p.gyro_dps == (0.0, 0.0, 0.0)


def test_sensors_of_the_torso_only():
    p = _p("(GYR (n torso_gyro) (rt 1.5 -2.0 3.25))(ACC (n torso_acc) (a 0.1 0.2 9.7))"
           "(GYR (n other) (rt 9 9 9))(ACC (n other) (a 9 9 9))").percept
    assert p.gyro_dps == (1.5, -2.0, 3.25) and p.acc_mps2 == (0.1, 0.2, 9.7)


def test_joints_in_radians_under_the_server_names():
    p = _p("(HJ (n q_hj1)(ax 90.0)(vx 1.0))(HJ (n q_hj2)(ax -45.5)(vx 0.0))(HJ (n q_xyz)(ax 1.0))").percept
    assert p.joints_rad == {"q_hj1": rad(90.0), "q_hj2": rad(-45.5), "q_xyz": rad(1.0)}


def test_see_markers_ball_and_players():
    v = _p("(See (l_luf (pol 10.5 20.0 -5.0))(B (pol 2.0 -10.0 -20.0))"
           "(P (team Opp)(id 7)(head (pol 5.0 1.0 2.0))(lfoot (pol 5.1 1.5 -10.0))))").percept.vision
    assert v.landmarks == [LandmarkSeen("l_luf", (10.5, rad(20.0), rad(-5.0)))]
    assert v.ball == (2.0, rad(-10.0), rad(-20.0))
    (pl,) = v.players
    assert (pl.team, pl.unum) == ("Opp", 7)
    assert pl.parts == {"head": (5.0, rad(1.0), rad(2.0)), "lfoot": (5.1, rad(1.5), rad(-10.0))}
    assert v.lines == []
    assert _p("(See )").percept.vision.landmarks == []


def test_mic_messages():
    heard = _p("(MIC hear (-37 QUJDRA==)(112 AAEC))").percept.heard
    assert heard == [Heard("", 4.5, False, -37.0, "QUJDRA=="), Heard("", 4.5, False, 112.0, "AAEC")]
    assert [heard_payload(h) for h in heard] == [b"ABCD", b"\x00\x01\x02"]
    assert _p("(MIC hear )").percept.heard == []


def test_unknown_perceptors_are_listed_and_skipped():
    parsed = _p("(TCH n lf val 1)(FRP (n lf))")
    assert parsed.unknown == ["TCH", "FRP"]


def test_truth_of_other_sensors_is_not_the_torso_truth():
    parsed = _p("(pos (n head_pos) (p 1 2 3))(quat (n torso_quat) (q 1 0 0 0))")
    assert parsed.truth == {"torso_quat": (1.0, 0.0, 0.0, 0.0)}


def test_a_non_finite_number_drops_that_object_only():
    parsed = _p("(HJ (n q_hj1)(ax nan)(vx 0))(HJ (n q_hj2)(ax 5)(vx 0))(See (B (pol inf 0 0)) (l_luf (pol 10 2 -3)))")
    assert set(parsed.percept.joints_rad) == {"q_hj2"}
    assert parsed.percept.vision.ball is None and [m.name for m in parsed.percept.vision.landmarks] == ["l_luf"]
    assert sorted(parsed.dropped) == ["HJ q_hj1", "See B"]
    with pytest.raises(PerceptionError, match="non-finite"):
        _p("(pos (n torso_pos) (p 1 nan 3))")


@pytest.mark.parametrize(
    "bad, message",
    [
        ("(GS (t 1.0)", "bad S-expression"),
        ("(HJ (n q_hj1)(ax abc)(vx 0))", "malformed HJ"),
        ("(HJ (n q_hj1)(vx 0)(ax 1))", "malformed HJ"),
        ("(HJ q_hj1 1)", "malformed HJ"),
        ("(See (l_luf (pol 1 2)))", "malformed See"),
        ("(See (L (pol 1 2 3)(pol 1 2 3)))", "no lines"),
        ("(See (P (id 1)(head (pol 1 2 3))))", "malformed See"),
        ("(GYR (n torso_gyro) (rt 1 2))", "malformed GYR"),
        ("(ACC (a 1 2 3))", "missing (n"),
        ("(pos (n torso_pos) (p 1 2 x))", "malformed pos"),
        ("(quat (n torso_quat) (q 1 0 0))", "malformed quat"),
        ("(GS (sl one))", "malformed GS"),
        ("(GS (pm (x)))", "malformed GS"),
        ("(MIC hear (12 !!!!))", "not base64"),
        ("(MIC hear (12 AAAAAAAAAAAAAAAA))", "12 bytes"),
        ("(MIC hear (left QUJD))", "malformed MIC"),
        ("(MIC hear (12))", "malformed MIC"),
        ("((x) 1)", "must start with its name"),
        ("\x01", "control character"),
    ],
)
def test_bad_input_raises_the_typed_error(bad, message):
    with pytest.raises(PerceptionError, match=re.escape(message)):
        _p(bad)


def test_no_time_no_percept():
    with pytest.raises(PerceptionError, match="without"):
        parse_mujoco_perception(b"(GS (t 1.0))", AGENT)


def test_heard_payload_refuses_non_base64():
    with pytest.raises(PerceptionError, match="not base64"):
        heard_payload(Heard("", 0.0, False, 0.0, "not*base64"))


# --- effectors ------------------------------------------------------------------


def _commands(message: str) -> dict[str, list[float]]:
    return {expr[0]: [float(v) for v in expr[1:]] for expr in parse(message)}


def test_standing_command_sets_every_actuator_with_the_posture_gains():
    message = standing_command(T1)
    commands = _commands(message)
    assert list(commands) == list(T1.actuators)
    assert commands["lle4"] == [24.0, 0.0, 150.0, 3.0, 0.0]
    assert commands["lle1"] == [-12.0, 0.0, 150.0, 3.0, 0.0]
    assert commands["rae2"] == [75.0, 0.0, 30.0, 1.0, 0.0]
    assert commands["he1"] == [0.0, 0.0, 30.0, 1.0, 0.0]
    for name, (q, dq, kp, kd, tau) in commands.items():
        legs = name[1:3] == "le" or name == "te1"
        assert (kp, kd) == ((150.0, 3.0) if legs else (30.0, 1.0)), name
    assert "\t" not in message and "  " not in message
    check_message(message, T1)


def test_standing_command_head_in_the_server_signs_and_limits():
    commands = _commands(standing_command(T1, head_pan=0.5, head_tilt=-0.25))
    assert commands["he1"][0] == pytest.approx(math.degrees(0.5), abs=1e-4)
    assert commands["he2"][0] == pytest.approx(math.degrees(0.25), abs=1e-4)  # tilt down = +q_hj2
    clamped = _commands(standing_command(T1, head_pan=3.0, head_tilt=1.0))
    assert clamped["he1"][0] == pytest.approx(math.degrees(T1.pan_limits[1]), abs=1e-4)
    assert clamped["he2"][0] == pytest.approx(-math.degrees(T1.tilt_limits[1]), abs=1e-4)
    with pytest.raises(EffectorError, match="finite"):
        standing_command(T1, head_pan=float("nan"))
    with pytest.raises(EffectorError, match="no joint-target"):
        standing_command(NAO)


def test_joint_command_format():
    assert joint_command("he1", math.radians(-12.5), 30, 1) == "(he1 -12.5 0 30 1 0)"
    assert joint_command("lle1", 1e-9, 150, 3, dq_rad_s=0.0, tau=-1.25) == "(lle1 0 0 150 3 -1.25)"
    with pytest.raises(EffectorError, match="gains"):
        joint_command("he1", 0.0, -1, 1)


def test_beam_converts_the_team_frame_to_the_servers_semantics():
    # left: as is, degrees
    assert beam(-5.0, 2.0, math.radians(30.0), "left") == "(beam -5 2 30)"
    # right: the server makes x positive, keeps y global and adds 180 deg
    assert beam(-8.0, 3.0, math.radians(150.0), "right") == "(beam 8 -3 150)"
    assert beam(0.0, 0.0, math.radians(190.0), "left") == "(beam 0 0 -170)"
    with pytest.raises(EffectorError, match="own half"):
        beam(1.0, 0.0, 0.0, "left")
    with pytest.raises(EffectorError, match="side"):
        beam(-1.0, 0.0, 0.0, "up")
    with pytest.raises(EffectorError, match="finite"):
        beam(-1.0, float("inf"), 0.0, "left")


def test_say_is_base64_of_at_most_ten_bytes():
    assert say(b"\x00\x01Apollo\xfe\xff") == "(SPK say 100 AAFBcG9sbG/+/w==)"
    assert say(b"A1", volume_percent=50) == "(SPK say 50 QTE=)"
    with pytest.raises(EncodeError, match="1..10 bytes, got 11"):
        say(b"elevenbytes")
    with pytest.raises(EncodeError):
        say(b"")
    with pytest.raises(EffectorError, match="volume"):
        say(b"x", volume_percent=0)
    assert issubclass(EncodeError, EffectorError)


def test_init_message():
    assert init_message(T1, "Apollo3D", 7) == "(init T1 Apollo3D 7)"
    with pytest.raises(EffectorError, match="model name"):
        init_message(NAO, "Apollo3D", 7)
    with pytest.raises(EffectorError, match="unum"):
        init_message(T1, "Apollo3D", 100)
    with pytest.raises(EffectorError, match="init"):
        init_message(T1, "Apollo 3D", 1)


@pytest.mark.parametrize(
    "message, match",
    [
        ("(he3 0 0 30 1 0)", "'he3' is not in the t1 model"),
        ("(te1 0 0 30 1 0)(lle7 0 0 30 1 0)", "'lle7'"),
        ("(he1\t0 0 30 1 0)", "character 0x09"),
        ("(he1 0 0 30 1 0)\n", "character 0x0a"),
        ("(he1 0 0 nan 1 0)", "finite"),
        ("(he1 0 0 x 1 0)", "finite"),
        ("(he1 0 0 30 1)", "not a command"),
        ("(beam 1 2)", "not a command"),
        ("(walk 1 0 0)", "not a command"),
        ("(init T1 Apollo3D 1)", "not a command"),
        ("(SPK talk 100 QTE=)", "speaker"),
        ("(SPK say 0 QTE=)", "volume"),
        ("(SPK say 100 !!)", "not base64"),
        ("(SPK say 100 ZWxldmVuYnl0ZXM=)", "got 11"),
        ("(he1 0 0 30 1 0", "not an S-expression"),
        ("(he1 (0) 0 30 1 0)", "sub-expression"),
    ],
)
def test_the_guard_refuses_what_the_server_must_not_see(message, match):
    with pytest.raises(EffectorError, match=re.escape(match)):
        check_message(message, T1)


def test_the_guard_takes_a_whole_reply_and_agent_message_builds_one():
    parts = [standing_command(T1, 0.2, -0.3), beam(-3.0, 1.0, 0.0, "left"), say(b"hi"), "(syn)"]
    body = agent_message(parts, T1)
    assert isinstance(body, bytes) and body.decode("ascii") == "".join(parts)
    with pytest.raises(EffectorError):
        agent_message([*parts, "(te2 0 0 1 1 0)"], T1)


# --- the T1 model and the fields ---------------------------------------------------


def test_t1_model_is_consistent():
    assert robot_by_name("t1") is T1 and robot_by_name("nao") is NAO
    assert len(T1.actuators) == len(T1.joints) == len(T1.standing_posture) == 23
    for actuator, joint in zip(T1.actuators, T1.joints):
        # he1 drives q_hj1, lae2 q_laj2, te1 q_tj1, ...
        assert joint == "q_" + actuator.replace("e", "j", 1) or (actuator, joint) == ("te1", "q_tj1")
    assert (T1.pan_joint, T1.tilt_joint, T1.tilt_joint_sign) == ("q_hj1", "q_hj2", -1.0)
    assert T1.camera_height == pytest.approx(0.657 + 0.243 + 0.06185 + 0.12)
    # NAO keeps everything it had
    assert NAO.camera_height == pytest.approx(0.54) and NAO.actuators == () and NAO.standing_posture == ()


def test_a_robot_model_with_an_incomplete_posture_or_unknown_head_actuator_is_refused():
    with pytest.raises(ValueError, match="every actuator"):
        dataclasses.replace(T1, standing_posture=T1.standing_posture[1:])
    with pytest.raises(ValueError, match="head actuator"):
        dataclasses.replace(T1, tilt_actuator="he3")
    with pytest.raises(ValueError, match="actuators\\[i\\] must drive joints\\[i\\]"):
        dataclasses.replace(T1, actuators=T1.actuators[:-1], standing_posture=())


def test_t1_chain_matches_a_hand_computation():
    """Camera = torso + (0.0625,0,0.243) + Rz(pan)[(0,0,0.06185) + Ry(q_hj2)(0.05,0,0.12)], x forward."""
    pan, q_hj2 = 0.4, 0.3  # q_hj2 > 0 looks down
    position, rotation = camera_in_body(T1, pan, T1.tilt_joint_sign * q_hj2, torso_height=0.0)
    c, s = math.cos(q_hj2), math.sin(q_hj2)
    in_h2 = np.array([0.05 * c + 0.12 * s, 0.0, -0.05 * s + 0.12 * c])  # Ry(q_hj2) (0.05, 0, 0.12)
    cp, sp = math.cos(pan), math.sin(pan)
    rz = np.array([[cp, -sp, 0], [sp, cp, 0], [0, 0, 1]])
    expected = np.array([0.0625, 0.0, 0.243]) + rz @ (np.array([0.0, 0.0, 0.06185]) + in_h2)
    assert position == pytest.approx(expected, abs=1e-12)
    forward = rotation @ (1.0, 0.0, 0.0)
    assert forward[2] == pytest.approx(-math.sin(q_hj2))  # looks down
    assert math.atan2(forward[1], forward[0]) == pytest.approx(pan)


def test_t1_model_matches_the_packages_robot_file():
    """shared.robots.T1 against rcsssmj's robots/T1/robot.xml (read as a spec: no mesh compile)."""
    mujoco = pytest.importorskip("mujoco", reason="mujoco (with rcsssmj) is not installed")
    rcsssmj = pytest.importorskip("rcsssmj", reason="rcsssmj is not installed")
    spec = mujoco.MjSpec.from_file(str(Path(rcsssmj.__file__).parent / "resources" / "robots" / "T1" / "robot.xml"))
    assert spec.body("H1").pos == pytest.approx(T1.neck_offset)
    assert spec.body("H2").pos == pytest.approx(T1.pan_to_tilt)
    assert spec.site("camera").pos == pytest.approx(T1.tilt_to_camera)
    assert spec.site("camera").quat == pytest.approx((1, 0, 0, 0))  # the camera frame is H2's
    assert spec.site("camera").parent.name == "H2" and spec.body("H2").parent.name == "H1"
    pan_joint, tilt_joint = spec.joint("AAHead_yaw"), spec.joint("Head_pitch")
    assert pan_joint.axis == pytest.approx((0, 0, 1)) and tilt_joint.axis == pytest.approx((0, 1, 0))
    assert tuple(pan_joint.range) == pytest.approx(T1.pan_limits)
    assert tuple(-tilt_joint.range[::-1]) == pytest.approx(T1.tilt_limits)  # tilt = -q_hj2
    motors = {a.name[: -len("_tau")]: a.target for a in spec.actuators if a.name.endswith("_tau")}
    assert list(motors) == list(T1.actuators)
    sensors = {s.name: s.objname for s in spec.sensors}
    assert [name for name in sensors if name.startswith("q_")] == list(T1.joints)
    assert {"torso_pos", "torso_quat", "torso_gyro", "torso_acc"} <= set(sensors)
    for actuator, joint in zip(T1.actuators, T1.joints):  # actuators[i] drives joints[i]
        assert motors[actuator] == sensors[joint], (actuator, joint)
    for target in T1.standing_posture:  # every posture target within its joint's range
        low, high = spec.joint(motors[target.actuator]).range
        assert low <= target.q_rad <= high, target
    assert {"say_a-speaker", "hear_a-micro"} <= {site.name for site in spec.sites}


# The spec's marker table (spec/rcssservermj.md), the test oracle.
SPEC_MARKERS = {
    "rcssservermj_7v7": dict(hx=27.5, hy=18.0, cc=5.5, pm=20.18, gy=1.83, gz=1.83,
                             ga=(23.5, 7.3), pa=(18.5, 16.5)),
    "rcssservermj_fifa": dict(hx=52.5, hy=34.0, cc=9.15, pm=41.5, gy=3.66, gz=2.44,
                              ga=(47.0, 18.32), pa=(36.0, 40.32)),
}


@pytest.mark.parametrize("name", RCSSSERVERMJ_FIELDS)
def test_field_markers_match_the_spec_table(name):
    f = field_by_name(name)
    t = SPEC_MARKERS[name]
    hx, hy = t["hx"], t["hy"]
    expected = {
        "l_luf": (-hx, hy, 0), "l_llf": (-hx, -hy, 0), "l_ruf": (hx, hy, 0), "l_rlf": (hx, -hy, 0),
        "t_cuf": (0, hy, 0), "t_clf": (0, -hy, 0), "x_cuc": (0, t["cc"], 0), "x_clc": (0, -t["cc"], 0),
        "p_lpm": (-t["pm"], 0, 0), "p_rpm": (t["pm"], 0, 0),
        "g_lup": (-hx, t["gy"], t["gz"]), "g_llp": (-hx, -t["gy"], t["gz"]),
        "g_rup": (hx, t["gy"], t["gz"]), "g_rlp": (hx, -t["gy"], t["gz"]),
    }
    for area in ("ga", "pa"):
        ax, ay = t[area]
        for side, sx in (("l", -1), ("r", 1)):
            for ud, sy in (("u", 1), ("l", -1)):
                expected[f"l_{side}{ud}{area}"] = (sx * ax, sy * ay, 0)
                expected[f"t_{side}{ud}{area}"] = (sx * hx, sy * ay, 0)
    assert set(f.landmark_names) == set(expected)
    for lm in f.landmarks:
        assert (lm.x, lm.y, lm.z) == pytest.approx(expected[lm.name], abs=1e-9), lm
        assert lm.kind == ("goalpost" if lm.name.startswith("g_") else "marker")
    assert (f.length, f.width) == (2 * hx, 2 * hy)


def test_field_dimensions_and_registry():
    small, fifa = field_by_name("rcssservermj_7v7"), field_by_name("rcssservermj_fifa")
    assert (small.players_per_team, fifa.players_per_team) == (7, 11)
    assert (small.goal_width, small.goal_height, small.ball_radius) == (3.66, 1.83, 0.11)
    assert (fifa.penalty_depth, fifa.penalty_width, fifa.centre_circle_radius) == (16.5, 40.32, 9.15)
    assert field_by_name("rcssservermj_7v7") is small  # built once
    assert field_by_name("simspark") is SIMSPARK_FIELD
    with pytest.raises(ValueError, match="rcssservermj_fifa"):
        field_by_name("nope")
    # the right team's frame mirrors the markers under the same names
    right = small.in_team_frame("right")
    assert right.landmark("g_lup").x == 27.5 and right.landmark("g_lup").y == -1.83
    # the quirk: FIFA penalty-area markers lie beyond the touch line
    assert not fifa.contains(fifa.landmark("l_lupa").x, fifa.landmark("l_lupa").y)


@pytest.mark.parametrize("name", RCSSSERVERMJ_FIELDS)
def test_markers_read_from_the_package_match_the_built_in_rule(name):
    pytest.importorskip("rcsssmj", reason="rcsssmj is not installed")
    from_package = rcssservermj_markers_from_package(_MJ_RULES[name].version)
    by_rule = _mj_markers_by_rule(_MJ_RULES[name])
    assert [lm.name for lm in from_package] == [lm.name for lm in by_rule]
    for a, b in zip(from_package, by_rule):
        assert (a.x, a.y, a.z) == pytest.approx((b.x, b.y, b.z), abs=1e-9)


@pytest.mark.parametrize("name", RCSSSERVERMJ_FIELDS)
def test_field_numbers_match_the_packages_field(name):
    pytest.importorskip("rcsssmj", reason="rcsssmj is not installed")
    from rcsssmj.games.soccer.soccer_fields import create_soccer_field

    rules = _MJ_RULES[name]
    pkg = create_soccer_field(rules.version)
    assert pkg.field_dim[:2] == (rules.length, rules.width)
    assert pkg.goal_dim == (rules.goal_depth, rules.goal_width, rules.goal_height)
    assert pkg.goalie_area_dim == pytest.approx(rules.goalie_area)
    assert pkg.penalty_area_dim == pytest.approx(rules.penalty_area)
    assert (pkg.penalty_spot_distance, pkg.center_circle_radius, pkg.field_border) == (
        rules.penalty_spot, rules.centre_circle_radius, rules.border)
