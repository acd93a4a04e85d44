"""The agent's side of the team channel: what to say in its turn, and what the heard messages mean.

Pure (no Zenoh): the coordinator calls :meth:`TeamChannelAgent.compose` once
per percept and publishes the text as a ``Say``; it passes every ``Hear`` of
its key to :meth:`TeamChannelAgent.on_hear` and publishes the
``TeamReport`` s it returns on the agent's ``reports`` key.

Speaking: only in the agent's own slot of the :class:`TurnSchedule` (the
paper's turn order; 2 cycles per slot, 22 cycles per turn for 11 players),
with the slot counter of that cycle in bytes 19-20.

Hearing: our team's messages are decoded with the :class:`TeamCodec`; the
self echo, the opponents' messages and anything that does not decode are
counted in :attr:`TeamChannelAgent.rejections` (by reason) and dropped.

Two codecs, one interface (``codec``): ``"text"``, SimSpark's 20 printable
characters (:class:`~shared.team_message.TeamCodec`), and ``"compact"``,
rcssservermj's 10 bytes (:class:`~shared.team_message.CompactCodec`), which
travel as base64 text in ``Say``/``Hear`` (agent_io puts that text on the
wire as is). rcssservermj does not tell a listener which team spoke
(``Hear.team`` is empty): the compact codec's CRC, seeded with the team's
signature, is what tells our messages from the opponents'.

Age. A message carries the sender's slot counter S (mod 32), the slot of
the cycle whose perception it describes. Heard in cycle h, whose slot is
N = slot(h), its content is from cycle ``offset + (N - ((N - S) mod 32)) *
cycles_per_slot`` (the first cycle of slot S, the cycle its sender speaks in
when it keeps to the schedule), so ``age = (h - that cycle) * cycle_s``:
exact for a sender that keeps to its slots, and right while the true age is
below 32 slots (1.28 s at 2 cycles per slot; the channel's delay is 2
cycles). Positions are in the team frame (the sender's and ours).
"""

from __future__ import annotations

import base64
import binascii
import collections
import math
from typing import Sequence

from shared.field import FieldModel
from shared.schemas import AgentId, Hear, TeamReport
from shared.team_message import CompactCodec, Rejection, Role, TeamCodec, TeamMessage, counter_age
from shared.turn_taking import TurnSchedule

__all__ = ["TeamChannelAgent", "CODECS"]

#: the message formats of the team channel (module docstring)
CODECS = ("text", "compact")


class TeamChannelAgent:
    """One agent's team-channel logic (module docstring for the rules).

    ``field``: the field the team's codec covers. ``agent``: who we are.
    ``schedule``: the team's turn order (default: 11 players, 2 cycles per
    slot); the codec is built for ``schedule.players``. ``signature``: the
    team's two signature characters. ``confident_above``: the localizer
    confidence from which our own position is flagged "confident".
    ``cycle_s``: the server cycle (0.02 s on both servers). ``codec``:
    ``"text"`` (20 characters) or ``"compact"`` (10 bytes as base64 text).
    """

    def __init__(
        self,
        field: FieldModel,
        agent: AgentId,
        schedule: TurnSchedule | None = None,
        signature: str = "A3",
        confident_above: float = 0.5,
        cycle_s: float = 0.02,
        codec: str = "text",
    ) -> None:
        if codec not in CODECS:
            raise ValueError(f"codec must be one of {', '.join(CODECS)}, not {codec!r}")
        self.schedule = schedule or TurnSchedule()
        if not isinstance(agent, AgentId):
            raise TypeError(f"agent must be an AgentId, got {type(agent).__name__}")
        self.schedule.may_speak(agent.unum, 0)  # ValueError when the unum is not in the schedule
        if not (math.isfinite(cycle_s) and cycle_s > 0):
            raise ValueError(f"cycle_s must be a positive number of seconds, got {cycle_s!r}")
        self.agent = agent
        self.codec_name = codec
        self.codec: TeamCodec | CompactCodec = (
            TeamCodec(field, signature, players=self.schedule.players)
            if codec == "text"
            else CompactCodec(field, signature, players=self.schedule.players)
        )
        self.confident_above = float(confident_above)
        self.cycle_s = cycle_s
        #: heard messages that were not a teammate's report, by reason
        self.rejections: collections.Counter[str] = collections.Counter()
        self.sent = 0
        self.decoded = 0
        self._latest: dict[int, TeamReport] = {}
        self._content_cycle: dict[int, int] = {}

    # --- speaking ----------------------------------------------------------------------
    def compose(
        self,
        cycle: int,
        pose: tuple[float, float, float, float] | None,
        ball: tuple[float, float] | None,
        sees_ball: bool,
        fallen: bool,
        roles: Sequence[Role | int],
        vote_hero: int | None,
        vote_weight: float,
    ) -> str | None:
        """Our message for ``cycle`` when the slot starting there is ours, else None.

        The text is the 20 characters of the text codec, or the base64 of the
        compact codec's 10 bytes.

        ``pose``: our (x m, y m, theta rad, confidence 0..1) in the team
        frame, None when lost; ``ball``: (x, y) m in the team frame or None;
        ``roles``: one role per player 1..players; ``vote_hero`` /
        ``vote_weight``: our Hero vote (None / 0.0 for none). Invalid values
        raise ``ValueError`` (:class:`~shared.team_message.EncodeError`).
        """
        if not self.schedule.may_speak(self.agent.unum, cycle):
            return None
        text = self.encode(cycle, pose, ball, sees_ball, fallen, roles, vote_hero, vote_weight)
        self.sent += 1
        return text

    def encode(
        self,
        cycle: int,
        pose: tuple[float, float, float, float] | None,
        ball: tuple[float, float] | None,
        sees_ball: bool,
        fallen: bool,
        roles: Sequence[Role | int],
        vote_hero: int | None,
        vote_weight: float,
    ) -> str:
        """The message :meth:`compose` would send, whatever the slot (for tests and baselines)."""
        position = None
        confident = False
        if pose is not None:
            try:
                x, y, _theta, confidence = (float(v) for v in pose)
            except (TypeError, ValueError):
                raise ValueError(f"pose must be None or (x, y, theta, confidence), got {pose!r}") from None
            position = (x, y)
            confident = confidence >= self.confident_above
        message = TeamMessage(
            sender=self.agent.unum,
            fallen=bool(fallen),
            sees_ball=bool(sees_ball),
            position_confident=confident,
            ball=ball,
            position=position,
            roles=tuple(roles),
            vote_hero=vote_hero,
            vote_weight=vote_weight,
            slot_counter=self.schedule.slot_counter(cycle),
        )
        encoded = self.codec.encode(message)
        if isinstance(encoded, bytes):
            return base64.b64encode(encoded).decode("ascii")
        return encoded

    def decode_sent(self, text: str) -> TeamMessage | Rejection:
        """A message of ours as the teammates will decode it (quantized), from the text :meth:`compose` gave."""
        if isinstance(self.codec, CompactCodec):
            return self.codec.decode(base64.b64decode(text, validate=True))
        return self.codec.decode(text)

    # --- hearing -------------------------------------------------------------------------
    def on_hear(self, hear: Hear) -> TeamReport | None:
        """The teammate's report in ``hear``, or None (the reason counted in :attr:`rejections`)."""
        me = self.agent
        if hear.listener.team != me.team or hear.listener.unum != me.unum:
            return self._drop("not_for_me")
        if hear.is_self:
            return self._drop("self")
        if isinstance(self.codec, CompactCodec):
            # The server names no team (empty): the CRC tells ours from theirs.
            if hear.team not in ("", me.team):
                return self._drop("opponent")
            try:
                decoded = self.codec.decode(base64.b64decode(hear.message, validate=True))
            except (binascii.Error, ValueError):
                return self._drop("not_base64")
        elif hear.team != me.team:
            return self._drop("opponent")
        else:
            decoded = self.codec.decode(hear.message)
        if isinstance(decoded, Rejection):
            return self._drop(str(decoded.reason))
        if decoded.sender == me.unum:
            return self._drop("own_number")  # another agent uses our number: trust neither
        if hear.speaker_unum is not None and hear.speaker_unum != decoded.sender:
            return self._drop("sender_mismatch")
        content_cycle = self._content_cycle_of(decoded.slot_counter, hear.cycle)
        report = TeamReport(
            listener=me,
            cycle=hear.cycle,
            sender=decoded.sender,
            age_s=(hear.cycle - content_cycle) * self.cycle_s,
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
        self.decoded += 1
        if content_cycle >= self._content_cycle.get(decoded.sender, content_cycle):
            self._latest[decoded.sender] = report
            self._content_cycle[decoded.sender] = content_cycle
        return report

    def latest(self) -> dict[int, TeamReport]:
        """The freshest report per teammate (by sender unum)."""
        return dict(self._latest)

    def ages_s(self, cycle: int) -> dict[int, float]:
        """Per teammate, how old the content of its freshest report is at ``cycle`` (seconds)."""
        return {unum: (cycle - c) * self.cycle_s for unum, c in self._content_cycle.items()}

    # --- internals -----------------------------------------------------------------------------
    def _content_cycle_of(self, counter: int, heard_cycle: int) -> int:
        now = self.schedule.slot_counter(heard_cycle)
        sent_slot = now - counter_age(counter, now)
        return self.schedule.offset + sent_slot * self.schedule.cycles_per_slot

    def _drop(self, reason: str) -> None:
        self.rejections[reason] += 1
        return None
