"""The channel emulator: one team's say/hear channel over Zenoh, following the game clock.

One instance per team (team-level keys: ``apollo3d/<team>/team/status/channel_emulator``).

Data path (``mode = "emulate"``, the embedded server, which carries no say)
-------------------------------------------------------------------------
- ``channel/say/<unum>`` (``Say``, ``cycle`` = the perception it answers):
  checked at once against the text rules
  (:func:`~services.channel_emulator.rules.check_say`); a refused say goes
  back to its sender on ``channel/rejected/<unum>`` (``SayRejected`` with
  the reason) and is counted (``rejected_<reason>``); an accepted one is
  queued for its cycle and republished at once on
  ``game/channel/<team>/said`` for the other team's emulator.
- ``game/channel/<opponent>/said``: the opponents' accepted says, queued too.
- ``game/clock`` tick c: the says of cycle ``c - delay_cycles`` (2) go
  through :class:`~services.channel_emulator.rules.ChannelRules` (own team's
  first by unum, then the opponents' by unum: the deploy connects agents by
  unum, so that is the server's processing order) and every listener gets its
  ``Hear(cycle=c)`` on ``channel/hear/<unum>``: its own echo, a teammate's
  message, an opponent's message, with the clock's game time.
- Positions for the range and the direction come from ``game/truth`` (the
  server's own knowledge; ``use_truth_positions``); without truth there is no
  range check and the direction is None.
- Listeners: the team's agents whose agent_io liveliness token is up, those
  the truth lists, and this cycle's speakers.

A say for a cycle already processed is late (``late_says``; the sender gets
``SayRejected(reason="late")``); one more than ``future_horizon_cycles``
ahead of the clock is refused (``future_says``, reason ``future_cycle``) so
that bad cycle numbers cannot fill memory.

``mode = "shadow"`` (a real server carries the messages and agent_io
publishes what it delivers on the hear keys): the same prediction, published
nowhere; it is compared with the ``Hear`` s that arrive for each cycle
``shadow_lag_cycles`` after it, and every difference is counted
(``shadow_mismatches``: ``shadow_missing`` predicted but not heard,
``shadow_unexpected`` heard but not predicted, ``shadow_direction`` same
message at another bearing) and logged (rate-limited). The parser quirks are
mimicked there (a ``'`` or a space cuts the say) as the real server does.
Without ``opponent`` the opponents' says are unknown: heard opponent
messages are then counted in ``shadow_unpredictable`` and not compared.

Status: counters ``offered``, ``carried``, ``delivered``, ``delivered_self``,
``delivered_opponents``, ``rejected_<reason>``, ``lost_to_capacity``,
``out_of_range``, ``late_says``, ``slots``, ``slots_used`` (definitions in
:mod:`services.channel_emulator.metrics`), ``opponent_says`` received,
``shadow_heard`` (hears received in shadow mode); gauges ``utilization``,
``aoi_median_s``, ``aoi_p95_s``, ``cycle`` (the last clock tick),
``truth_cycle`` (the latest truth: positions known), ``agents_alive``
(agent_io tokens seen).

Inputs on different keys carry no order between them (Zenoh orders the
samples of one key): a say is queued by its own cycle number and processed
``delay_cycles`` ticks later, which leaves that much time for it to arrive.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from dataclasses import dataclass, replace

from shared import keys
from shared.schemas import AgentId, GameClock, GroundTruth, Hear, Say, SayRejected
from shared.service import Publisher, Service
from shared.turn_taking import TurnSchedule

from services.channel_emulator.metrics import ChannelMetrics
from services.channel_emulator.rules import (
    DELIVERY_DELAY_CYCLES,
    HEARING_RANGE_M,
    MAX_SAY_LENGTH,
    ChannelRules,
    CycleOutcome,
    Listener,
    Utterance,
)

__all__ = ["MODES", "ChannelEmulatorSettings", "ChannelEmulatorService"]

MODES = ("emulate", "shadow")


@dataclass
class ChannelEmulatorSettings:
    """One team's channel emulator.

    ``opponent``: the other team's name (empty: no opponents' messages).
    ``players``, ``cycles_per_slot``, ``slot_offset``: the team's turn
    schedule, for the slot utilization. ``range_m``, ``max_length``,
    ``delay_cycles``: the server's rules. ``mode``: "emulate" or "shadow".
    """

    team: str = "Apollo3D"
    opponent: str = ""
    players: int = 11
    cycles_per_slot: int = 2
    slot_offset: int = 0
    range_m: float = HEARING_RANGE_M
    max_length: int = MAX_SAY_LENGTH
    delay_cycles: int = DELIVERY_DELAY_CYCLES
    use_truth_positions: bool = True
    mode: str = "emulate"
    shadow_lag_cycles: int = 10
    shadow_direction_tol_deg: float = 0.02
    future_horizon_cycles: int = 250

    def __post_init__(self) -> None:
        keys.check_team_name(self.team)
        if self.opponent:
            keys.check_team_name(self.opponent)
            if self.opponent == self.team:
                raise ValueError(f"opponent must differ from team, both are {self.team!r}")
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, not {self.mode!r}")
        for name in ("shadow_lag_cycles", "future_horizon_cycles"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, not {getattr(self, name)}")
        if not self.shadow_direction_tol_deg >= 0.0:
            raise ValueError(f"shadow_direction_tol_deg must be >= 0, not {self.shadow_direction_tol_deg}")
        # The schedule and the rules check the rest and raise ValueError with the reason.
        self.schedule()
        self.rules()

    def schedule(self) -> TurnSchedule:
        return TurnSchedule(self.players, self.cycles_per_slot, offset=self.slot_offset)

    def rules(self) -> ChannelRules:
        return ChannelRules(
            range_m=self.range_m,
            max_length=self.max_length,
            delay_cycles=self.delay_cycles,
            mimic_parser=self.mode == "shadow",
        )


class ChannelEmulatorService(Service):
    name = "channel_emulator"

    def __init__(self, settings: ChannelEmulatorSettings) -> None:
        super().__init__(settings.team, None)
        self.settings = settings
        self.rules = settings.rules()
        self.metrics = ChannelMetrics(settings.team, settings.schedule())
        self.counters = self.metrics.counters  # one store: the status reports the metrics' counters
        self._alive: set[int] = set()
        self._truth: GroundTruth | None = None
        self._clock: GameClock | None = None
        self._pending: dict[int, list[Say]] = {}
        self._pending_opponents: dict[int, list[Say]] = {}
        self._processed_through: int | None = None
        self._predicted: dict[int, list[Hear]] = {}
        self._observed: dict[int, list[Hear]] = {}
        self._compared_through: int | None = None
        self._hear_pubs: dict[int, Publisher] = {}
        self._rejected_pubs: dict[int, Publisher] = {}
        self._said_pub: Publisher | None = None

    # --- lifecycle ---------------------------------------------------------------------
    async def main(self) -> None:
        s = self.settings
        self._said_pub = self.publisher(keys.channel_said(s.team))
        self.subscribe(keys.say_all(s.team), Say, self._on_say)
        if s.opponent:
            self.subscribe(keys.channel_said(s.opponent), Say, self._on_opponent_say)
        if s.use_truth_positions:
            self.subscribe(keys.TRUTH, GroundTruth, self._on_truth)
        if s.mode == "shadow":
            self.subscribe(keys.hear_all(s.team), Hear, self._on_heard)
        self.subscribe(keys.CLOCK, GameClock, self._on_clock)
        alive = self._watch_agents()
        try:
            await asyncio.Event().wait()  # everything happens in the handlers
        finally:
            with contextlib.suppress(Exception):
                alive.undeclare()

    def _watch_agents(self):
        """Follow the team's agent_io liveliness tokens (history included) into ``_alive``."""
        import zenoh

        loop = self.loop
        assert loop is not None

        def on_sample(sample) -> None:  # on a Zenoh thread
            with contextlib.suppress(RuntimeError):  # the loop is closing
                loop.call_soon_threadsafe(
                    self._on_alive, str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT
                )

        key = keys.agent_alive_all(self.settings.team, "agent_io")
        return self.session.liveliness().declare_subscriber(key, on_sample, history=True)

    # --- inputs ----------------------------------------------------------------------------
    def _on_alive(self, key: str, up: bool) -> None:
        unum = keys.agent_unum(key)
        if unum is None:
            return
        if up:
            self._alive.add(unum)
        else:
            self._alive.discard(unum)
            self.metrics.forget(unum)
        self.gauges["agents_alive"] = float(len(self._alive))

    def _on_truth(self, truth: GroundTruth) -> None:
        self._truth = truth
        self.gauges["truth_cycle"] = float(truth.cycle)

    def _on_say(self, say: Say) -> None:
        s = self.settings
        if say.agent.team != s.team:
            self.count("foreign_says")
            return
        self.metrics.offered()
        if self._processed_through is not None and say.cycle <= self._processed_through:
            self.count("late_says")
            self._reject(say, "late", f"cycle {say.cycle} was processed (up to {self._processed_through})")
            return
        if self._clock is not None and say.cycle > self._clock.cycle + s.future_horizon_cycles:
            self.count("future_says")
            self._reject(say, "future_cycle", f"cycle {say.cycle}, the clock is at {self._clock.cycle}")
            return
        verdict = self.rules.check(say.message)
        if verdict.rejected:
            self.metrics.rejected(verdict.reason)
            self._reject(say, str(verdict.reason), verdict.detail)
            return
        if verdict.reason is not None:  # shadow mode: cut like the real server does
            self.count(f"altered_{verdict.reason}")
        carried = replace(say, message=verdict.carried)
        self._pending.setdefault(say.cycle, []).append(carried)
        assert self._said_pub is not None
        self._said_pub.put(carried)  # now, so the other team's emulator has it before the tick

    def _on_opponent_say(self, say: Say) -> None:
        if say.agent.team != self.settings.opponent:
            self.count("foreign_says")
            return
        self.count("opponent_says")
        if self._processed_through is not None and say.cycle <= self._processed_through:
            self.count("late_opponent_says")
            return
        if self._clock is not None and say.cycle > self._clock.cycle + self.settings.future_horizon_cycles:
            self.count("future_opponent_says")
            return
        self._pending_opponents.setdefault(say.cycle, []).append(say)

    def _on_heard(self, hear: Hear) -> None:
        """Shadow mode: what the real server delivered (via agent_io)."""
        if hear.listener.team != self.settings.team:
            self.count("foreign_hears")
            return
        self.count("shadow_heard")
        if self._compared_through is not None and hear.cycle <= self._compared_through:
            self.count("shadow_mismatches")
            self.count("shadow_late")
            self.errors.warning(
                "shadow:late", "a hear arrived after its cycle was compared",
                cycle=hear.cycle, listener=hear.listener.unum, message=hear.message,
            )
            return
        self._observed.setdefault(hear.cycle, []).append(hear)

    def _on_clock(self, clock: GameClock) -> None:
        s = self.settings
        if self._clock is not None and clock.cycle <= self._clock.cycle:
            if clock.cycle == self._clock.cycle:
                self.count("clock_repeats")
                return
            self._reset(clock)  # the clock went back: a new game or a restarted server
        self._clock = clock
        through = clock.cycle - s.delay_cycles
        due = sorted(k for k in {*self._pending, *self._pending_opponents} if k <= through)
        for k in due:
            if self.rules.last_cycle is not None and k <= self.rules.last_cycle:
                continue  # cannot happen: late says are refused on arrival
            self._process(k, clock)
        self._processed_through = through
        self.metrics.close_slots(through)
        self.metrics.sample_ages(clock.cycle, self._members())
        self.gauges.update(self.metrics.gauges())
        self.gauges["cycle"] = float(clock.cycle)
        if s.mode == "shadow":
            self._compare_through(clock.cycle - s.shadow_lag_cycles)

    # --- processing ----------------------------------------------------------------------------
    def _process(self, said_cycle: int, clock: GameClock) -> None:
        team = self.settings.team
        own = sorted(self._pending.pop(said_cycle, []), key=lambda say: say.agent.unum)
        theirs = sorted(self._pending_opponents.pop(said_cycle, []), key=lambda say: say.agent.unum)
        positions = self._positions()
        utterances = [
            Utterance(say.agent.team, say.agent.unum, say.message, positions.get((say.agent.team, say.agent.unum)))
            for say in own + theirs
        ]
        side = self._side()
        members = self._members() | {say.agent.unum for say in own}
        listeners = [Listener(team, unum, side, positions.get((team, unum))) for unum in sorted(members)]
        outcome = self.rules.step(said_cycle, utterances, listeners)
        self.metrics.record(outcome)
        self._deliver(outcome, side, clock)

    def _deliver(self, outcome: CycleOutcome, side: str, clock: GameClock) -> None:
        team = self.settings.team
        for d in outcome.deliveries:
            unum = d.listener[1]
            hear = Hear(
                listener=AgentId(team, unum, side),
                cycle=d.cycle,
                team=d.team,
                game_time_s=clock.game_time_s,
                is_self=d.is_self,
                direction_deg=d.direction_deg,
                message=d.message,
                speaker_unum=d.speaker,
            )
            if self.settings.mode == "emulate":
                pub = self._hear_pubs.get(unum)
                if pub is None:
                    pub = self._hear_pubs[unum] = self.publisher(keys.hear(team, unum))
                pub.put(hear)
            else:
                self._predicted.setdefault(d.cycle, []).append(hear)

    def _reject(self, say: Say, reason: str, detail: str) -> None:
        unum = say.agent.unum
        pub = self._rejected_pubs.get(unum)
        if pub is None:
            pub = self._rejected_pubs[unum] = self.publisher(keys.rejected(self.settings.team, unum))
        pub.put(SayRejected(agent=say.agent, cycle=say.cycle, message=say.message, reason=reason))
        self.errors.warning(
            f"rejected:{reason}", "say rejected", unum=unum, cycle=say.cycle, message=say.message, detail=detail
        )

    def _reset(self, clock: GameClock) -> None:
        self.count("clock_resets")
        self.log.info("clock went back: channel state reset", extra={"fields": {"cycle": clock.cycle}})
        self.rules = self.settings.rules()
        self.metrics.new_timeline()
        self._pending = {k: v for k, v in self._pending.items() if k >= clock.cycle - self.settings.delay_cycles}
        self._pending_opponents = {
            k: v for k, v in self._pending_opponents.items() if k >= clock.cycle - self.settings.delay_cycles
        }
        self._processed_through = None
        self._predicted.clear()
        self._observed.clear()
        self._compared_through = None

    # --- what the server knows -----------------------------------------------------------------
    def _positions(self) -> dict[tuple[str, int], tuple[float, float]]:
        """Every agent's (x, y) in the global frame from the latest truth; empty without truth."""
        if self._truth is None or not self.settings.use_truth_positions:
            return {}
        return {(a.team, a.unum): (a.x, a.y) for a in self._truth.agents}

    def _members(self) -> set[int]:
        """The team's agents the server perceives for: agent_io alive, or listed by the truth."""
        members = set(self._alive)
        if self._truth is not None:
            members |= {a.unum for a in self._truth.agents if a.team == self.settings.team}
        return members

    def _side(self) -> str:
        team = self.settings.team
        if self._truth is not None:
            for a in self._truth.agents:
                if a.team == team:
                    return a.side
        if self._clock is not None and self._clock.team_right == team:
            return "right"
        return "left"

    # --- shadow comparison ---------------------------------------------------------------------
    def _compare_through(self, cycle: int) -> None:
        for k in sorted(c for c in {*self._predicted, *self._observed} if c <= cycle):
            self._compare(k, self._predicted.pop(k, []), self._observed.pop(k, []))
        self._compared_through = cycle if self._compared_through is None else max(self._compared_through, cycle)

    def _compare(self, cycle: int, predicted: list[Hear], observed: list[Hear]) -> None:
        team = self.settings.team
        if not self.settings.opponent:
            unpredictable = [h for h in observed if h.team != team]
            if unpredictable:
                self.count("shadow_unpredictable", len(unpredictable))
            observed = [h for h in observed if h.team == team]
        tol = self.settings.shadow_direction_tol_deg

        def same_text(p: Hear, o: Hear) -> bool:
            return (p.listener.unum, p.team, p.is_self, p.message) == (o.listener.unum, o.team, o.is_self, o.message)

        def same_bearing(p: Hear, o: Hear) -> bool:
            if p.direction_deg is None or o.direction_deg is None:
                return True  # the emulator did not know the positions: text only
            diff = (p.direction_deg - o.direction_deg + 180.0) % 360.0 - 180.0
            return abs(diff) <= tol

        unmatched: list[Hear] = []
        for o in observed:
            i = next((i for i, p in enumerate(predicted) if same_text(p, o) and same_bearing(p, o)), None)
            if i is None:
                unmatched.append(o)
            else:
                del predicted[i]
                self.count("shadow_matches")
        for o in unmatched:
            i = next((i for i, p in enumerate(predicted) if same_text(p, o)), None)
            if i is not None:
                p = predicted.pop(i)
                self._mismatch("direction", cycle, o, predicted_deg=p.direction_deg, heard_deg=o.direction_deg)
            else:
                self._mismatch("unexpected", cycle, o)
        for p in predicted:
            self._mismatch("missing", cycle, p)

    def _mismatch(self, what: str, cycle: int, hear: Hear, **fields) -> None:
        self.count("shadow_mismatches")
        self.count(f"shadow_{what}")
        self.errors.warning(
            f"shadow:{what}", f"the server and the emulator differ: {what}",
            cycle=cycle, listener=hear.listener.unum, team=hear.team, is_self=hear.is_self,
            message=hear.message, **{k: (None if v is None or not math.isfinite(v) else v) for k, v in fields.items()},
        )
