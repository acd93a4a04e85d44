"""The team-wide observer: what the team has agreed on, reconstructed from its channel traffic alone.

One instance per team (``apollo3d service observer --team T``). It listens
to ``channel/hear/*`` of its team -- the ``Hear`` messages the channel
delivers to each listener, the listener's own echo included -- and publishes
each cycle a :class:`~shared.schemas.TeamAgreement` on
``apollo3d/<team>/team/observer`` plus counters and gauges on its team
status key. It publishes nothing an agent reads, so watching changes nothing.

What each agent believes
------------------------
Listener L's Hero in cycle t is what the voting profile's agent computes:
:func:`~services.coordinator.hero_vote.tally` of
:func:`~services.coordinator.hero_vote.votes_from_reports` over the latest
message of every sender L has heard by cycle t and not older than
``max_report_age_s`` (the tactician's limit), aged to t. A heard message's
age comes from its slot counter as in
:class:`~services.coordinator.team_channel.TeamChannelAgent`. L's own vote
is its echo: the agent counts its own message ``own_lead_cycles`` (1)
before the echo arrives (it hears the teammates after the channel's 2-cycle
delay, itself after the tactician's 1-cycle delivery), so the echo is
back-dated by that much. Not visible on the channel: an agent's unsent vote
before its first message, so the first turn of a game may look slower than
it was.

Claims and conflicts
--------------------
A player's *claim* is its own entry (``roles[sender - 1]``) in its latest
fresh message. ``heroes_claimed`` counts the HERO claims.
``role_conflicts`` (:func:`role_conflicts`) is the fewest claims that would
have to change for all claims to fit one formation: every Hero or goalie
claim beyond the first, plus, minimized over the formations of the team
size, the claims of a line role (supporter, defender, midfielder, forward)
beyond the slots that formation has of it. Two players claiming the same
slot show as one more claim on a line than it has slots.

Agreement episodes
------------------
The team *agrees* in cycle t when every listener believes in the same Hero
(not none). An episode starts in the first PlayOn cycle where some agent's
Hero differs from its Hero of the previous evaluated cycle and ends in the
first cycle the team agrees; its duration ``(t_agree - t_change) * cycle_s``
is one ``agreement_s`` sample (0 when all switch together). Only PlayOn
cycles count, as in the ground-truth figures.

Timing. Hears (one key per listener) and the clock travel on different keys
without an order between them, so the state of cycle ``c - lag_cycles`` is
evaluated on clock tick c, with the hears of that cycle delivered by then.

Status: counters ``hears``, ``foreign_hears`` (another team's listener),
``not_ours`` (opponents' messages, rejected decodes), ``cycles``,
``playon_cycles``, ``agreed_cycles``, ``multi_hero_claim_cycles``,
``role_conflicts`` (conflict onsets: increases of the conflict count),
``role_conflict_cycles``, ``agreement_episodes``, ``agreement_samples``;
gauges ``agreement_median_s``, ``agreement_p95_s``, ``agreement_max_s``,
``agreed_fraction``, ``heroes_claimed``, ``role_conflicts_now``, ``cycle``.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass
from typing import Iterable, Mapping

import numpy as np

from shared import keys
from shared.field import field_by_name
from shared.schemas import GameClock, Hear, TeamAgreement, TeamReport
from shared.service import Service
from shared.team_message import Rejection, Role, TeamCodec, counter_age
from shared.turn_taking import TurnSchedule

from services.coordinator.formation import FormationKind, FormationParams, slot_roles
from services.coordinator.hero_vote import VoteParams, tally, votes_from_reports

__all__ = [
    "ObserverParams",
    "report_from_hear",
    "role_conflicts",
    "believed_heroes",
    "AgreementTracker",
    "ObserverSettings",
    "ObserverService",
]

_UNIQUE_ROLES = (Role.HERO, Role.GOALIE)
_LINE_ROLES = (Role.SUPPORTER, Role.DEFENDER, Role.MIDFIELDER, Role.FORWARD)


@dataclass(frozen=True)
class ObserverParams:
    """The agents' parameters the observer must mirror (s, cycles)."""

    vote: VoteParams = VoteParams()
    formation: FormationParams = FormationParams()
    #: the tactician ignores messages older than this
    max_report_age_s: float = 1.0
    cycle_s: float = 0.02
    #: an agent counts its own message this many cycles before its echo arrives
    own_lead_cycles: int = 1

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_report_age_s) and self.max_report_age_s > 0.0):
            raise ValueError(f"max_report_age_s must be > 0 s, got {self.max_report_age_s}")
        if not (math.isfinite(self.cycle_s) and self.cycle_s > 0.0):
            raise ValueError(f"cycle_s must be > 0 s, got {self.cycle_s}")
        if self.own_lead_cycles < 0:
            raise ValueError(f"own_lead_cycles must be >= 0, got {self.own_lead_cycles}")


def report_from_hear(
    hear: Hear, codec: TeamCodec, schedule: TurnSchedule, params: ObserverParams = ObserverParams()
) -> TeamReport | None:
    """The report the listener of ``hear`` got, or None when it is not our team's valid message.

    Age: from the slot counter (module docstring). An echo (``is_self``) is
    back-dated by ``params.own_lead_cycles``: its ``cycle`` and ``age_s``
    are those of the moment the speaker started counting its own message.
    """
    if hear.team != hear.listener.team:
        return None
    decoded = codec.decode(hear.message)
    if isinstance(decoded, Rejection):
        return None
    if hear.speaker_unum is not None and hear.speaker_unum != decoded.sender:
        return None
    if hear.is_self != (decoded.sender == hear.listener.unum):
        return None  # an echo of someone else, or another agent using the listener's number
    now = schedule.slot_counter(hear.cycle)
    content_cycle = schedule.offset + (now - counter_age(decoded.slot_counter, now)) * schedule.cycles_per_slot
    cycle = hear.cycle - (params.own_lead_cycles if hear.is_self else 0)
    return TeamReport(
        listener=hear.listener,
        cycle=cycle,
        sender=decoded.sender,
        age_s=max(cycle - content_cycle, 0) * params.cycle_s,
        fallen=decoded.fallen,
        sees_ball=decoded.sees_ball,
        position_confident=decoded.position_confident,
        ball=decoded.ball,
        position=decoded.position,
        roles=[int(r) for r in decoded.roles],
        vote_hero=decoded.vote_hero,
        vote_weight=decoded.vote_weight,
        slot_counter=decoded.slot_counter,
    )


def role_conflicts(claims: Mapping[int, Role | int], players: int,
                   formation: FormationParams = FormationParams()) -> int:
    """The fewest of ``claims`` (unum -> own claimed role) that must change to fit one formation.

    Module docstring, "Claims and conflicts". ``UNKNOWN`` claims never conflict.
    """
    try:
        counts = {role: 0 for role in Role}
        for unum, code in claims.items():
            counts[Role(int(code))] += 1
    except ValueError as exc:
        raise ValueError(f"claims hold a code that is not a Role: {exc}") from None
    excess = sum(max(counts[r] - 1, 0) for r in _UNIQUE_ROLES)
    best_line_excess = min(
        sum(max(counts[r] - slots.count(r), 0) for r in _LINE_ROLES)
        for slots in (slot_roles(kind, players, formation) for kind in FormationKind)
    )
    return excess + best_line_excess


def _age_at(report: TeamReport, cycle: int, cycle_s: float) -> float:
    return report.age_s + (cycle - report.cycle) * cycle_s


def believed_heroes(
    heard: Mapping[int, Iterable[TeamReport]], cycle: int, params: ObserverParams = ObserverParams()
) -> dict[int, int | None]:
    """Per listener, the Hero it elects in ``cycle`` from the reports it has heard (module docstring).

    ``heard``: listener unum -> its reports (any number per sender; the
    youngest by ``cycle`` counts). Reports heard after ``cycle`` are ignored.
    """
    out: dict[int, int | None] = {}
    v = params.vote
    for listener, reports in heard.items():
        fresh = [
            r for r in reports
            if r.cycle <= cycle and _age_at(r, cycle, params.cycle_s) <= params.max_report_age_s
        ]
        ballot = votes_from_reports(fresh, cycle, params.cycle_s, v.moved_ball_sd_m)
        out[listener] = tally(ballot, v.half_life_s, v.max_age_s, v.tie_tolerance)
    return out


@dataclass(frozen=True)
class AgreementSnapshot:
    """One evaluated cycle: the beliefs, the claims' figures, and a finished episode's duration if any."""

    cycle: int
    heroes: dict[int, int | None]
    heroes_claimed: int
    role_conflicts: int
    agreed: bool
    #: the duration of an episode that ended in this cycle (s), else None
    episode_s: float | None


class AgreementTracker:
    """The observer's pure core: feed reports with :meth:`add`, evaluate cycles in order with :meth:`evaluate`.

    ``players``: team size for the formation check (the codec's roles
    field has one entry per player of the schedule).
    """

    def __init__(self, players: int, params: ObserverParams = ObserverParams()) -> None:
        if isinstance(players, bool) or not isinstance(players, int) or not 1 <= players <= 11:
            raise ValueError(f"players must be an int in 1..11, got {players!r}")
        self.players = players
        self.params = params
        # listener -> sender -> its latest report (the youngest content)
        self._heard: dict[int, dict[int, TeamReport]] = {}
        self._last_heroes: dict[int, int | None] | None = None
        self._episode_start: int | None = None
        self._last_cycle: int | None = None

    def add(self, report: TeamReport) -> None:
        """One report a listener got (e.g. from :func:`report_from_hear`)."""
        if not 1 <= report.sender <= self.players:
            return
        mine = self._heard.setdefault(report.listener.unum, {})
        held = mine.get(report.sender)
        if held is None or self._content_cycle(report) >= self._content_cycle(held):
            mine[report.sender] = report

    def _content_cycle(self, report: TeamReport) -> int:
        return report.cycle - round(report.age_s / self.params.cycle_s)

    def claims(self, cycle: int) -> dict[int, Role]:
        """Per sender, the role its own latest fresh message claims (any listener's copy)."""
        latest: dict[int, TeamReport] = {}
        for reports in self._heard.values():
            for sender, r in reports.items():
                if r.cycle > cycle or _age_at(r, cycle, self.params.cycle_s) > self.params.max_report_age_s:
                    continue
                held = latest.get(sender)
                if held is None or _age_at(r, cycle, self.params.cycle_s) < _age_at(held, cycle, self.params.cycle_s):
                    latest[sender] = r
        return {s: Role(r.roles[s - 1]) for s, r in sorted(latest.items()) if len(r.roles) >= s}

    def evaluate(self, cycle: int, play_on: bool = True) -> AgreementSnapshot:
        """The team's state in ``cycle`` (cycles must not go back; see module docstring for episodes)."""
        if self._last_cycle is not None and cycle < self._last_cycle:
            raise ValueError(f"cycle {cycle} is before the last evaluated one ({self._last_cycle}); reset() first")
        self._last_cycle = cycle
        heroes = believed_heroes({u: mine.values() for u, mine in self._heard.items()}, cycle, self.params)
        beliefs = set(heroes.values())
        agreed = len(beliefs) == 1 and None not in beliefs
        claims = self.claims(cycle)
        claimed = sum(1 for r in claims.values() if r == Role.HERO)
        conflicts = role_conflicts(claims, self.players, self.params.formation)
        episode_s = None
        if play_on:
            changed = self._last_heroes is not None and any(
                self._last_heroes.get(u) != h for u, h in heroes.items()
            )
            if changed and self._episode_start is None:
                self._episode_start = cycle
            if agreed and self._episode_start is not None:
                episode_s = (cycle - self._episode_start) * self.params.cycle_s
                self._episode_start = None
        else:
            self._episode_start = None  # a stoppage ends any episode unmeasured
        self._last_heroes = heroes
        return AgreementSnapshot(cycle, heroes, claimed, conflicts, agreed, episode_s)

    def reset(self) -> None:
        self._heard.clear()
        self._last_heroes = None
        self._episode_start = None
        self._last_cycle = None


# --- the service ----------------------------------------------------------------------------------
@dataclass
class ObserverSettings:
    """``players``: the team size the formations are made for (0: the field's, as the coordinator).
    ``schedule_players``: the turn schedule's (and codec's) size, 11 as every agent's.
    ``lag_cycles``: evaluate cycle ``c - lag_cycles`` on clock tick c."""

    team: str = "Apollo3D"
    field: str = "simspark"
    players: int = 0
    schedule_players: int = 11
    cycles_per_slot: int = 2
    slot_offset: int = 0
    lag_cycles: int = 2

    def __post_init__(self) -> None:
        keys.check_team_name(self.team)
        if self.lag_cycles < 0:
            raise ValueError(f"lag_cycles must be >= 0, not {self.lag_cycles}")
        TurnSchedule(self.schedule_players, self.cycles_per_slot, offset=self.slot_offset)


class ObserverService(Service):
    name = "observer"

    def __init__(self, settings: ObserverSettings, params: ObserverParams = ObserverParams()) -> None:
        super().__init__(settings.team, None)
        self.settings = settings
        self.params = params
        field = field_by_name(settings.field)
        self.schedule = TurnSchedule(settings.schedule_players, settings.cycles_per_slot, offset=settings.slot_offset)
        self.codec = TeamCodec(field, players=self.schedule.players)
        self.tracker = AgreementTracker(settings.players or field.players_per_team, params)
        self._pending: dict[int, list[TeamReport]] = {}
        self._modes: dict[int, str] = {}
        self._last_clock: int | None = None
        self._last_conflicts = 0
        self._last_episode_s: float | None = None
        self._samples: list[float] = []
        self._view_pub = None

    async def main(self) -> None:
        s = self.settings
        self._view_pub = self.publisher(keys.observer_view(s.team))
        self.subscribe(keys.hear_all(s.team), Hear, self._on_hear, maxsize=4096)
        self.subscribe(keys.CLOCK, GameClock, self._on_clock)
        await asyncio.Event().wait()  # everything happens in the handlers

    def _on_hear(self, hear: Hear) -> None:
        if hear.listener.team != self.settings.team:
            self.count("foreign_hears")
            return
        self.count("hears")
        report = report_from_hear(hear, self.codec, self.schedule, self.params)
        if report is None:
            self.count("not_ours")
            return
        self._pending.setdefault(report.cycle, []).append(report)

    def _on_clock(self, clock: GameClock) -> None:
        if self._last_clock is not None and clock.cycle <= self._last_clock:
            if clock.cycle == self._last_clock:
                return
            self.count("clock_resets")  # a new game: start over
            self.tracker.reset()
            self._pending = {k: v for k, v in self._pending.items() if k >= clock.cycle - self.settings.lag_cycles}
            self._modes.clear()
        self._last_clock = clock.cycle
        self._modes[clock.cycle] = clock.play_mode
        target = clock.cycle - self.settings.lag_cycles
        for k in sorted(k for k in self._pending if k <= target):
            for report in self._pending.pop(k):
                self.tracker.add(report)
        mode = self._modes.get(target)
        for k in [k for k in self._modes if k < target]:
            del self._modes[k]
        if mode is None:
            return  # not evaluated: the clock of that cycle was not seen
        self._publish(self.tracker.evaluate(target, mode == "PlayOn"), mode == "PlayOn")

    def _publish(self, snap: AgreementSnapshot, play_on: bool) -> None:
        self.count("cycles")
        if play_on:
            self.count("playon_cycles")
            self.count("agreed_cycles", int(snap.agreed))
            self.count("multi_hero_claim_cycles", int(snap.heroes_claimed > 1))
            self.count("role_conflict_cycles", int(snap.role_conflicts > 0))
            self.count("role_conflicts", max(snap.role_conflicts - self._last_conflicts, 0))
            if snap.episode_s is not None:
                self.count("agreement_episodes")
                self.count("agreement_samples")
                self._samples.append(snap.episode_s)
                self._last_episode_s = snap.episode_s
        self._last_conflicts = snap.role_conflicts if play_on else 0
        g = self.gauges
        g["cycle"] = float(snap.cycle)
        g["heroes_claimed"] = float(snap.heroes_claimed)
        g["role_conflicts_now"] = float(snap.role_conflicts)
        if self.counters["playon_cycles"]:
            g["agreed_fraction"] = self.counters["agreed_cycles"] / self.counters["playon_cycles"]
        if self._samples:
            g["agreement_median_s"] = float(np.median(self._samples))
            g["agreement_p95_s"] = float(np.percentile(self._samples, 95))
            g["agreement_max_s"] = float(max(self._samples))
        assert self._view_pub is not None
        self._view_pub.put(TeamAgreement(
            team=self.settings.team,
            cycle=snap.cycle,
            hero_by_agent={str(u): int(h or 0) for u, h in sorted(snap.heroes.items())},
            heroes_claimed=snap.heroes_claimed,
            role_conflicts=snap.role_conflicts,
            agreed=snap.agreed,
            agreement_s=self._last_episode_s,
        ))
