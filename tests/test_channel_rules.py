"""The server's say/hear rules (services/channel_emulator/rules.py), and the real server's own record.

The last tests drive ChannelRules with the says recorded from a real
rcssserver3d (tests/fixtures/simspark/hear.jsonl) and compare, cycle by cycle
and listener by listener, with the ``(hear ...)`` the server delivered.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict

import pytest
from hypothesis import given, strategies as st

from services.agent_io.simspark_percept import parse_perception
from services.channel_emulator.metrics import ChannelMetrics, nearest_rank
from services.channel_emulator.rules import (
    ChannelRules,
    Listener,
    SayRejectReason,
    Utterance,
    check_say,
)
from shared.field import SIMSPARK_FIELD
from shared.schemas import AgentId
from shared.team_message import ALPHABET, TeamCodec, TeamMessage
from shared.turn_taking import TurnSchedule

from conftest import FIXTURES

A, B = "Apollo3D", "Opp"


def mate(unum: int, message: str, position=None) -> Utterance:
    return Utterance(A, unum, message, position)


def team(*unums: int, side: str = "left", name: str = A) -> list[Listener]:
    return [Listener(name, u, side) for u in unums]


def heard(outcome, unum: int, name: str = A) -> list[tuple[str, bool, str]]:
    return [(d.team, d.is_self, d.message) for d in outcome.heard_by((name, unum))]


# --- the text rules ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "message, reason",
    [
        ("", SayRejectReason.EMPTY),
        ("a" * 21, SayRejectReason.TOO_LONG),
        ("0123456789012345678901", SayRejectReason.TOO_LONG),
        ("a(b", SayRejectReason.BAD_CHARACTER),
        ("a)b", SayRejectReason.BAD_CHARACTER),
        ("\u00e9", SayRejectReason.BAD_CHARACTER),
        ("tab\there", SayRejectReason.BAD_CHARACTER),
        ("del\x7f", SayRejectReason.BAD_CHARACTER),
        ('x"y', SayRejectReason.DOUBLE_QUOTE),
        ("x'y", SayRejectReason.QUOTE_CUT),
        ("two words", SayRejectReason.SPACE_CUT),
    ],
)
def test_each_rejection_reason(message, reason):
    verdict = check_say(message)
    assert verdict.rejected and verdict.carried is None
    assert verdict.reason is reason
    assert verdict.detail


@pytest.mark.parametrize("message", ["a" * 20, "~", "~!@#$%^&*-_=+[]{};:", "A1s23_;\\`|~*", ";leading"])
def test_what_the_real_server_carried_is_accepted_as_is(message):
    assert check_say(message) == check_say(message, mimic_parser=True)
    verdict = check_say(message)
    assert verdict.carried == message and verdict.reason is None


def test_mimic_parser_cuts_like_the_real_server():
    assert check_say("x'y", mimic_parser=True).carried == "x"
    verdict = check_say("two words", mimic_parser=True)
    assert (verdict.carried, verdict.reason) == ("two", SayRejectReason.SPACE_CUT)
    # The first cut wins; the length counts what is left after the cut.
    assert check_say("ab cd'ef", mimic_parser=True).carried == "ab"
    assert check_say("short " + "x" * 30, mimic_parser=True).carried == "short"
    assert check_say("'abc", mimic_parser=True).reason is SayRejectReason.EMPTY
    # A double quote loses the say in both modes.
    assert check_say('a"b', mimic_parser=True).rejected


def test_non_str_say_is_a_type_error():
    with pytest.raises(TypeError):
        check_say(b"bytes")  # type: ignore[arg-type]


@given(st.text(alphabet=ALPHABET, min_size=1, max_size=20))
def test_every_string_of_the_codec_alphabet_passes(text):
    assert check_say(text).carried == text


def test_every_team_codec_message_passes():
    codec = TeamCodec(SIMSPARK_FIELD)
    text = codec.encode(TeamMessage(sender=7, ball=(1.0, -2.0), position=(-14.0, 9.5), slot_counter=31))
    assert check_say(text).carried == text


# --- capacity, echo, opponents, range, direction -------------------------------------------------


def test_first_processed_teammate_wins_the_others_are_lost():
    rules = ChannelRules()
    out = rules.step(10, [mate(1, "one"), mate(2, "two"), mate(3, "three")], team(1, 2, 3, 4))
    assert out.delivery_cycle == 12 and all(d.cycle == 12 for d in out.deliveries)
    assert heard(out, 4) == [(A, False, "one")]
    assert heard(out, 1) == [(A, True, "one"), (A, False, "two")]  # its own echo, then the first other
    assert heard(out, 2) == [(A, True, "two"), (A, False, "one")]
    assert heard(out, 3) == [(A, True, "three"), (A, False, "one")]
    lost = sorted((loss.listener[1], loss.utterance.unum) for loss in out.losses)
    assert lost == [(1, 3), (2, 3), (3, 2), (4, 2), (4, 3)]
    assert {loss.reason for loss in out.losses} == {"capacity"}


def test_capacity_is_a_cool_down_per_listener_not_fixed_windows():
    rules = ChannelRules()
    listeners = team(1, 2)
    assert heard(rules.step(5, [mate(1, "a")], listeners), 2) == [(A, False, "a")]
    # Heard a message said in cycle 5: the one of cycle 6 is lost, the one of cycle 7 arrives.
    out6 = rules.step(6, [mate(1, "b")], listeners)
    assert heard(out6, 2) == [] and [loss.reason for loss in out6.losses] == ["capacity"]
    assert heard(rules.step(7, [mate(1, "c")], listeners), 2) == [(A, False, "c")]
    # A silent cycle (no step for 8) refills the bucket as well.
    assert heard(rules.step(9, [mate(1, "d")], listeners), 2) == [(A, False, "d")]
    assert heard(rules.step(10, [mate(1, "e")], listeners), 2) == []


def test_the_self_echo_ignores_capacity_and_a_second_say_echoes_last():
    rules = ChannelRules()
    out = rules.step(0, [mate(1, "first"), mate(1, "second")], team(1, 2))
    assert heard(out, 1) == [(A, True, "second")]
    assert heard(out, 2) == [(A, False, "first")]
    # Listener 1's bucket is irrelevant to its echo; 2's is empty now.
    out = rules.step(1, [mate(1, "third")], team(1, 2))
    assert heard(out, 1) == [(A, True, "third")] and heard(out, 2) == []


def test_a_rejected_say_gives_no_echo_and_reaches_nobody():
    rules = ChannelRules()
    out = rules.step(0, [mate(1, "x" * 21), mate(2, "ok")], team(1, 2, 3))
    assert heard(out, 1) == [(A, False, "ok")]
    assert heard(out, 3) == [(A, False, "ok")]
    assert [(u.unum, v.reason) for u, v in out.rejected] == [(1, SayRejectReason.TOO_LONG)]
    assert [u.unum for u in out.carried] == [2]


def test_opponents_have_their_own_capacity():
    rules = ChannelRules()
    opp = [Utterance(B, 1, "o1"), Utterance(B, 2, "o2")]
    listeners = team(1, 2) + team(1, side="right", name=B)
    out = rules.step(0, [mate(2, "m2"), *opp], listeners)
    # Our listener 1 hears a teammate AND an opponent in the same cycle, in that order.
    assert heard(out, 1) == [(A, False, "m2"), (B, False, "o1")]
    # Their listener 1 spoke o1 (its echo), hears its teammate o2 and our m2 on the other bucket.
    assert heard(out, 1, B) == [(B, True, "o1"), (B, False, "o2"), (A, False, "m2")]
    # Opponent contention: listener 2 hears the first opponent only.
    assert heard(out, 2) == [(A, True, "m2"), (B, False, "o1")]
    lost = [(loss.listener, loss.utterance.unum, loss.teammate) for loss in out.losses]
    assert lost == [((A, 1), 2, False), ((A, 2), 2, False)]


def test_range_is_50_m_when_positions_are_known():
    rules = ChannelRules()
    speaker = mate(1, "hi", (0.0, 0.0))
    near = Listener(A, 2, "left", (50.0, 0.0))
    far = Listener(A, 3, "left", (30.0, 40.01))
    unknown = Listener(A, 4, "left", None)
    out = rules.step(0, [speaker], [near, far, unknown])
    assert heard(out, 2) == [(A, False, "hi")]
    assert heard(out, 3) == []
    assert [(loss.listener[1], loss.reason) for loss in out.losses] == [(3, "range")]
    assert heard(out, 4) == [(A, False, "hi")]  # unknown position: no range check ...
    assert out.heard_by((A, 4))[0].direction_deg is None  # ... and no direction
    # An out-of-range message does not use the listener's capacity.
    out = rules.step(1, [mate(2, "again", (10.0, 0.0))], [Listener(A, 3, "left", (30.0, 40.01)), near])
    assert heard(out, 3) == [(A, False, "again")]


def test_direction_is_the_bearing_in_the_listeners_team_frame():
    rules = ChannelRules()
    # Global frame: A1 (-3, 0), A2 (-3, 4), Opp 1 (1, -2), as in hear.jsonl.
    says = [Utterance(A, 2, "a2", (-3.0, 4.0)), Utterance(B, 1, "o1", (1.0, -2.0))]
    listeners = [Listener(A, 1, "left", (-3.0, 0.0)), Listener(B, 1, "right", (1.0, -2.0))]
    out = rules.step(0, says, listeners)
    got = {(d.listener, d.message): d.direction_deg for d in out.deliveries if not d.is_self}
    assert got[((A, 1), "a2")] == pytest.approx(90.0)
    assert got[((A, 1), "o1")] == pytest.approx(math.degrees(math.atan2(-2.0, 4.0)))
    # The right-team listener sees the field mirrored: A2 - O1 = (-4, 6) globally, (4, -6) in its frame.
    assert got[((B, 1), "a2")] == pytest.approx(math.degrees(math.atan2(-6.0, 4.0)))


def test_a_reconnecting_listener_starts_with_full_capacity():
    rules = ChannelRules()
    rules.step(0, [mate(1, "a")], team(1, 2))
    rules.step(1, [], team(1))  # 2 left
    assert heard(rules.step(2, [mate(1, "b")], team(1, 2)), 2) == [(A, False, "b")]
    # Without leaving, the bucket would be full again anyway after a silent cycle: check a back-to-back case.
    rules.step(3, [mate(1, "c")], team(1, 2))
    rules.step(4, [], team(1))
    assert heard(rules.step(5, [mate(1, "d")], team(1, 2)), 2) == [(A, False, "d")]


def test_bad_input_raises():
    rules = ChannelRules()
    rules.step(3, [], [])
    with pytest.raises(ValueError, match="increase"):
        rules.step(3, [], [])
    with pytest.raises(ValueError, match="twice"):
        rules.step(4, [], team(1, 1))
    with pytest.raises(TypeError):
        rules.step(5.0, [], [])  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        Listener(A, 1, "middle")
    with pytest.raises(ValueError):
        ChannelRules(range_m=0.0)
    with pytest.raises(ValueError):
        ChannelRules(hear_decay=3, hear_max=2)


# --- the real server ----------------------------------------------------------------------------


def _hear_set():
    """hear.jsonl by cycle index: {cycle: {(team, unum): record}}."""
    by_cycle: dict[int, dict] = defaultdict(dict)
    with open(FIXTURES / "simspark" / "hear.jsonl") as f:
        for line in f:
            r = json.loads(line)
            a = r["agent"]
            by_cycle[r["cycle_index"]][(a["team"], a["unum"])] = r
    assert {r["block"] for rs in by_cycle.values() for r in rs.values()} == {"hear01"}
    return dict(sorted(by_cycle.items()))


def _global_xy(record) -> tuple[float, float]:
    x, y = record["truth"]["self_xyz"][:2]
    return (x, y) if record["agent"]["side"] == "left" else (-x, -y)


def _server_heard(record) -> list[tuple]:
    a = record["agent"]
    agent = AgentId(a["team"], a["unum"], a["side"])
    return [(h.team, h.is_self, h.direction_deg, h.message) for h in parse_perception(record["raw"], agent).percept.heard]


def _replay(order=lambda said: said):
    """Run ChannelRules on the recorded says; yield (cycle, listener, expected, predicted)."""
    records = _hear_set()
    rules = ChannelRules()
    for k, agents in records.items():
        said = next(iter(agents.values()))["said"]
        assert all(r["said"] == said for r in agents.values())  # one list per cycle, the same in each record
        where = {key: _global_xy(r) for key, r in agents.items()}
        utterances = [Utterance(s["team"], s["unum"], s["msg"], where[(s["team"], s["unum"])]) for s in order(said)]
        listeners = [Listener(t, u, r["agent"]["side"], where[(t, u)]) for (t, u), r in agents.items()]
        out = rules.step(k, utterances, listeners)
        if out.delivery_cycle not in records:
            continue
        for key, record in records[out.delivery_cycle].items():
            predicted = [
                (d.team, d.is_self, None if d.direction_deg is None else round(d.direction_deg, 2), d.message)
                for d in out.heard_by(key)
            ]
            yield out.delivery_cycle, key, _server_heard(record), predicted


def test_the_rules_deliver_exactly_what_the_real_server_delivered():
    compared = 0
    heard_total = 0
    for cycle, listener, expected, predicted in _replay():
        assert predicted == expected, f"cycle {cycle}, listener {listener}"
        compared += 1
        heard_total += len(expected)
    records = _hear_set()
    assert compared == 3 * (len(records) - 2)  # every listener of every cycle that can hear
    # Every (hear ...) of the recording was compared (107 of them).
    assert heard_total == sum(r["raw"].count("(hear ") for rs in records.values() for r in rs.values()) == 107
    # Nothing was heard in the first two cycles: nothing was said before them.
    assert all(_server_heard(r) == [] for k in list(records)[:2] for r in records[k].values())


def test_the_recording_shows_capacity_losses_and_rejections():
    """The comparison above is not vacuous: the recording exercises the rules it checks."""
    records = _hear_set()
    rules = ChannelRules()
    losses, rejected = 0, set()
    for k, agents in records.items():
        said = next(iter(agents.values()))["said"]
        out = rules.step(k, [Utterance(s["team"], s["unum"], s["msg"]) for s in said],
                         [Listener(t, u, r["agent"]["side"]) for (t, u), r in agents.items()])
        losses += sum(1 for loss in out.losses if loss.reason == "capacity")
        rejected |= {str(v.reason) for _, v in out.rejected}
        assert all(s["valid"] == (check_say(s["msg"]).carried is not None) for s in said)
    assert losses >= 20 and rejected == {"too_long"}


def test_processing_the_second_agent_first_would_not_match_the_real_server():
    """'First processed wins' is A1 (connected first) before A2: the reverse order disagrees."""
    mismatches = sum(1 for _, _, expected, predicted in _replay(order=lambda said: said[::-1]) if predicted != expected)
    assert mismatches > 0


# --- the channel's figures (services/channel_emulator/metrics.py) ---------------------------------


def test_nearest_rank_quantiles():
    hist = {1: 1, 2: 1, 3: 1, 4: 1}
    assert nearest_rank(hist, 0.5) == 2 and nearest_rank(hist, 0.95) == 4 and nearest_rank(hist, 0.0) == 1
    assert nearest_rank({}, 0.5) is None
    with pytest.raises(ValueError):
        nearest_rank(hist, 1.5)


def _run(metrics: ChannelMetrics, speakers_at, members, cycles: int) -> None:
    rules = ChannelRules()
    for c in range(cycles):
        says = [mate(u, f"m{u}") for u in speakers_at(c)]
        out = rules.step(c, says, team(*members))
        metrics.offered(len(says))
        metrics.record(out)
        metrics.close_slots(c)
        metrics.sample_ages(out.delivery_cycle, members)


def test_an_absent_player_leaves_its_slot_empty_and_nothing_is_lost():
    schedule = TurnSchedule(players=3)
    metrics = ChannelMetrics(A, schedule)
    _run(metrics, lambda c: [u for u in (schedule.speaker(c),) if u in (1, 3)], (1, 3), 60)
    n = metrics.counters
    assert (n["offered"], n["carried"], n["delivered"], n["lost_to_capacity"]) == (20, 20, 20, 0)
    assert (n["slots"], n["slots_used"]) == (30, 20)
    assert metrics.utilization == pytest.approx(2 / 3)
    # A teammate speaks every 6 cycles and is heard 2 cycles later: ages 2..7 cycles, never more.
    assert metrics.age_quantile_s(0.95) <= 7 * 0.02 and metrics.gauges()["aoi_p95_s"] <= 0.14


def test_a_teammate_never_heard_ages_with_the_game():
    metrics = ChannelMetrics(A, TurnSchedule(players=3))
    _run(metrics, lambda c: [2, 3], (1, 2, 3), 100)  # 2 and 3 speak every cycle, 1 never
    n = metrics.counters
    assert n["lost_to_capacity"] == 100 * 4 - n["delivered"] and n["delivered"] == 3 * 50
    # Listener 1 never hears 3 (2 is processed first), and nobody hears 1: half the pairs age with the game.
    assert (1, 3) not in metrics.freshest and metrics.age_quantile_s(0.95) > 1.5
    metrics.new_timeline()
    assert metrics.freshest == {} and "aoi_median_s" in metrics.gauges()
