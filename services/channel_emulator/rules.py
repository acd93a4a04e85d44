"""rcssserver3d's say/hear rules, cycle by cycle: what each listener hears, and what is lost.

Pure and deterministic: no clock, no Zenoh, no randomness. The channel
emulator service feeds it the says of one cycle at a time; the real-server
test (``tests/test_channel_rules.py``) feeds it the says recorded in
``hear.jsonl`` and gets, listener by listener and cycle by cycle, exactly what
the real server delivered.

The rules (rcssserver3d 0.7.3: ``SoccerRuleAspect::Broadcast``, ``AgentState``,
``HearPerceptor``; the project's SimSpark spec, section "Say and hear")
---------------------------------------------------------------------------
1. **Text.** A say is at most ``max_length`` = 20 characters; a longer one
   is dropped whole, without even the speaker's own echo. Allowed characters
   are 0x21..0x7E except ``(`` and ``)``. :func:`check_say` names why a say
   is not carried as sent (:class:`SayRejectReason`).
2. **Self echo.** The speaker always hears its own carried message as
   ``self`` (no capacity, no range); with two says in one cycle the echo is
   the last one.
3. **Capacity** (per listener, one bucket for its own team and a separate
   one for the opponents). Each bucket holds ``cap`` units, at most
   ``hear_max`` = 2, and starts full. A message reaching the listener needs
   ``cap >= hear_decay`` = 2 and then takes 2 units; otherwise it is lost for
   that listener (``lost_to_capacity``). Every perception of the listener
   (every cycle) gives ``hear_inc`` = 1 unit back, up to ``hear_max``, after
   the cycle's says were processed. So a listener that heard a teammate's
   message said in cycle k cannot hear one said in cycle k + 1 and can again
   in k + 2: a per-listener cool-down, not fixed two-cycle windows
   (``hear.jsonl`` tells the two apart: there, A2's say of cycle 15 is lost
   for A1 because A1 heard A2's say of cycle 14, and A2's say of cycle 16
   gets through).
4. **First processed wins.** Within a cycle the server processes says in
   its agents' order (the order they connected); the caller passes them in
   that order. In ``hear.jsonl`` A1 connected before A2: when both speak in
   one cycle, the opponent hears A1.
5. **Range.** Only listeners within ``range_m`` = 50 m of the speaker hear
   it, when both positions are known; with an unknown position there is no
   range check.
6. **Direction** = the bearing of the speaker from the listener in the
   LISTENER's team frame, in degrees, ``atan2(dy, dx)`` of
   ``speaker - listener`` (global frame; negated for a right-team listener),
   independent of the listener's heading, without noise. ``None`` when a
   position is unknown.
7. **Delivery.** A say answering perception k is heard in perception
   k + ``delay_cycles`` (2 in the sync-mode recording), in the order: the
   self echo, the teammate's message, the opponent's message.

Positions are (x, y) metres in the global frame (the left team's, as in
``GroundTruth``); the ground-plane distance is used for the range (the
server measures between body centres in 3D: the heights differ by
centimetres).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import Iterable, Sequence

import numpy as np

__all__ = [
    "CYCLE_S",
    "MAX_SAY_LENGTH",
    "HEARING_RANGE_M",
    "DELIVERY_DELAY_CYCLES",
    "SayRejectReason",
    "SayVerdict",
    "check_say",
    "Utterance",
    "Listener",
    "Delivery",
    "Loss",
    "CycleOutcome",
    "ChannelRules",
]

#: One server cycle (seconds).
CYCLE_S: float = 0.02
#: rcssserver3d's ``SayMsgSize``.
MAX_SAY_LENGTH: int = 20
#: rcssserver3d's ``AudioCutDist`` (metres).
HEARING_RANGE_M: float = 50.0
#: A say answering perception k is heard in perception k + 2 (sync mode, measured in hear.jsonl).
DELIVERY_DELAY_CYCLES: int = 2

_SIDES = ("left", "right")


class SayRejectReason(StrEnum):
    """Why a say is not carried as it was sent."""

    EMPTY = "empty"  # nothing to say (or nothing left after a cut)
    TOO_LONG = "too_long"  # more than max_length characters: dropped whole, no self echo
    BAD_CHARACTER = "bad_character"  # outside 0x20..0x7E, or '(' / ')': the say is dropped
    DOUBLE_QUOTE = "double_quote"  # '"': the server's parser swallows the rest of the packet
    QUOTE_CUT = "quote_cut"  # "'": the server carries the text before the quote only
    SPACE_CUT = "space_cut"  # ' ': the server carries the first word only


@dataclass(frozen=True, slots=True)
class SayVerdict:
    """What the server makes of one say: ``carried`` text (None: nothing, not even the echo).

    ``reason`` is None for a say carried exactly as sent. With
    ``mimic_parser`` a cut say is carried (``carried`` is the cut text) and
    ``reason`` says why it differs from what was sent.
    """

    carried: str | None
    reason: SayRejectReason | None = None
    detail: str = ""

    @property
    def rejected(self) -> bool:
        return self.carried is None


_CUTS = {"'": SayRejectReason.QUOTE_CUT, " ": SayRejectReason.SPACE_CUT}


def check_say(message: str, max_length: int = MAX_SAY_LENGTH, mimic_parser: bool = False) -> SayVerdict:
    """The server's verdict on one say's text (rule 1 of the module docstring).

    Checks, in this order: empty; a ``"`` anywhere (the real server loses the
    say and the rest of its packet); a character outside 0x20..0x7E or a
    parenthesis (dropped: ``a(b`` and ``é`` are, observed); a ``'`` or a space
    (the real server carries only the text before it: ``x'y`` arrives as
    ``x``, ``two words`` as ``two``); then the length of what is left.

    Cuts: by default (the emulator) a cut say is REJECTED with
    ``quote_cut`` / ``space_cut``: a truncated message is never what its
    sender meant, and the sender is told. With ``mimic_parser=True`` (the
    shadow of a real server) the cut text is carried, as the real server
    does, and the reason is kept. Non-``str`` input raises ``TypeError``.
    """
    if not isinstance(message, str):
        raise TypeError(f"a say is a str, got {type(message).__name__}")
    if not message:
        return SayVerdict(None, SayRejectReason.EMPTY, "empty say")
    quote = message.find('"')
    if quote >= 0:
        return SayVerdict(None, SayRejectReason.DOUBLE_QUOTE, f"'\"' at {quote + 1}: the packet is lost")
    for i, ch in enumerate(message):
        if not 0x20 <= ord(ch) <= 0x7E or ch in "()":
            return SayVerdict(None, SayRejectReason.BAD_CHARACTER, f"character {i + 1} is {ch!r}")
    carried, reason, detail = message, None, ""
    cuts = [(message.index(c), c) for c in _CUTS if c in message]
    if cuts:
        at, ch = min(cuts)
        reason = _CUTS[ch]
        detail = f"{ch!r} at {at + 1}: the server carries {message[:at]!r}"
        if not mimic_parser:
            return SayVerdict(None, reason, detail)
        carried = message[:at]
        if not carried:
            return SayVerdict(None, SayRejectReason.EMPTY, f"nothing before the {ch!r}")
    if len(carried) > max_length:
        return SayVerdict(
            None, SayRejectReason.TOO_LONG, f"{len(carried)} characters, at most {max_length}"
        )
    return SayVerdict(carried, reason, detail)


@dataclass(frozen=True, slots=True)
class Utterance:
    """One say as the server processes it: who, what, and where the speaker stands (global, m)."""

    team: str
    unum: int
    message: str
    position: tuple[float, float] | None = None


@dataclass(frozen=True, slots=True)
class Listener:
    """An agent the server perceives for: its team, number, side and position (global, m)."""

    team: str
    unum: int
    side: str = "left"
    position: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.side not in _SIDES:
            raise ValueError(f"listener side must be one of {_SIDES}, got {self.side!r}")

    @property
    def key(self) -> tuple[str, int]:
        return self.team, self.unum


@dataclass(frozen=True, slots=True)
class Delivery:
    """One ``(hear ...)``: ``listener`` hears ``message`` of ``speaker`` in perception ``cycle``.

    ``said_cycle`` is the cycle of the perception the say answered,
    ``team`` the speaker's team, ``direction_deg`` as in rule 6 (None for
    the self echo and for unknown positions).
    """

    listener: tuple[str, int]
    cycle: int
    said_cycle: int
    team: str
    speaker: int
    is_self: bool
    direction_deg: float | None
    message: str


@dataclass(frozen=True, slots=True)
class Loss:
    """A carried say that one listener does not hear: ``reason`` "capacity" or "range"."""

    utterance: Utterance
    listener: tuple[str, int]
    teammate: bool
    reason: str


@dataclass
class CycleOutcome:
    """Everything the server did with the says of cycle ``said_cycle``.

    ``carried``: the says the server broadcast (their ``message`` is the
    carried text), in processing order; ``rejected``: the others with their
    verdicts; ``altered``: carried says whose text differs from what was sent
    (``mimic_parser`` only); ``deliveries`` grouped per listener in the
    server's order (self, teammate, opponent); ``losses``: per listener, the
    carried says it does not hear and why.
    """

    said_cycle: int
    delivery_cycle: int
    carried: list[Utterance] = field(default_factory=list)
    rejected: list[tuple[Utterance, SayVerdict]] = field(default_factory=list)
    altered: list[tuple[Utterance, SayVerdict]] = field(default_factory=list)
    deliveries: list[Delivery] = field(default_factory=list)
    losses: list[Loss] = field(default_factory=list)

    def heard_by(self, listener: tuple[str, int]) -> list[Delivery]:
        return [d for d in self.deliveries if d.listener == listener]


@dataclass
class _Ears:
    """One listener's hearing state (``AgentState``): two capacity buckets and three mailboxes."""

    mate_cap: int
    opp_cap: int
    self_msg: tuple[Utterance, None] | None = None
    mate_msg: tuple[Utterance, float | None] | None = None
    opp_msg: tuple[Utterance, float | None] | None = None


class ChannelRules:
    """The server's say/hear state for a set of listeners (module docstring: rules 1-7).

    ``step(said_cycle, utterances, listeners)`` processes the says of one
    cycle, given in the server's processing order, and returns what every
    listener hears ``delay_cycles`` later. Cycles must increase; a gap
    (cycles without a ``step``) counts as silent cycles: every bucket regains
    ``hear_inc`` per missed cycle. A listener missing from a step's list is
    forgotten (a reconnecting agent starts with full buckets, as a new
    ``AgentState`` does); a speaker that is not among the listeners gets no
    echo and its say still reaches the listeners.

    ``mimic_parser`` carries cut says like the real server (see
    :func:`check_say`); the other parameters are rcssserver3d's defaults.
    """

    def __init__(
        self,
        range_m: float = HEARING_RANGE_M,
        max_length: int = MAX_SAY_LENGTH,
        delay_cycles: int = DELIVERY_DELAY_CYCLES,
        hear_max: int = 2,
        hear_inc: int = 1,
        hear_decay: int = 2,
        mimic_parser: bool = False,
    ) -> None:
        if not (math.isfinite(range_m) and range_m > 0.0):
            raise ValueError(f"range_m must be a positive number of metres, got {range_m!r}")
        for name, value, low in (
            ("max_length", max_length, 1),
            ("delay_cycles", delay_cycles, 0),
            ("hear_max", hear_max, 1),
            ("hear_inc", hear_inc, 1),
            ("hear_decay", hear_decay, 1),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{name} must be an int >= {low}, got {value!r}")
        if hear_decay > hear_max:
            raise ValueError(f"hear_decay ({hear_decay}) > hear_max ({hear_max}): nobody would ever hear")
        self.range_m = float(range_m)
        self.max_length = max_length
        self.delay_cycles = delay_cycles
        self.hear_max = hear_max
        self.hear_inc = hear_inc
        self.hear_decay = hear_decay
        self.mimic_parser = mimic_parser
        self._ears: dict[tuple[str, int], _Ears] = {}
        self._last_cycle: int | None = None

    @property
    def last_cycle(self) -> int | None:
        """The last ``said_cycle`` stepped, None before the first step."""
        return self._last_cycle

    def check(self, message: str) -> SayVerdict:
        """:func:`check_say` with this server's length limit and parser mode."""
        return check_say(message, self.max_length, self.mimic_parser)

    def step(
        self, said_cycle: int, utterances: Sequence[Utterance], listeners: Iterable[Listener]
    ) -> CycleOutcome:
        """Process the says answering perception ``said_cycle`` (in the server's order).

        Raises ``ValueError`` for a cycle not after the previous step's or a
        listener listed twice, ``TypeError`` for a non-int cycle.
        """
        if isinstance(said_cycle, bool) or not isinstance(said_cycle, (int, np.integer)):
            raise TypeError(f"said_cycle must be an int, got {said_cycle!r}")
        said_cycle = int(said_cycle)
        if self._last_cycle is not None and said_cycle <= self._last_cycle:
            raise ValueError(f"cycle {said_cycle} after cycle {self._last_cycle}: cycles must increase")
        listeners = list(listeners)
        if len({ls.key for ls in listeners}) != len(listeners):
            raise ValueError("a listener is listed twice")
        self._regain(said_cycle)
        self._ears = {ls.key: self._ears.get(ls.key) or self._fresh() for ls in listeners}
        self._last_cycle = said_cycle
        out = CycleOutcome(said_cycle, said_cycle + self.delay_cycles)

        for u in utterances:
            verdict = self.check(u.message)
            if verdict.rejected:
                out.rejected.append((u, verdict))
                continue
            if verdict.reason is not None:
                out.altered.append((u, verdict))
            out.carried.append(replace(u, message=verdict.carried))

        distance, bearing = _geometry(out.carried, listeners)
        for i, u in enumerate(out.carried):
            for j, ls in enumerate(listeners):
                ears = self._ears[ls.key]
                if ls.key == (u.team, u.unum):
                    ears.self_msg = (u, None)  # the echo: no capacity, no range; the last say wins
                    continue
                teammate = ls.team == u.team
                if distance[i, j] > self.range_m:  # NaN (unknown position) compares False
                    out.losses.append(Loss(u, ls.key, teammate, "range"))
                    continue
                direction = None if math.isnan(bearing[i, j]) else float(bearing[i, j])
                if not self._take(ears, teammate):
                    out.losses.append(Loss(u, ls.key, teammate, "capacity"))
                    continue
                previous = ears.mate_msg if teammate else ears.opp_msg
                if previous is not None:  # only when hear_decay <= hear_max / 2: the later one wins
                    out.losses.append(Loss(previous[0], ls.key, teammate, "capacity"))
                if teammate:
                    ears.mate_msg = (u, direction)
                else:
                    ears.opp_msg = (u, direction)

        # Each listener's perception: the buckets refill by one unit, then the mailboxes empty.
        for ls in listeners:
            ears = self._ears[ls.key]
            ears.mate_cap = min(self.hear_max, ears.mate_cap + self.hear_inc)
            ears.opp_cap = min(self.hear_max, ears.opp_cap + self.hear_inc)
            for slot, is_self in (("self_msg", True), ("mate_msg", False), ("opp_msg", False)):
                held = getattr(ears, slot)
                if held is None:
                    continue
                u, direction = held
                out.deliveries.append(
                    Delivery(ls.key, out.delivery_cycle, said_cycle, u.team, u.unum, is_self, direction, u.message)
                )
                setattr(ears, slot, None)
        return out

    # -- internals ----------------------------------------------------------------------
    def _fresh(self) -> _Ears:
        return _Ears(self.hear_max, self.hear_max)

    def _regain(self, said_cycle: int) -> None:
        """Silent cycles since the last step: each gives every bucket ``hear_inc`` back."""
        if self._last_cycle is None:
            return
        missed = said_cycle - self._last_cycle - 1
        if missed <= 0:
            return
        for ears in self._ears.values():
            ears.mate_cap = min(self.hear_max, ears.mate_cap + missed * self.hear_inc)
            ears.opp_cap = min(self.hear_max, ears.opp_cap + missed * self.hear_inc)

    def _take(self, ears: _Ears, teammate: bool) -> bool:
        """Spend ``hear_decay`` units of the right bucket if it holds them."""
        if teammate:
            if ears.mate_cap < self.hear_decay:
                return False
            ears.mate_cap -= self.hear_decay
        else:
            if ears.opp_cap < self.hear_decay:
                return False
            ears.opp_cap -= self.hear_decay
        return True


def _geometry(utterances: Sequence[Utterance], listeners: Sequence[Listener]) -> tuple[np.ndarray, np.ndarray]:
    """Distance (m) and bearing (deg, listener's team frame) of every speaker from every listener.

    Arrays of shape (speakers, listeners); NaN where a position is unknown.
    """
    s = np.array([u.position if u.position is not None else (np.nan, np.nan) for u in utterances], float)
    ls = np.array([li.position if li.position is not None else (np.nan, np.nan) for li in listeners], float)
    s = s.reshape(-1, 2)
    ls = ls.reshape(-1, 2)
    rel = s[:, None, :] - ls[None, :, :]  # speaker - listener, global frame
    flip = np.array([-1.0 if li.side == "right" else 1.0 for li in listeners])
    rel = rel * flip[None, :, None]  # into each listener's team frame
    distance = np.hypot(rel[..., 0], rel[..., 1])
    bearing = np.degrees(np.arctan2(rel[..., 1], rel[..., 0]))
    return distance, bearing
