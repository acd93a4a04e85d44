"""The team channel's message: the Apollo3D paper's 20-character layout, and a 10-byte profile.

The paper (Section 3, Figure 2) lets every agent say, in its own turn, a
20-character ASCII message built from the 83 characters ``'*'`` (0x2A) to
``'~'`` (0x7E) without ``';'`` and ``'\\'``. SimSpark allows 0x21..0x7E except
``(`` and ``)``; ``'``, ``"``, ``\\`` and a leading ``;`` break some parsers.
The alphabet starts above ``'`` and the parentheses, so dropping ``;`` and
``\\`` leaves exactly 83 safe characters. Every character is one base-83 digit
(its index in :data:`ALPHABET`); multi-character fields are big-endian (most
significant digit first).

Layout of :class:`TeamCodec` (bytes numbered 1..20 as in the paper)
-------------------------------------------------------------------
====== ======================= ===============================================
bytes  field                   value
====== ======================= ===============================================
1-2    team signature          two fixed characters (default ``"A3"``)
3      sender                  digit = the sender's player number, 1..players
4-5    flags + check           F = flags + 32 * check,  flags in 0..31,
                               check in 0..210 (see "Check" below)
6-7    ball x cell             0..4999 (83**2 = 6889 >= 5000)
8-9    ball y cell             0..4999
10-11  own x cell              0..4999
12-13  own y cell              0..4999
14-18  roles                   R = sum(role[k] * 7**(k-1), k = 1..players),
                               R < 7**players  (7**11 = 1.98e9 < 83**5 = 3.94e9)
19-20  vote + slot counter     V = (hero * 16 + weight_level) * 32 + counter,
                               V < 12 * 16 * 32 = 6144
====== ======================= ===============================================

Flags (bits of F mod 32): bit 0 fallen, bit 1 sees the ball (in view this
cycle), bit 2 ball estimate valid, bit 3 own position valid, bit 4 own position
confident (the localizer trusts it). "Sees the ball" implies "ball valid" and
"position confident" implies "position valid"; the other combinations are
rejected. When the ball (position) is not valid its four digits must be
``"****"`` (all zero).

Positions are the cell indices of a 5000 x 5000 grid over the field grown by a
margin ``m`` (default :attr:`FieldModel.margin`, 2 m): x in
``[-L/2 - m, L/2 + m]``, y in ``[-W/2 - m, W/2 + m]``, from the
:class:`~shared.field.FieldModel` given to the codec. They are in the
SENDER's team frame (own goal at negative x), which is every teammate's frame
too. Decoding gives the cell centre, so the quantization error is at most half
a cell per axis: on SimSpark (30 x 20 m, m = 2) a cell is 34/5000 = 6.8 mm by
24/5000 = 4.8 mm, the error at most 3.4 mm in x and 2.4 mm in y. Positions
beyond the grid are clamped to its edge cells: the margin holds a ball or a
player a little outside the lines; anything farther is sent at the edge.

Roles: one :class:`Role` code (0..6) per player, player 1 the least
significant base-7 digit. A sender's role assignment has at most one Hero and
at most one goalie; more is rejected.

Vote (bytes 19-20): ``hero`` is the sender's chosen Hero (0 = no vote,
1..players), ``weight_level`` the vote weight quantized to 16 levels (decoded
as the level centre ``(level + 0.5) / 16``, so always in (0, 1) as the paper
asks; error <= 1/32), and must be 0 when there is no vote; ``counter`` is the
slot counter modulo :data:`SLOT_COUNTER_MODULUS` = 32 (a freshness stamp: at
2 cycles per slot it wraps every 64 cycles = 1.28 s, three turns of an
11-player team).

Check (bytes 4-5)
-----------------
The 18 bytes outside 4-5 and the five flag bits carry their own weighted sum
``check = sum(w_i * v_i) mod 211`` with weights 1..18 in byte order and 19 for
the flags. 211 is prime and larger than every digit difference and weight, so
any single changed character outside bytes 4-5 and any swap of two different
characters there changes the check. It takes nothing from the paper's
layout: five flags use 32 of the 6889 values of bytes 4-5 and the check fills
the rest (211 * 32 = 6752 <= 6889). The trade-off is that each further flag
bit halves the check's range (six flags would leave a check mod 107). The
server does not corrupt messages; what the check guards against is other
messages that happen to carry our signature (another team, an old codec,
noise) — together with the unused code space (sender 11 of 83 values, flag
combinations 18 of 32, positions 5000 of 6889 per axis, roles 7**11 of 83**5
and at most one Hero and one goalie, vote 6144 of 6889) it makes a random
string carrying our signature pass with a probability of about 1/211 of 1e-3,
i.e. ~5e-6 (``bench/channel_codec.py``, 10**6 seeded strings: 920 passed the
structural tests, 8 the check too), and a random alphabet string (signature
1/6889 on top) with about 7e-10.

Decoding checks, in this order: length, characters, signature, sender,
flags, ranges (positions, fillers, roles, vote), check. It returns a
:class:`TeamMessage` only for a string that ``encode`` can produce, and
``encode(decode(s)) == s`` for every accepted string; anything else gives a
:class:`Rejection` with a :class:`RejectReason`, never an exception.

:class:`CompactCodec` is the rcssservermj profile (10 bytes, any values): see
its docstring.
"""

from __future__ import annotations

import hashlib
import math
import operator
from dataclasses import dataclass, replace
from enum import IntEnum, StrEnum
from typing import Sequence

from shared.field import FieldModel

__all__ = [
    "team_signature",
    "ALPHABET",
    "BASE",
    "MESSAGE_LENGTH",
    "GRID_CELLS",
    "WEIGHT_LEVELS",
    "SLOT_COUNTER_MODULUS",
    "COMPACT_LENGTH",
    "COMPACT_GRID_CELLS",
    "COMPACT_WEIGHT_LEVELS",
    "MAX_PLAYERS",
    "Role",
    "TeamMessage",
    "EncodeError",
    "RejectReason",
    "Rejection",
    "GridAxis",
    "TeamCodec",
    "CompactCodec",
    "crc8",
    "counter_age",
]

#: The 83 characters of the paper: '*' (0x2A) .. '~' (0x7E) without ';' and '\\'.
ALPHABET: str = "".join(chr(c) for c in range(0x2A, 0x7F) if chr(c) not in ";\\")
BASE: int = len(ALPHABET)
MESSAGE_LENGTH: int = 20
#: Cells per axis of the paper's position grid.
GRID_CELLS: int = 5000
#: Levels of the Hero vote weight (bytes 19-20).
WEIGHT_LEVELS: int = 16
#: The slot counter travels modulo this (both codecs).
SLOT_COUNTER_MODULUS: int = 32
#: Team size the layouts can carry (roles: 7**11 < 83**5 < 7**12).
MAX_PLAYERS: int = 11

COMPACT_LENGTH: int = 10
COMPACT_GRID_CELLS: int = 4096
COMPACT_WEIGHT_LEVELS: int = 8

assert BASE == 83

_DIGIT: dict[str, int] = {ch: i for i, ch in enumerate(ALPHABET)}

# Flag bits (both codecs).
_FALLEN = 1 << 0
_SEES_BALL = 1 << 1
_BALL_VALID = 1 << 2
_POSITION_VALID = 1 << 3
_POSITION_CONFIDENT = 1 << 4
_FLAG_SPACE = 32

# Check of the text codec.
_CHECK_PRIME = 211
_CHECKED_BYTES = (0, 1, 2) + tuple(range(5, MESSAGE_LENGTH))  # 0-based, all but bytes 4-5
_FLAG_WEIGHT = len(_CHECKED_BYTES) + 1
assert _FLAG_SPACE * _CHECK_PRIME <= BASE * BASE

# Hero codes 0..11 are laid out whatever the team size; codes > players are rejected.
_HERO_CODES = MAX_PLAYERS + 1
_VOTE_SPACE = _HERO_CODES * WEIGHT_LEVELS * SLOT_COUNTER_MODULUS
assert _VOTE_SPACE <= BASE * BASE
assert GRID_CELLS <= BASE * BASE


class Role(IntEnum):
    """A player's role as one sender perceives it (7 codes: the roles field holds 7**11 values).

    ``HERO`` is the dribbler (the player on the ball, Section 4 of the paper),
    ``GOALIE`` player 1 by the rules, ``DEFENDER`` / ``MIDFIELDER`` /
    ``FORWARD`` the formation positions, ``SUPPORTER`` a player placed to
    assist the Hero's attack, ``UNKNOWN`` no opinion (e.g. a teammate not
    heard of for a long time).
    """

    UNKNOWN = 0
    HERO = 1
    GOALIE = 2
    DEFENDER = 3
    MIDFIELDER = 4
    FORWARD = 5
    SUPPORTER = 6


_ROLE_CODES = len(Role)
_ROLE_SPACE = {n: _ROLE_CODES**n for n in range(MAX_PLAYERS + 1)}
assert _ROLE_SPACE[MAX_PLAYERS] <= BASE**5


@dataclass(frozen=True)
class TeamMessage:
    """What one agent tells its teammates in its turn.

    Positions are (x, y) metres in the sender's team frame (own goal at
    negative x), ``None`` when the sender has no estimate. ``sees_ball`` needs
    a ``ball``, ``position_confident`` a ``position``. ``roles[k]`` is player
    ``k + 1``'s role (one entry per player of the team). ``vote_hero`` is the
    unum the sender votes for as Hero (``None``: no vote, then
    ``vote_weight`` must be 0), ``vote_weight`` the vote's weight in [0, 1].
    ``slot_counter`` is the sender's slot counter (:meth:`TurnSchedule.slot_counter
    <shared.turn_taking.TurnSchedule.slot_counter>`); it travels modulo
    :data:`SLOT_COUNTER_MODULUS`, so a decoded message holds 0..31.
    """

    sender: int
    fallen: bool = False
    sees_ball: bool = False
    position_confident: bool = False
    ball: tuple[float, float] | None = None
    position: tuple[float, float] | None = None
    roles: tuple[Role, ...] = (Role.UNKNOWN,) * MAX_PLAYERS
    vote_hero: int | None = None
    vote_weight: float = 0.0
    slot_counter: int = 0

    @property
    def ball_valid(self) -> bool:
        return self.ball is not None

    @property
    def position_valid(self) -> bool:
        return self.position is not None


class EncodeError(ValueError):
    """A :class:`TeamMessage` holds a value the codec cannot carry; the text says which and why."""


class RejectReason(StrEnum):
    """Why a received message is not a valid message of our team."""

    WRONG_LENGTH = "wrong_length"
    BAD_CHARACTER = "bad_character"  # a character outside ALPHABET (text codec only)
    WRONG_SIGNATURE = "wrong_signature"  # text codec only; the compact codec folds it into its CRC
    BAD_SENDER = "bad_sender"
    BAD_FLAGS = "bad_flags"
    OUT_OF_RANGE = "out_of_range"  # a grid cell >= 5000 (text codec only: 12 bits are all cells)
    BAD_FILLER = "bad_filler"  # digits of an absent ball / position are not zero
    BAD_ROLES = "bad_roles"
    BAD_VOTE = "bad_vote"
    BAD_CHECKSUM = "bad_checksum"


@dataclass(frozen=True, slots=True)
class Rejection:
    """A received message the codec refused: ``reason`` for counting, ``detail`` for a human."""

    reason: RejectReason
    detail: str


@dataclass(frozen=True, slots=True)
class GridAxis:
    """``cells`` equal cells over ``[lo, hi]`` metres; a value maps to its cell, a cell to its centre.

    ``index(v) = clamp(floor((v - lo) / cell_size), 0, cells - 1)`` and
    ``centre(i) = lo + (i + 0.5) * cell_size``, so ``|v - centre(index(v))|
    <= cell_size / 2`` for every v in [lo, hi] (values outside are clamped to
    the edge cells).
    """

    lo: float
    hi: float
    cells: int

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lo) and math.isfinite(self.hi) and self.hi > self.lo):
            raise ValueError(f"grid axis needs finite lo < hi, got [{self.lo}, {self.hi}]")
        if self.cells < 1:
            raise ValueError(f"grid axis needs at least one cell, got {self.cells}")

    @property
    def cell_size(self) -> float:
        return (self.hi - self.lo) / self.cells

    @property
    def max_error(self) -> float:
        """The largest distance between a value in [lo, hi] and its decoded cell centre (metres)."""
        return self.cell_size / 2.0

    def index(self, v: float) -> int:
        i = math.floor((v - self.lo) / self.cell_size)
        return min(max(i, 0), self.cells - 1)

    def centre(self, i: int) -> float:
        return self.lo + (i + 0.5) * self.cell_size


def counter_age(sent: int, now: int, modulus: int = SLOT_COUNTER_MODULUS) -> int:
    """Slots elapsed from a message's slot counter ``sent`` to the receiver's slot ``now``.

    Both are taken modulo ``modulus``; the answer is in 0..modulus-1, exact
    while the true age is below ``modulus`` slots.
    """
    return (now - sent) % modulus


# --- CRC-8/AUTOSAR: polynomial 0x2F, init 0xFF, no reflection, xorout 0xFF ----------
def _crc8_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_TABLE = _crc8_table(0x2F)


def crc8(data: bytes) -> int:
    """CRC-8/AUTOSAR of ``data`` (``crc8(b"123456789") == 0xDF``).

    Polynomial 0x2F has Hamming distance 4 up to 119 data bits: every 1-, 2-
    and 3-bit error of the compact message is detected.
    """
    crc = 0xFF
    for b in data:
        crc = _CRC8_TABLE[crc ^ b]
    return crc ^ 0xFF


# --- the parts both codecs share ---------------------------------------------------
@dataclass(frozen=True, slots=True)
class _Packed:
    """A message as the integers that travel: cells, role codes, vote level, counter."""

    sender: int
    flags: int
    ball: tuple[int, int] | None
    position: tuple[int, int] | None
    roles: tuple[int, ...]
    hero: int  # 0 = no vote
    weight: int
    counter: int


def _check_signature(signature: str) -> str:
    if not isinstance(signature, str) or len(signature) != 2 or any(c not in _DIGIT for c in signature):
        raise ValueError(
            "signature must be 2 characters of the 83-character alphabet "
            f"('*'..'~' without ';' and '\\\\'), got {signature!r}"
        )
    return signature


def team_signature(team: str) -> str:
    """Two signature characters derived from a team name (stable across runs and machines).

    rcssservermj does not say which team spoke, so the compact codec's CRC,
    seeded with the signature, is what separates two teams; two teams that
    run this same code must not share the default signature. The characters
    are the BLAKE2b digest of the name, taken modulo the alphabet.
    """
    digest = hashlib.blake2b(team.encode("utf-8"), digest_size=4).digest()
    return ALPHABET[digest[0] % len(ALPHABET)] + ALPHABET[digest[1] % len(ALPHABET)]


class _Codec:
    """Validation and quantization shared by :class:`TeamCodec` and :class:`CompactCodec`."""

    _cells: int
    _weight_levels: int

    def __init__(
        self,
        field: FieldModel,
        signature: str = "A3",
        players: int = MAX_PLAYERS,
        margin_m: float | None = None,
    ) -> None:
        if not isinstance(field, FieldModel):
            raise TypeError(f"field must be a FieldModel, got {type(field).__name__}")
        if isinstance(players, bool) or not isinstance(players, int) or not 1 <= players <= MAX_PLAYERS:
            raise ValueError(
                f"players must be an int in 1..{MAX_PLAYERS} (7**players role codes fit), got {players!r}"
            )
        margin = field.margin if margin_m is None else float(margin_m)
        if not (math.isfinite(margin) and margin >= 0.0):
            raise ValueError(f"margin_m must be a finite number >= 0 metres, got {margin_m!r}")
        self.field = field
        self.signature = _check_signature(signature)
        self.players = players
        self.margin_m = margin
        self.x_axis = GridAxis(-field.half_length - margin, field.half_length + margin, self._cells)
        self.y_axis = GridAxis(-field.half_width - margin, field.half_width + margin, self._cells)

    @property
    def quantization_error_m(self) -> tuple[float, float]:
        """Largest |true - decoded| of a position on the grid, per axis (x, y), metres."""
        return self.x_axis.max_error, self.y_axis.max_error

    @property
    def weight_error(self) -> float:
        """Largest |true - decoded| vote weight."""
        return 0.5 / self._weight_levels

    def quantize(self, msg: TeamMessage) -> TeamMessage:
        """The message as a teammate decodes it: ``decode(encode(msg)) == quantize(msg)``.

        Raises :class:`EncodeError` where ``encode`` would.
        """
        return self._unpack(self._pack(msg))

    # -- message -> integers ----------------------------------------------------
    def _pack(self, msg: TeamMessage) -> _Packed:
        if not isinstance(msg, TeamMessage):
            raise TypeError(f"expected a TeamMessage, got {type(msg).__name__}")
        sender = self._unum(msg.sender, "sender")
        ball = self._point(msg.ball, "ball")
        position = self._point(msg.position, "position")
        if msg.sees_ball and ball is None:
            raise EncodeError("sees_ball=True needs a ball estimate, but ball is None")
        if msg.position_confident and position is None:
            raise EncodeError("position_confident=True needs a position, but position is None")
        flags = (
            (_FALLEN if msg.fallen else 0)
            | (_SEES_BALL if msg.sees_ball else 0)
            | (_BALL_VALID if ball is not None else 0)
            | (_POSITION_VALID if position is not None else 0)
            | (_POSITION_CONFIDENT if msg.position_confident else 0)
        )
        roles = self._role_codes(msg.roles)
        hero, weight = self._vote(msg.vote_hero, msg.vote_weight)
        counter = msg.slot_counter
        if isinstance(counter, bool):
            raise EncodeError(f"slot_counter must be an int, got {counter!r}")
        try:
            counter = operator.index(counter) % SLOT_COUNTER_MODULUS
        except TypeError:
            raise EncodeError(f"slot_counter must be an int, got {counter!r}") from None
        return _Packed(sender, flags, ball, position, roles, hero, weight, counter)

    def _unum(self, unum: object, name: str) -> int:
        if isinstance(unum, bool):
            raise EncodeError(f"{name} must be a player number 1..{self.players}, got {unum!r}")
        try:
            value = operator.index(unum)  # type: ignore[arg-type]
        except TypeError:
            raise EncodeError(f"{name} must be a player number 1..{self.players}, got {unum!r}") from None
        if not 1 <= value <= self.players:
            raise EncodeError(f"{name} must be a player number 1..{self.players}, got {value}")
        return value

    def _point(self, point: object, name: str) -> tuple[int, int] | None:
        if point is None:
            return None
        try:
            x, y = (float(v) for v in point)  # type: ignore[union-attr]
        except (TypeError, ValueError):
            raise EncodeError(f"{name} must be None or (x, y) in metres, got {point!r}") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise EncodeError(f"{name} must be finite, got ({x}, {y})")
        return self.x_axis.index(x), self.y_axis.index(y)

    def _role_codes(self, roles: object) -> tuple[int, ...]:
        try:
            codes = tuple(Role(r) for r in roles)  # type: ignore[union-attr]
        except TypeError:
            raise EncodeError(f"roles must be a sequence of Role, got {roles!r}") from None
        except ValueError as exc:
            raise EncodeError(
                f"roles hold a code that is not a Role (0..{_ROLE_CODES - 1}): {exc}"
            ) from None
        if len(codes) != self.players:
            raise EncodeError(f"roles must have one entry per player ({self.players}), got {len(codes)}")
        for role in (Role.HERO, Role.GOALIE):
            if codes.count(role) > 1:
                raise EncodeError(f"roles name {codes.count(role)} players {role.name}; at most one")
        return tuple(int(c) for c in codes)

    def _vote(self, hero: object, weight: object) -> tuple[int, int]:
        try:
            w = float(weight)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise EncodeError(f"vote_weight must be a number in [0, 1], got {weight!r}") from None
        if hero is None:
            if w != 0.0:
                raise EncodeError(f"vote_weight must be 0 when vote_hero is None (no vote), got {w}")
            return 0, 0
        if hero == 0 and not isinstance(hero, bool):
            raise EncodeError("vote_hero must be None for no vote, not 0")
        code = self._unum(hero, "vote_hero")
        if not 0.0 <= w <= 1.0:  # also refuses NaN
            raise EncodeError(f"vote_weight must be in [0, 1], got {w}")
        level = min(int(w * self._weight_levels), self._weight_levels - 1)
        return code, level

    # -- integers -> message ------------------------------------------------------
    def _unpack(self, p: _Packed) -> TeamMessage:
        return TeamMessage(
            sender=p.sender,
            fallen=bool(p.flags & _FALLEN),
            sees_ball=bool(p.flags & _SEES_BALL),
            position_confident=bool(p.flags & _POSITION_CONFIDENT),
            ball=None if p.ball is None else (self.x_axis.centre(p.ball[0]), self.y_axis.centre(p.ball[1])),
            position=(
                None
                if p.position is None
                else (self.x_axis.centre(p.position[0]), self.y_axis.centre(p.position[1]))
            ),
            roles=tuple(Role(r) for r in p.roles),
            vote_hero=p.hero or None,
            vote_weight=0.0 if p.hero == 0 else (p.weight + 0.5) / self._weight_levels,
            slot_counter=p.counter,
        )

    def _flag_problem(self, flags: int) -> str | None:
        if flags & _SEES_BALL and not flags & _BALL_VALID:
            return "flags say the sender sees the ball but has no ball estimate"
        if flags & _POSITION_CONFIDENT and not flags & _POSITION_VALID:
            return "flags say the position is confident but not valid"
        return None

    def _roles_problem(self, roles: Sequence[int]) -> str | None:
        for role in (Role.HERO, Role.GOALIE):
            n = roles.count(role)
            if n > 1:
                return f"{n} players are {role.name}; a sender assigns at most one"
        return None

    def _vote_problem(self, hero: int, weight: int) -> str | None:
        if hero > self.players:
            return f"Hero vote for player {hero}, the team has {self.players}"
        if hero == 0 and weight != 0:
            return f"no Hero vote but weight level {weight}"
        return None


class TeamCodec(_Codec):
    """The paper's 20-character message (layout in the module docstring).

    ``encode(msg) -> str``: exactly 20 characters of :data:`ALPHABET`, a valid
    SimSpark ``say``. ``decode(text) -> TeamMessage | Rejection`` never raises
    for a ``str`` (a non-``str`` is a caller's bug: ``TypeError``).
    ``signature`` is 2 alphabet characters; ``players`` 1..11 (unums
    1..players); ``margin_m`` the grid's margin around the field (metres,
    default ``field.margin``). Sender and receivers must use the same field,
    margin, signature and team size.
    """

    _cells = GRID_CELLS
    _weight_levels = WEIGHT_LEVELS

    def __init__(
        self,
        field: FieldModel,
        signature: str = "A3",
        players: int = MAX_PLAYERS,
        margin_m: float | None = None,
    ) -> None:
        super().__init__(field, signature, players, margin_m)
        self._signature_digits = (_DIGIT[self.signature[0]], _DIGIT[self.signature[1]])
        self._role_space = _ROLE_SPACE[players]

    @staticmethod
    def _check(digits: Sequence[int], flags: int) -> int:
        total = _FLAG_WEIGHT * flags
        for weight, i in enumerate(_CHECKED_BYTES, start=1):
            total += weight * digits[i]
        return total % _CHECK_PRIME

    def encode(self, msg: TeamMessage) -> str:
        p = self._pack(msg)
        bx, by = p.ball or (0, 0)
        ox, oy = p.position or (0, 0)
        roles = 0
        for code in reversed(p.roles):  # player 1 is the least significant base-7 digit
            roles = roles * _ROLE_CODES + code
        vote = (p.hero * WEIGHT_LEVELS + p.weight) * SLOT_COUNTER_MODULUS + p.counter
        r4, r = divmod(roles, BASE**4)
        r3, r = divmod(r, BASE**3)
        r2, r = divmod(r, BASE**2)
        r1, r0 = divmod(r, BASE)
        digits = [
            *self._signature_digits,
            p.sender,
            0,
            0,
            *divmod(bx, BASE),
            *divmod(by, BASE),
            *divmod(ox, BASE),
            *divmod(oy, BASE),
            r4, r3, r2, r1, r0,
            *divmod(vote, BASE),
        ]  # fmt: skip
        check = self._check(digits, p.flags)
        digits[3], digits[4] = divmod(p.flags + _FLAG_SPACE * check, BASE)
        return "".join([ALPHABET[d] for d in digits])

    def decode(self, text: str) -> TeamMessage | Rejection:
        if not isinstance(text, str):
            raise TypeError(f"TeamCodec.decode takes a str, got {type(text).__name__}")
        if len(text) != MESSAGE_LENGTH:
            return Rejection(
                RejectReason.WRONG_LENGTH, f"{len(text)} characters, expected {MESSAGE_LENGTH}"
            )
        digit = _DIGIT.get
        d = [digit(c, -1) for c in text]
        if -1 in d:
            i = d.index(-1)
            return Rejection(
                RejectReason.BAD_CHARACTER, f"byte {i + 1} is {text[i]!r}, not in the alphabet"
            )
        if (d[0], d[1]) != self._signature_digits:
            return Rejection(
                RejectReason.WRONG_SIGNATURE, f"signature {text[:2]!r}, ours is {self.signature!r}"
            )
        sender = d[2]
        if not 1 <= sender <= self.players:
            return Rejection(RejectReason.BAD_SENDER, f"sender {sender}, expected 1..{self.players}")
        check, flags = divmod(d[3] * BASE + d[4], _FLAG_SPACE)
        problem = self._flag_problem(flags)
        if problem:
            return Rejection(RejectReason.BAD_FLAGS, problem)
        ball = self._cells_at(d, 5, flags & _BALL_VALID, "ball")
        if isinstance(ball, Rejection):
            return ball
        position = self._cells_at(d, 9, flags & _POSITION_VALID, "position")
        if isinstance(position, Rejection):
            return position
        packed_roles = (((d[13] * BASE + d[14]) * BASE + d[15]) * BASE + d[16]) * BASE + d[17]
        if packed_roles >= self._role_space:
            return Rejection(
                RejectReason.BAD_ROLES,
                f"roles value {packed_roles} >= 7**{self.players} = {self._role_space}",
            )
        roles = []
        for _ in range(self.players):
            packed_roles, code = divmod(packed_roles, _ROLE_CODES)
            roles.append(code)
        problem = self._roles_problem(roles)
        if problem:
            return Rejection(RejectReason.BAD_ROLES, problem)
        vote = d[18] * BASE + d[19]
        if vote >= _VOTE_SPACE:
            return Rejection(RejectReason.BAD_VOTE, f"vote value {vote} >= {_VOTE_SPACE}")
        rest, counter = divmod(vote, SLOT_COUNTER_MODULUS)
        hero, weight = divmod(rest, WEIGHT_LEVELS)
        problem = self._vote_problem(hero, weight)
        if problem:
            return Rejection(RejectReason.BAD_VOTE, problem)
        expected = self._check(d, flags)
        if check != expected:
            return Rejection(RejectReason.BAD_CHECKSUM, f"check {check}, the content gives {expected}")
        return self._unpack(_Packed(sender, flags, ball, position, tuple(roles), hero, weight, counter))

    def _cells_at(
        self, d: Sequence[int], i: int, valid: int, name: str
    ) -> tuple[int, int] | None | Rejection:
        """The grid cells in bytes i+1..i+4 (0-based ``i``), None when absent, or why they are bad."""
        cx = d[i] * BASE + d[i + 1]
        cy = d[i + 2] * BASE + d[i + 3]
        if not valid:
            if cx or cy:
                return Rejection(
                    RejectReason.BAD_FILLER, f"{name} flagged absent but its bytes are not '****'"
                )
            return None
        if cx >= GRID_CELLS or cy >= GRID_CELLS:
            return Rejection(
                RejectReason.OUT_OF_RANGE, f"{name} cell ({cx}, {cy}) beyond the {GRID_CELLS}-cell grid"
            )
        return cx, cy


class CompactCodec(_Codec):
    """The rcssservermj profile: the same :class:`TeamMessage` in 10 bytes of any value.

    rcssservermj carries at most 10 bytes per message (base64 on the wire,
    done by agent_io) and tells the listener only the speaker's azimuth: no
    team name, so the team's identity must be in the bytes. Layout, one
    80-bit big-endian integer, most significant field first:

    ===== ==== ===================================================================
    bits  size field
    ===== ==== ===================================================================
    79-76    4 sender, 1..players (0 and > players rejected)
    75-71    5 flags, as :class:`TeamCodec` (fallen, sees ball, ball valid,
               position valid, position confident)
    70-59   12 ball x cell  } 4096 cells per axis over the field + margin:
    58-47   12 ball y cell  } on 105 x 68 m with m = 2, 109/4096 = 2.66 cm by
    46-35   12 own x cell   } 72/4096 = 1.76 cm, error <= 1.33 cm / 0.88 cm;
    34-23   12 own y cell   } all zero when absent
    22-20    3 the SENDER's own role only (code 7 rejected); the decoded
               message has ``Role.UNKNOWN`` for every other player
    19-16    4 Hero vote, 0 = none, 1..players
    15-13    3 vote weight level, 8 levels, decoded (level + 0.5) / 8
               (error <= 1/16); 0 when there is no vote
    12-8     5 slot counter mod 32
    7-0      8 CRC-8/AUTOSAR over the signature's ASCII bytes + bytes 0-8
    ===== ==== ===================================================================

    Why: positions dominate (48 bits at ~2 cm); all 11 roles would need 31
    bits, so only the sender's own travels (every player says its own in its
    turn). The signature does not travel: it seeds the CRC, so a message of
    another team or codec fails the CRC (1/256) before any other test, and
    every 1-3 bit error is caught (checked exhaustively on a sample message).
    Structural checks (sender, flags, fillers, own role, vote) leave about
    4e-4 of random 10-byte strings accepted (``bench/channel_codec.py``:
    435 of 10**6): the price of fitting the message in 10 bytes. Rejection reasons:
    ``wrong_length``, ``bad_checksum`` (includes another team's signature),
    ``bad_sender``, ``bad_flags``, ``bad_filler``, ``bad_roles``,
    ``bad_vote``.
    """

    _cells = COMPACT_GRID_CELLS
    _weight_levels = COMPACT_WEIGHT_LEVELS

    def __init__(
        self,
        field: FieldModel,
        signature: str = "A3",
        players: int = MAX_PLAYERS,
        margin_m: float | None = None,
    ) -> None:
        super().__init__(field, signature, players, margin_m)
        self._signature_bytes = self.signature.encode("ascii")

    def _own_role_only(self, p: _Packed) -> _Packed:
        roles = [int(Role.UNKNOWN)] * self.players
        roles[p.sender - 1] = p.roles[p.sender - 1]
        return replace(p, roles=tuple(roles))

    def quantize(self, msg: TeamMessage) -> TeamMessage:
        return self._unpack(self._own_role_only(self._pack(msg)))

    def encode(self, msg: TeamMessage) -> bytes:
        p = self._pack(msg)
        bx, by = p.ball or (0, 0)
        ox, oy = p.position or (0, 0)
        word = p.sender
        for value, bits in (
            (p.flags, 5),
            (bx, 12),
            (by, 12),
            (ox, 12),
            (oy, 12),
            (p.roles[p.sender - 1], 3),
            (p.hero, 4),
            (p.weight, 3),
            (p.counter, 5),
        ):
            word = (word << bits) | value
        payload = word.to_bytes(COMPACT_LENGTH - 1, "big")
        return payload + bytes((crc8(self._signature_bytes + payload),))

    def decode(self, data: bytes) -> TeamMessage | Rejection:
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise TypeError(f"CompactCodec.decode takes bytes, got {type(data).__name__}")
        data = bytes(data)
        if len(data) != COMPACT_LENGTH:
            return Rejection(RejectReason.WRONG_LENGTH, f"{len(data)} bytes, expected {COMPACT_LENGTH}")
        payload = data[:-1]
        expected = crc8(self._signature_bytes + payload)
        if data[-1] != expected:
            return Rejection(
                RejectReason.BAD_CHECKSUM,
                f"CRC {data[-1]:#04x}, expected {expected:#04x} (another team's message, or corrupted)",
            )
        word = int.from_bytes(payload, "big")
        fields = []
        for bits in (5, 3, 4, 3, 12, 12, 12, 12, 5):  # least significant first
            fields.append(word & ((1 << bits) - 1))
            word >>= bits
        counter, weight, hero, own_role, oy, ox, by, bx, flags = fields
        sender = word
        if not 1 <= sender <= self.players:
            return Rejection(RejectReason.BAD_SENDER, f"sender {sender}, expected 1..{self.players}")
        problem = self._flag_problem(flags)
        if problem:
            return Rejection(RejectReason.BAD_FLAGS, problem)
        if not flags & _BALL_VALID and (bx or by):
            return Rejection(RejectReason.BAD_FILLER, "ball flagged absent but its cells are not zero")
        if not flags & _POSITION_VALID and (ox or oy):
            return Rejection(RejectReason.BAD_FILLER, "position flagged absent but its cells are not zero")
        if own_role >= _ROLE_CODES:
            return Rejection(RejectReason.BAD_ROLES, f"role code {own_role}, expected 0..{_ROLE_CODES - 1}")
        problem = self._vote_problem(hero, weight)
        if problem:
            return Rejection(RejectReason.BAD_VOTE, problem)
        roles = [int(Role.UNKNOWN)] * self.players
        roles[sender - 1] = own_role
        return self._unpack(
            _Packed(
                sender,
                flags,
                (bx, by) if flags & _BALL_VALID else None,
                (ox, oy) if flags & _POSITION_VALID else None,
                tuple(roles),
                hero,
                weight,
                counter,
            )
        )
