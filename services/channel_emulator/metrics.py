"""What one team's channel carried: counters, slot utilization and age of information.

Pure: fed with :class:`~services.channel_emulator.rules.CycleOutcome` s, used
by the channel emulator service and by ``bench/channel.py`` so that both
report the same figures by the same definitions.

Definitions (all about ``team``: its speakers, its listeners)
-------------------------------------------------------------
- ``offered``: says the team's agents sent (every one, rejected or late included).
- ``carried``: says the server broadcast (passed the text rules).
- ``delivered``: (teammate message, listener) pairs heard, self echoes
  excluded: a message heard by 10 teammates counts 10. So
  ``delivered + lost_to_capacity + out_of_range = carried x (listeners - 1)``
  when every listener is present.
- ``delivered_self``, ``delivered_opponents``: the echoes; the opponents'
  messages our listeners heard (``lost_to_capacity_opponents`` and
  ``out_of_range_opponents`` the others).
- ``rejected_<reason>``: says refused (reason from
  :class:`~services.channel_emulator.rules.SayRejectReason`).
- Slots: time cut into the schedule's slots (``cycles_per_slot`` cycles,
  from its ``offset``); a slot *carried a message* when at least one
  teammate heard a message of ours said in it. ``utilization =
  slots_used / slots`` over the closed slots.
- Age of information: every sampled cycle c, for every listener L and
  every teammate S (both members of the team then), the age ``c - s`` of the
  freshest message of S that L heard, s the cycle whose perception it
  answered (its content's time). A pair with no message yet counts from the
  first cycle both were sampled together (L knew nothing of S then): so a
  teammate never heard ages with the game instead of leaving the statistic,
  which would flatter a channel that loses most messages. Stored as a histogram of
  whole cycles (bounded memory; ages above ``max_age_cycles`` count as that);
  the median and p95 are nearest-rank quantiles (the smallest age a with
  ``count(age <= a) >= q N``), reported in seconds.
"""

from __future__ import annotations

import collections
import math
from typing import Iterable

from shared.turn_taking import TurnSchedule

from services.channel_emulator.rules import CYCLE_S, CycleOutcome, SayRejectReason

__all__ = ["ChannelMetrics", "nearest_rank"]


def nearest_rank(histogram: dict[int, int], q: float) -> int | None:
    """The smallest key a with ``sum(count of keys <= a) >= q * total``; None when empty."""
    if not 0.0 <= q <= 1.0:
        raise ValueError(f"quantile must be in [0, 1], got {q}")
    total = sum(histogram.values())
    if total == 0:
        return None
    need = max(1, math.ceil(q * total))
    seen = 0
    for key in sorted(histogram):
        seen += histogram[key]
        if seen >= need:
            return key
    return max(histogram)  # pragma: no cover - unreachable: seen reaches total


class ChannelMetrics:
    """Counters, slots and age of information of ``team`` (module docstring for the definitions)."""

    def __init__(
        self,
        team: str,
        schedule: TurnSchedule | None = None,
        cycle_s: float = CYCLE_S,
        max_age_cycles: int = 60 * 50,
    ) -> None:
        if not (math.isfinite(cycle_s) and cycle_s > 0):
            raise ValueError(f"cycle_s must be a positive number of seconds, got {cycle_s!r}")
        if max_age_cycles < 1:
            raise ValueError(f"max_age_cycles must be >= 1, got {max_age_cycles}")
        self.team = team
        self.schedule = schedule or TurnSchedule()
        self.cycle_s = cycle_s
        self.max_age_cycles = max_age_cycles
        self.counters: collections.Counter[str] = collections.Counter()
        self.ages: collections.Counter[int] = collections.Counter()  # age in cycles -> samples
        #: (listener unum, speaker unum) -> said cycle of the freshest message heard
        self.freshest: dict[tuple[int, int], int] = {}
        #: (listener, speaker) -> first sampled cycle, for pairs with no message yet
        self._since: dict[tuple[int, int], int] = {}
        self._used_slots: set[int] = set()
        self._next_slot: int | None = None

    # -- events -----------------------------------------------------------------------
    def offered(self, n: int = 1) -> None:
        self.counters["offered"] += n

    def rejected(self, reason: SayRejectReason | str) -> None:
        self.counters[f"rejected_{reason}"] += 1

    def record(self, outcome: CycleOutcome) -> None:
        """Count what the server did with one cycle's says, as far as ``team`` is concerned."""
        team = self.team
        for u, verdict in outcome.rejected:
            if u.team == team:
                self.rejected(verdict.reason)
        for u, verdict in outcome.altered:
            if u.team == team:
                self.counters[f"altered_{verdict.reason}"] += 1
        self.counters["carried"] += sum(1 for u in outcome.carried if u.team == team)
        for d in outcome.deliveries:
            listener_team, listener = d.listener
            if listener_team != team:
                continue
            if d.is_self:
                self.counters["delivered_self"] += 1
            elif d.team == team:
                self.counters["delivered"] += 1
                pair = (listener, d.speaker)
                self.freshest[pair] = max(self.freshest.get(pair, d.said_cycle), d.said_cycle)
                self._used_slots.add(self.schedule.slot_counter(d.said_cycle))
            else:
                self.counters["delivered_opponents"] += 1
        for loss in outcome.losses:
            if loss.listener[0] != team:
                continue
            what = "lost_to_capacity" if loss.reason == "capacity" else "out_of_range"
            self.counters[what if loss.utterance.team == team else f"{what}_opponents"] += 1

    def close_slots(self, processed_through: int) -> None:
        """Every said cycle up to ``processed_through`` is processed: count the slots that ended.

        The first call opens the slot holding ``processed_through`` (a first
        slot may be partial); later calls close every slot whose last cycle is
        ``<= processed_through``.
        """
        complete_through = self.schedule.slot_counter(processed_through + 1) - 1
        if self._next_slot is None:
            self._next_slot = self.schedule.slot_counter(processed_through)
        if complete_through < self._next_slot:
            return
        closed = complete_through - self._next_slot + 1
        used = sum(1 for s in self._used_slots if self._next_slot <= s <= complete_through)
        self.counters["slots"] += closed
        self.counters["slots_used"] += used
        self._used_slots = {s for s in self._used_slots if s > complete_through}
        self._next_slot = complete_through + 1

    def sample_ages(self, cycle: int, members: Iterable[int]) -> None:
        """One age-of-information sample per (listener, teammate) pair of ``members`` at ``cycle``."""
        members = sorted(set(members))
        for listener in members:
            for speaker in members:
                if speaker == listener:
                    continue
                pair = (listener, speaker)
                said = self.freshest.get(pair)
                if said is None:
                    said = self._since.setdefault(pair, cycle)
                self.ages[min(max(cycle - said, 0), self.max_age_cycles)] += 1

    def forget(self, unum: int) -> None:
        """A listener left: its reports go with it (a reconnecting agent starts blind)."""
        self.freshest = {pair: s for pair, s in self.freshest.items() if pair[0] != unum}
        self._since = {pair: s for pair, s in self._since.items() if pair[0] != unum}

    def new_timeline(self) -> None:
        """The clock went back (a new game): who heard whom and the open slots start over.

        The counters and the age histogram go on accumulating.
        """
        self.freshest.clear()
        self._since.clear()
        self._used_slots.clear()
        self._next_slot = None

    # -- figures ----------------------------------------------------------------------------
    @property
    def utilization(self) -> float:
        slots = self.counters["slots"]
        return self.counters["slots_used"] / slots if slots else 0.0

    def age_quantile_s(self, q: float) -> float | None:
        cycles = nearest_rank(self.ages, q)
        return None if cycles is None else round(cycles * self.cycle_s, 9)

    def rejected_by_reason(self) -> dict[str, int]:
        prefix = "rejected_"
        return {k[len(prefix):]: v for k, v in sorted(self.counters.items()) if k.startswith(prefix)}

    def gauges(self) -> dict[str, float]:
        """``utilization``, and ``aoi_median_s`` / ``aoi_p95_s`` once there is an age sample."""
        out = {"utilization": self.utilization}
        median = self.age_quantile_s(0.5)
        if median is not None:
            out["aoi_median_s"] = median
            out["aoi_p95_s"] = self.age_quantile_s(0.95)
        return out
