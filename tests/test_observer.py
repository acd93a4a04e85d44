"""The team-wide observer: Hero beliefs, claims, conflicts and agreement time from the channel's Hear messages.

Scenario (11-player schedule: player u speaks in cycles where cycle % 22 == 2 (u - 1); the
channel delivers 2 cycles later, echo included):

* cycles 0, 2, 4: players 1, 2, 3 each vote for 2, weakly; everybody hears everything;
* cycle 22: player 1 votes for 3, strongly; player 3 does NOT hear it (lost);
* cycle 24: player 2 votes for 3, strongly; everybody hears it.

Player 1 counts its own message from cycle 23 (its echo, back-dated one cycle), player 2 hears it in 24,
player 3 only learns of the switch from player 2's message in 26: the team changed its mind in 23 and
agreed in 26, an episode of 3 cycles = 0.06 s.
"""

from __future__ import annotations

import asyncio
import time

import pytest

from services.coordinator.observer import (
    AgreementTracker,
    ObserverParams,
    ObserverService,
    ObserverSettings,
    believed_heroes,
    report_from_hear,
    role_conflicts,
)
from shared import keys
from shared.config import ZenohSettings
from shared.field import SIMSPARK_FIELD
from shared.schemas import AgentId, GameClock, Hear, TeamAgreement, decode
from shared.service import run_services
from shared.team_message import MAX_PLAYERS, Role, TeamCodec, TeamMessage
from shared.turn_taking import TurnSchedule

A = "Apollo3D"
CODEC = TeamCodec(SIMSPARK_FIELD)
SCHEDULE = TurnSchedule()
WEAK, STRONG = 0.03, 0.97
CLAIMS = {1: Role.GOALIE, 2: Role.HERO, 3: Role.HERO}  # two Heroes: one conflict


def agent(unum: int) -> AgentId:
    return AgentId(A, unum, "left")


def text(sender: int, sent_cycle: int, hero: int, weight: float) -> str:
    roles = [Role.UNKNOWN] * MAX_PLAYERS
    roles[sender - 1] = CLAIMS[sender]
    return CODEC.encode(TeamMessage(sender=sender, position=(-sender, 0.0), roles=tuple(roles), vote_hero=hero,
                                    vote_weight=weight, slot_counter=SCHEDULE.slot_counter(sent_cycle)))


def hears_of(sender: int, sent_cycle: int, hero: int, weight: float, listeners=(1, 2, 3)) -> list[Hear]:
    msg = text(sender, sent_cycle, hero, weight)
    return [Hear(agent(u), sent_cycle + 2, A, sent_cycle * 0.02, u == sender, None if u == sender else 0.0, msg,
                 sender) for u in listeners]


def scenario() -> list[Hear]:
    out = []
    for sender, cycle in ((1, 0), (2, 2), (3, 4)):
        out += hears_of(sender, cycle, 2, WEAK)
    out += hears_of(1, 22, 3, STRONG, listeners=(1, 2))
    out += hears_of(2, 24, 3, STRONG)
    return out


def run_tracker(hears: list[Hear], cycles: range, params: ObserverParams = ObserverParams()) -> list:
    tracker = AgreementTracker(players=11, params=params)
    reports = [r for r in (report_from_hear(h, CODEC, SCHEDULE, params) for h in hears) if r is not None]
    snaps = []
    for c in cycles:
        for r in [r for r in reports if r.cycle <= c]:
            tracker.add(r)
            reports.remove(r)
        snaps.append(tracker.evaluate(c))
    return snaps


# --- decoding ------------------------------------------------------------------------------------
def test_report_ages_come_from_the_slot_counter_and_the_echo_is_back_dated():
    teammate, echo = (h for h in hears_of(3, 4, 2, WEAK, listeners=(1, 3)))
    r = report_from_hear(teammate, CODEC, SCHEDULE)
    assert (r.listener.unum, r.sender, r.cycle, r.vote_hero) == (1, 3, 6, 2)
    assert r.age_s == pytest.approx(0.04)
    own = report_from_hear(echo, CODEC, SCHEDULE)
    assert (own.listener.unum, own.sender, own.cycle) == (3, 3, 5) and own.age_s == pytest.approx(0.02)
    assert own.roles[2] == Role.HERO


def test_messages_that_are_not_our_teams_are_not_reports():
    h = hears_of(2, 2, 2, WEAK, listeners=(1,))[0]
    assert report_from_hear(Hear(h.listener, h.cycle, "Opp", 0.0, False, 0.0, h.message, 2), CODEC, SCHEDULE) is None
    assert report_from_hear(Hear(h.listener, h.cycle, A, 0.0, False, 0.0, "A3garbage", 2), CODEC, SCHEDULE) is None
    # The speaker the channel names must be the sender the message names.
    assert report_from_hear(Hear(h.listener, h.cycle, A, 0.0, False, 0.0, h.message, 4), CODEC, SCHEDULE) is None
    # An "echo" of somebody else's message.
    assert report_from_hear(Hear(h.listener, h.cycle, A, 0.0, True, None, h.message, 2), CODEC, SCHEDULE) is None


# --- beliefs and agreement ---------------------------------------------------------------------------
def test_each_agent_believes_the_tally_of_what_it_heard():
    snaps = {s.cycle: s for s in run_tracker(scenario(), range(7, 40))}
    assert snaps[10].heroes == {1: 2, 2: 2, 3: 2} and snaps[10].agreed
    assert snaps[23].heroes == {1: 3, 2: 2, 3: 2} and not snaps[23].agreed
    assert snaps[24].heroes == {1: 3, 2: 3, 3: 2} and not snaps[24].agreed
    assert snaps[26].heroes == {1: 3, 2: 3, 3: 3} and snaps[26].agreed


def test_the_agreement_episode_runs_from_the_first_change_to_the_first_agreed_cycle():
    snaps = run_tracker(scenario(), range(7, 40))
    episodes = [(s.cycle, s.episode_s) for s in snaps if s.episode_s is not None]
    assert episodes == [(26, pytest.approx(0.06))]


def test_a_switch_everyone_hears_at_once_is_an_instant_agreement():
    hears = scenario() + hears_of(1, 22, 3, STRONG, listeners=(3,))  # player 3 hears player 1 this time
    # Without the echo's lead (an agent that counts its own message when the others hear it).
    params = ObserverParams(own_lead_cycles=0)
    snaps = run_tracker(hears, range(7, 40), params)
    episodes = [(s.cycle, s.episode_s) for s in snaps if s.episode_s is not None]
    assert episodes == [(24, 0.0)]


def test_no_messages_no_beliefs_and_no_agreement():
    assert believed_heroes({}, 10) == {}
    snap = AgreementTracker(players=11).evaluate(10)
    assert snap.heroes == {} and not snap.agreed and snap.heroes_claimed == 0 and snap.role_conflicts == 0


def test_a_stoppage_ends_an_episode_unmeasured():
    tracker = AgreementTracker(players=11)
    reports = [r for r in (report_from_hear(h, CODEC, SCHEDULE) for h in scenario()) if r is not None]
    found = []
    for c in range(7, 40):
        for r in [r for r in reports if r.cycle <= c]:
            tracker.add(r)
            reports.remove(r)
        # The change (23) and the agreement (26) both fall into the stoppage.
        found.append(tracker.evaluate(c, play_on=not 22 <= c <= 26).episode_s)
    assert all(e is None for e in found)
    # The same change with the play running is measured (the control).
    assert [s.episode_s for s in run_tracker(scenario(), range(7, 40)) if s.episode_s is not None] == [
        pytest.approx(0.06)]


def test_old_messages_stop_counting():
    tracker = AgreementTracker(players=11, params=ObserverParams(max_report_age_s=0.2))
    for h in hears_of(2, 2, 2, WEAK):
        tracker.add(report_from_hear(h, CODEC, SCHEDULE))
    assert tracker.evaluate(10).heroes == {1: 2, 2: 2, 3: 2}
    assert tracker.evaluate(20).heroes == {1: None, 2: None, 3: None}


# --- claims and conflicts -------------------------------------------------------------------------------
def test_claims_count_the_own_entries_of_the_latest_messages():
    snap = run_tracker(scenario(), range(7, 12))[-1]
    assert snap.heroes_claimed == 2 and snap.role_conflicts == 1


def test_role_conflicts_are_the_claims_that_fit_no_formation():
    D, M, F, S, G, H, U = (Role.DEFENDER, Role.MIDFIELDER, Role.FORWARD, Role.SUPPORTER, Role.GOALIE, Role.HERO,
                           Role.UNKNOWN)
    defend = [G, H, S, D, D, D, D, M, M, M, F]  # 1 + 4-3-2 minus the forward the Hero leaves empty
    assert role_conflicts(dict(enumerate(defend, 1)), 11) == 0
    assert role_conflicts({1: G, 2: G}, 11) == 1
    assert role_conflicts({1: G, 2: H, 3: H, 4: H}, 11) == 2
    assert role_conflicts({1: G, 2: S, 3: S}, 11) == 1  # one supporter in every formation
    five_defenders = {u: D for u in range(2, 7)}
    assert role_conflicts(five_defenders, 11) == 1  # the defend formation has 4
    four_forwards_four_defenders = {**{u: D for u in range(2, 6)}, **{u: F for u in range(6, 10)}}
    assert role_conflicts(four_forwards_four_defenders, 11) == 2  # no formation has 4 of each: 4-3-2 or 2-3-4
    assert role_conflicts({u: U for u in range(1, 12)}, 11) == 0
    # 7 players: defend 1 + 2-2-1, attack 1 + 1-2-2.
    assert role_conflicts({2: F, 3: F}, 7) == 0 and role_conflicts({2: F, 3: F, 4: F}, 7) == 1
    with pytest.raises(ValueError, match="not a Role"):
        role_conflicts({2: 9}, 11)


# --- the service on a real router -------------------------------------------------------------------------
async def wait_until(predicate, what: str, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.02)


@pytest.mark.integration
async def test_the_service_publishes_agreement_only_on_its_own_keys(router, zenoh_session):
    observer = ObserverService(ObserverSettings(team=A, lag_cycles=2))
    published: list[tuple[str, bytes]] = []
    sub = zenoh_session.declare_subscriber(f"{keys.ROOT}/**", lambda s: published.append(
        (str(s.key_expr), s.payload.to_bytes())))
    stop = asyncio.Event()
    task = asyncio.create_task(
        run_services([observer], ZenohSettings(connect=[router]), stop=stop, install_signal_handlers=False)
    )

    play_on_from = [10**9]

    def clock(cycle: int) -> GameClock:
        mode = "PlayOn" if cycle >= play_on_from[0] else "BeforeKickOff"
        return GameClock(cycle=cycle, sim_time_s=cycle * 0.02, game_time_s=cycle * 0.02, play_mode=mode,
                         team_left=A)

    try:
        # Ready when it evaluates a cycle (both subscriptions are declared in one go).
        n = 0
        while observer.counters["cycles"] == 0:
            n += 1
            zenoh_session.put(keys.CLOCK, clock(n).encode())
            await asyncio.sleep(0.05)
            assert n < 400, "the observer never followed the clock"
        start = n + 1
        hears = scenario()
        # Cycles relative to `start`: shift the scenario so that cycle numbers keep the schedule.
        shift = ((start + 21) // 22) * 22
        # The first beliefs form before kick-off (not an episode); play starts before the switch.
        play_on_from[0] = shift + 10
        for cycle in range(shift, shift + 42):
            for h in hears:
                if h.cycle + shift == cycle:
                    msg = text(h.speaker_unum, h.cycle - 2 + shift, *(
                        (2, WEAK) if h.cycle < 20 else (3, STRONG)))
                    zenoh_session.put(keys.hear(A, h.listener.unum), Hear(
                        h.listener, cycle, A, 0.0, h.is_self, h.direction_deg, msg, h.speaker_unum).encode())
            await asyncio.sleep(0.01)  # the hears of a cycle before the clock that evaluates it
            zenoh_session.put(keys.CLOCK, clock(cycle).encode())
        await wait_until(lambda: observer.gauges.get("cycle") == shift + 39, "the last evaluated cycle")
        await wait_until(lambda: observer.counters["agreement_samples"] == 1, "the agreement episode")
        assert observer.gauges["agreement_median_s"] == pytest.approx(0.06)
        assert observer.counters["role_conflicts"] == 1  # one onset: the two Hero claims
        await wait_until(lambda: any(k == keys.observer_view(A) for k, _ in published), "a TeamAgreement")
        views = [decode(p, TeamAgreement) for k, p in published if k == keys.observer_view(A)]
        last = views[-1]
        assert last.hero_by_agent == {"1": 3, "2": 3, "3": 3} and last.agreed
        assert last.heroes_claimed == 2 and last.role_conflicts == 1 and last.agreement_s == pytest.approx(0.06)
        await wait_until(lambda: any(k == keys.team_status(A, "observer") for k, _ in published), "its status")
        # Nothing the agents read: only its view and its status.
        mine = {k for k, _ in published if not k.startswith(f"{keys.channel_root(A)}/hear/") and k != keys.CLOCK}
        assert mine == {keys.observer_view(A), keys.team_status(A, "observer")}
    finally:
        stop.set()
        await asyncio.wait_for(task, 10)
        sub.undeclare()
