"""Wire messages: round trips, and every kind of bad payload is one SchemaError."""

import msgpack
import pytest

from shared.schemas import (
    Action,
    AgentId,
    GroundTruth,
    AgentTruth,
    LandmarkSeen,
    LineSeen,
    Percept,
    PlayerSeen,
    Pose,
    SchemaError,
    Vision,
    decode,
)

AGENT = AgentId("Apollo3D", 3, "left")


def full_percept() -> Percept:
    return Percept(
        agent=AGENT,
        cycle=120,
        server_time_s=2.4,
        game_time_s=1.1,
        play_mode="PlayOn",
        joints_rad={"hj1": 0.1, "hj2": -0.2},
        vision=Vision(
            landmarks=[LandmarkSeen("F1L", (10.0, 0.5, -0.02))],
            ball=(2.0, 0.1, -0.2),
            players=[PlayerSeen("Opp", 4, {"head": (5.0, 0.2, 0.0)})],
            lines=[LineSeen((1.0, 0.1, -0.3), (2.0, -0.1, -0.2))],
        ),
        odometry=(0.5, -0.1, 0.02),
    )


@pytest.mark.parametrize(
    "message",
    [
        full_percept(),
        Pose(AGENT, 7, 1.0, -2.0, 0.3, confidence=0.9),
        Pose(AGENT, 7, 1.0, -2.0, 0.3, confidence=0.9, tilt=(0.01, -0.03)),
        Action(AGENT, 8, walk=(0.5, 0.0, 0.1), head=(0.2, -0.1)),
        GroundTruth(1, 0.02, 0.0, "BeforeKickOff", (0, 0, 0.04), (0, 0, 0), [AgentTruth("A", "left", 1, 0, 0, 0)]),
    ],
)
def test_round_trip(message):
    assert decode(message.encode()) == message
    assert decode(message.encode(), type(message)) == message


def test_ints_are_accepted_where_floats_are_declared():
    raw = msgpack.packb({"kind": "pose", "v": 1, "agent": {"team": "A", "unum": 1}, "cycle": 1, "x": 1, "y": 2, "theta": 0})
    pose = decode(raw, Pose)
    assert pose.x == 1.0 and isinstance(pose.x, float)


def _bad(obj):
    return msgpack.packb(obj)


@pytest.mark.parametrize(
    "payload, fragment",
    [
        (b"\xc1", "not a msgpack payload"),
        (b"", "not a msgpack payload"),
        (_bad([1, 2, 3]), "expected a message map"),
        (_bad({"kind": "nonsense", "v": 1}), "unknown message kind"),
        (_bad({"kind": "pose", "v": 99}), "unsupported pose version"),
        (_bad({"kind": "pose", "v": 1, "agent": {"team": "A", "unum": 1}, "cycle": 1, "x": "a", "y": 0, "theta": 0}), "pose.x: expected a number"),
        (_bad({"kind": "pose", "v": 1, "agent": {"team": "A", "unum": 0}, "cycle": 1, "x": 0, "y": 0, "theta": 0}), "pose.agent.unum"),
        (_bad({"kind": "pose", "v": 1, "agent": {"team": "A", "unum": 1}, "x": 0, "y": 0, "theta": 0}), "pose.cycle: missing field"),
        (_bad({"kind": "action", "v": 1, "agent": {"team": "A", "unum": 1}, "cycle": 1, "walk": [1, 2]}), "action.walk: expected an array of 3 numbers"),
        (_bad({"kind": "pose", "v": 1, "agent": {"team": "A", "unum": 1, "side": "middle"}, "cycle": 1, "x": 0, "y": 0, "theta": 0}), "side"),
    ],
)
def test_bad_payloads_raise_one_typed_error(payload, fragment):
    with pytest.raises(SchemaError) as info:
        decode(payload)
    assert fragment in str(info.value)


def test_nested_error_path_names_the_list_index():
    good = msgpack.unpackb(full_percept().encode())
    good["vision"]["lines"][0]["b"] = [1.0, "x", 2.0]
    with pytest.raises(SchemaError) as info:
        decode(msgpack.packb(good))
    assert info.value.path == "percept.vision.lines[0].b"


def test_expected_kind_is_enforced():
    with pytest.raises(SchemaError, match="expected a 'pose' message"):
        decode(full_percept().encode(), Pose)


def test_an_action_names_its_kicking_foot_or_none_and_an_old_action_reads_as_none():
    from shared.schemas import Action, AgentId, SchemaError, decode

    a = Action(AgentId("A", 2), 10, kick=(4.0, 0.1), kick_foot="right")
    assert decode(a.encode()) == a
    with pytest.raises(SchemaError, match="kick_foot"):
        Action(AgentId("A", 2), 10, kick_foot="middle")
    assert Action(AgentId("A", 2), 10).kick_foot is None
