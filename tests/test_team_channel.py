"""The agent side of the team channel (services/coordinator/team_channel.py)."""

from __future__ import annotations

import pytest

from services.channel_emulator.rules import ChannelRules, Listener, Utterance
from services.coordinator.team_channel import TeamChannelAgent
from shared.field import SIMSPARK_FIELD
from shared.schemas import AgentId, Hear
from shared.team_message import Role, TeamCodec, TeamMessage
from shared.turn_taking import TurnSchedule

TEAM = "Apollo3D"
ROLES = (Role.GOALIE, Role.DEFENDER, Role.DEFENDER, Role.DEFENDER, Role.MIDFIELDER, Role.MIDFIELDER,
         Role.SUPPORTER, Role.HERO, Role.FORWARD, Role.FORWARD, Role.SUPPORTER)  # fmt: skip


def agent(unum: int, **kwargs) -> TeamChannelAgent:
    return TeamChannelAgent(SIMSPARK_FIELD, AgentId(TEAM, unum, "left"), **kwargs)


def say(a: TeamChannelAgent, cycle: int, x: float = 1.0, y: float = -2.0, confidence: float = 0.9, **kw):
    args = dict(
        pose=(x, y, 0.3, confidence), ball=(4.0, 5.0), sees_ball=True, fallen=False,
        roles=ROLES, vote_hero=8, vote_weight=0.7,
    )
    args.update(kw)
    return a.compose(cycle, **args)


def hear(listener: TeamChannelAgent, cycle: int, text: str, *, team: str = TEAM, is_self=False, speaker=None):
    return Hear(listener.agent, cycle, team, cycle * 0.02, is_self, None if is_self else 12.5, text, speaker)


def test_an_agent_speaks_only_at_the_start_of_its_own_slot():
    a3 = agent(3)
    spoken = [c for c in range(0, 66) if say(a3, c) is not None]
    assert spoken == [4, 26, 48]  # cycle % 22 == 2 * (3 - 1)
    assert a3.sent == 3
    custom = agent(3, schedule=TurnSchedule(players=4, cycles_per_slot=3, order=[4, 3, 2, 1], offset=1))
    spoken = [c for c in range(0, 30) if say(custom, c, roles=ROLES[:4], vote_hero=2) is not None]
    assert spoken == [4, 16, 28]


def test_compose_and_decode_round_trip_within_the_quantization():
    speaker, listener = agent(5), agent(9)
    cycle = 8  # unum 5's slot
    text = say(speaker, cycle, x=-12.3456, y=7.891)
    assert isinstance(text, str) and len(text) == 20
    report = listener.on_hear(hear(listener, cycle + 2, text, speaker=5))
    assert report is not None
    ex, ey = TeamCodec(SIMSPARK_FIELD).quantization_error_m
    assert report.sender == 5 and report.listener == listener.agent and report.cycle == cycle + 2
    assert abs(report.position[0] + 12.3456) <= ex and abs(report.position[1] - 7.891) <= ey
    assert abs(report.ball[0] - 4.0) <= ex and abs(report.ball[1] - 5.0) <= ey
    assert report.sees_ball and not report.fallen and report.position_confident
    assert report.roles == [int(r) for r in ROLES]
    assert report.vote_hero == 8 and abs(report.vote_weight - 0.7) <= 1 / 32
    assert report.age_s == pytest.approx(0.04)  # said answering perception 8, heard in 10
    assert report.slot_counter == 4
    assert listener.latest() == {5: report}
    assert listener.ages_s(cycle + 12) == {5: pytest.approx(0.24)}


def test_lost_pose_and_low_confidence_are_flagged():
    a1, listener = agent(1), agent(2)
    text = a1.compose(0, None, None, False, True, ROLES, None, 0.0)
    report = listener.on_hear(hear(listener, 2, text))
    assert report.position is None and report.ball is None and not report.position_confident
    assert report.fallen and report.vote_hero is None and report.vote_weight == 0.0
    text = say(a1, 22, confidence=0.2)
    assert listener.on_hear(hear(listener, 24, text)).position_confident is False


def test_the_echo_the_opponents_and_garbage_are_counted_and_dropped():
    me, mate = agent(4), agent(1)
    good = say(mate, 0)
    assert me.on_hear(hear(me, 2, good, is_self=True)) is None
    assert me.on_hear(hear(me, 2, good, team="Opp")) is None
    assert me.on_hear(hear(me, 2, "hello")) is None
    assert me.on_hear(hear(me, 2, "B7" + good[2:])) is None
    flipped = good[:10] + ("+" if good[10] != "+" else ",") + good[11:]
    assert me.on_hear(hear(me, 2, flipped)) is None
    assert me.on_hear(hear(me, 2, good, speaker=2)) is None  # the server says unum 2 spoke it
    assert me.on_hear(hear(me, 2, say(agent(4), 6))) is None  # someone else uses our number
    other = Hear(AgentId(TEAM, 5, "left"), 2, TEAM, 0.04, False, 0.0, good)
    assert me.on_hear(other) is None
    assert dict(me.rejections) == {
        "self": 1, "opponent": 1, "wrong_length": 1, "wrong_signature": 1, "bad_checksum": 1,
        "sender_mismatch": 1, "own_number": 1, "not_for_me": 1,
    }
    assert me.latest() == {} and me.decoded == 0
    assert me.on_hear(hear(me, 2, good)) is not None


def test_latest_keeps_the_freshest_content():
    me, mate = agent(2), agent(7)
    old = say(mate, 12)
    new = say(mate, 34)
    assert me.on_hear(hear(me, 36, new)).age_s == pytest.approx(0.04)
    late_old = me.on_hear(hear(me, 37, old))  # a stale copy heard later
    assert late_old is not None and late_old.age_s == pytest.approx(0.5)
    assert me.latest()[7].slot_counter == 17  # still the message of cycle 34
    assert me.ages_s(40) == {7: pytest.approx(0.12)}


def test_invalid_input_raises_typed_errors():
    a = agent(1)
    with pytest.raises(ValueError, match="ball"):
        a.compose(0, (0.0, 0.0, 0.0, 1.0), None, True, False, ROLES, None, 0.0)
    with pytest.raises(ValueError, match="pose"):
        a.compose(0, (0.0, 0.0), None, False, False, ROLES, None, 0.0)
    with pytest.raises(ValueError, match="roles"):
        a.compose(0, None, None, False, False, ROLES[:5], None, 0.0)
    with pytest.raises(ValueError):
        agent(12)
    with pytest.raises(TypeError):
        TeamChannelAgent(SIMSPARK_FIELD, (TEAM, 1))  # type: ignore[arg-type]


def test_eleven_agents_in_turn_hear_every_teammate_through_the_server_rules():
    """Two full turns of 11 agents through ChannelRules: no loss, every teammate known, ages <= 0.46 s."""
    agents = [agent(u) for u in range(1, 12)]
    rules = ChannelRules()
    listeners = [Listener(TEAM, u, "left", (float(u), 0.0)) for u in range(1, 12)]
    for c in range(44):
        says = []
        for a in agents:
            text = say(a, c, x=float(a.agent.unum))
            if text is not None:
                says.append(Utterance(TEAM, a.agent.unum, text, (float(a.agent.unum), 0.0)))
        out = rules.step(c, says, listeners)
        assert not out.losses
        for d in out.deliveries:
            a = agents[d.listener[1] - 1]
            a.on_hear(Hear(a.agent, d.cycle, d.team, 0.0, d.is_self, d.direction_deg, d.message, d.speaker))
    for a in agents:
        assert sorted(a.latest()) == [u for u in range(1, 12) if u != a.agent.unum]
        assert all(r.age_s == pytest.approx(0.04) for r in a.latest().values())
        assert max(a.ages_s(45).values()) <= 0.46
        assert a.rejections == {"self": 2}
    # The decoded positions are the speakers' own.
    assert agents[0].latest()[6].position[0] == pytest.approx(6.0, abs=0.004)


def test_message_of_another_codec_is_not_misread():
    me = agent(3)
    foreign = TeamCodec(SIMSPARK_FIELD, signature="ZZ").encode(TeamMessage(sender=2))
    assert me.on_hear(hear(me, 2, foreign)) is None
    assert me.rejections["wrong_signature"] == 1


def test_the_compact_codec_travels_as_base64_and_the_crc_tells_the_teams_apart():
    """rcssservermj: 10 bytes as base64 text, no team name on what is heard; the signature seeds the CRC."""
    import base64

    from shared.field import field_by_name
    from shared.team_message import team_signature

    fld = field_by_name("rcssservermj_7v7")
    schedule = TurnSchedule(7)

    def mj_agent(team: str, unum: int) -> TeamChannelAgent:
        return TeamChannelAgent(fld, AgentId(team, unum, "left"), schedule, signature=team_signature(team),
                                codec="compact")

    speaker, listener, rival = mj_agent(TEAM, 2), mj_agent(TEAM, 3), mj_agent("Rivals", 2)
    cycle = 2  # player 2's slot
    text = speaker.compose(cycle, (1.0, -2.0, 0.0, 0.9), (3.0, 4.0), True, False, [Role.UNKNOWN] * 7, 5, 0.8)
    assert len(base64.b64decode(text, validate=True)) == 10
    heard = Hear(listener.agent, cycle + 1, "", (cycle + 1) * 0.02, False, 12.5, text)
    report = listener.on_hear(heard)
    assert report is not None and report.sender == 2 and report.vote_hero == 5
    assert report.position == pytest.approx((1.0, -2.0), abs=0.02) and report.ball == pytest.approx((3.0, 4.0), abs=0.02)
    assert speaker.decode_sent(text).sender == 2
    # the same bytes from the other team (same code, other name): refused by the CRC
    rival_text = rival.compose(cycle, (1.0, -2.0, 0.0, 0.9), None, False, False, [Role.UNKNOWN] * 7, None, 0.0)
    assert listener.on_hear(Hear(listener.agent, cycle + 1, "", 0.06, False, 0.0, rival_text)) is None
    assert listener.on_hear(Hear(listener.agent, cycle + 1, "", 0.06, False, 0.0, "###")) is None
    assert listener.rejections["not_base64"] == 1 and sum(listener.rejections.values()) == 2
    with pytest.raises(ValueError, match="codec"):
        TeamChannelAgent(fld, AgentId(TEAM, 1, "left"), codec="morse")
