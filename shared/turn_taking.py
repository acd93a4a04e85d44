"""Who may speak on the team channel in which cycle: the paper's fixed turn order.

SimSpark lets a listener hear at most one message of its own team every two
cycles (the first the server processes wins), so Apollo3D's agents take turns
"according to their own number order" (paper, Section 3). Time is cut into
slots of ``cycles_per_slot`` cycles; slot ``s`` (counted from cycle
``offset``) belongs to player ``order[s mod players]`` and that player speaks
on the slot's FIRST cycle only::

    slot(cycle)    = floor((cycle - offset) / cycles_per_slot)
    speaker(cycle) = order[slot(cycle) mod players]   if (cycle - offset) mod cycles_per_slot == 0
                     None                              otherwise

With the defaults (11 players, 2 cycles per slot, order 1..11, offset 0) this
is the spec's ``cycle % 22 == 2 * (unum - 1)``: every player speaks once per
period of 22 cycles (0.44 s at 20 ms per cycle), and no two messages arrive
in the same two-cycle window. SimSpark needs ``cycles_per_slot >= 2`` for
every message to reach every listener; 1 is allowed for servers with a
different capacity.

Absent agents: their slots stay EMPTY. The schedule is a pure function of the
cycle number that every agent computes alone, so all agents agree on it
without talking. A "borrow the absent player's slot" policy would need the
agents to agree on who is absent, which they can only guess from silence; two
agents guessing differently would speak in the same window and the server
would deliver only one of the two messages to each listener. An empty slot
costs 1/players of the channel; a collision costs messages nobody knows were
lost. A team that knows it plays with fewer agents builds the schedule with
those (``players`` and ``order``).

Cycles are the server's cycle numbers (ints, 20 ms each on SimSpark); any
int is accepted (the schedule is periodic, floor division extends it below
``offset``).
"""

from __future__ import annotations

import operator
from typing import Sequence

__all__ = ["TurnSchedule"]


def _int(value: object, name: str, error: type[Exception] = TypeError) -> int:
    """``value`` as an int (numpy ints too); ``error`` for bools, floats and the rest."""
    if isinstance(value, bool):
        raise error(f"{name} must be an int, got {value!r}")
    try:
        return operator.index(value)  # type: ignore[arg-type]
    except TypeError:
        raise error(f"{name} must be an int, got {value!r}") from None


class TurnSchedule:
    """The speaking schedule of one team (see the module docstring for the math).

    ``players``: team size (>= 1). ``cycles_per_slot``: cycles between two
    speakers (>= 1; 2 on SimSpark). ``order``: the unums in speaking order, a
    permutation of 1..players (default 1, 2, ..., players). ``offset``: the
    cycle where slot 0 (of ``order[0]``) starts.
    An invalid configuration raises ``ValueError``; a non-int cycle or unum
    given to a method raises ``TypeError``, an unum outside the team ``ValueError``.
    """

    def __init__(
        self,
        players: int = 11,
        cycles_per_slot: int = 2,
        order: Sequence[int] | None = None,
        offset: int = 0,
    ) -> None:
        players = _int(players, "players", ValueError)
        cycles_per_slot = _int(cycles_per_slot, "cycles_per_slot", ValueError)
        offset = _int(offset, "offset", ValueError)
        if players < 1:
            raise ValueError(f"players must be >= 1, got {players}")
        if cycles_per_slot < 1:
            raise ValueError(f"cycles_per_slot must be >= 1, got {cycles_per_slot}")
        if order is None:
            order_t = tuple(range(1, players + 1))
        else:
            order_t = tuple(_int(u, "order entry", ValueError) for u in order)
            if sorted(order_t) != list(range(1, players + 1)):
                raise ValueError(
                    f"order must list each unum 1..{players} exactly once, got {list(order_t)}"
                )
        self.players = players
        self.cycles_per_slot = cycles_per_slot
        self.order: tuple[int, ...] = order_t
        self.offset = offset
        self._position = {unum: i for i, unum in enumerate(order_t)}

    def __repr__(self) -> str:
        return (
            f"TurnSchedule(players={self.players}, cycles_per_slot={self.cycles_per_slot}, "
            f"order={list(self.order)}, offset={self.offset})"
        )

    @property
    def period_cycles(self) -> int:
        """Cycles until the schedule repeats: players * cycles_per_slot (22 at the defaults)."""
        return self.players * self.cycles_per_slot

    def slot_counter(self, cycle: int) -> int:
        """The index of the slot holding ``cycle``: floor((cycle - offset) / cycles_per_slot).

        Unbounded (the codec sends it modulo 32); ``order[slot_counter(c) %
        players]`` owns the slot.
        """
        return (_int(cycle, "cycle") - self.offset) // self.cycles_per_slot

    def speaker(self, cycle: int) -> int | None:
        """The unum that speaks in ``cycle``, or None when ``cycle`` is not the first of a slot."""
        slot, phase = divmod(_int(cycle, "cycle") - self.offset, self.cycles_per_slot)
        if phase:
            return None
        return self.order[slot % self.players]

    def may_speak(self, unum: int, cycle: int) -> bool:
        """True when ``unum`` owns the slot that starts at ``cycle``."""
        self._slot_position(unum)
        return self.speaker(cycle) == unum

    def next_slot(self, unum: int, cycle: int) -> int:
        """The first cycle >= ``cycle`` where ``unum`` may speak."""
        position = self._slot_position(unum)
        first = self.offset + position * self.cycles_per_slot  # unum's first cycle in period 0
        periods = -((first - _int(cycle, "cycle")) // self.period_cycles)  # ceil((cycle - first) / period)
        return first + periods * self.period_cycles

    def _slot_position(self, unum: int) -> int:
        unum = _int(unum, "unum")
        try:
            return self._position[unum]
        except KeyError:
            raise ValueError(f"unum {unum} is not in this schedule (players 1..{self.players})") from None
