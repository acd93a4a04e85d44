"""Formations: where the team stands, chosen from the ball's position (paper, Section 4).

"Agents first select a formation according to the position of the ball":
three formations (defend, midfield, attack), each a set of N target
positions (one per player, slot 0 the goalie) that follow the ball.

Frame: the team frame of the :class:`~shared.field.FieldModel` given (own
goal at ``x = -L/2``, y to the left), metres. ``L``, ``W``: field length and
width; every distance below is a fraction of them, so one parameter set
serves SimSpark (30 x 20 m, 11 players) and rcssservermj (55 x 36 m, 7).

Zones and hysteresis
--------------------
The ball's x cuts the field into three zones at ``+-b``, ``b = zone_fraction
* L/2`` (1/3: +-5 m on SimSpark): DEFEND ``x < -b``, MIDFIELD ``-b <= x <=
b``, ATTACK ``x > b``. :class:`FormationSelector` leaves its current
formation only when the ball is more than ``h = hysteresis_fraction * L/2``
beyond that formation's zone (1.5 m on SimSpark, 2.75 m on 55 m), so a ball
rolling along a zone edge does not make the whole team oscillate.

Slots
-----
Slot 0 is the goalie. Slots 1..N-1 are the field slots in priority order:
one SUPPORTER (when there are at least 3 field players), then the defenders,
the midfielders, the forwards. A team with fewer field players than field
slots (the Hero is on the ball, a player is missing) fills the first ones
(:mod:`services.coordinator.roles`), so forwards are dropped first.

The ``F - S`` line players (``F = N - 1`` field players, ``S`` supporters)
are split over defence / midfield / attack by the formation's shares, by
largest remainder (ties to the deeper line), each line keeping at least one
player when there are three or more. 11 players: defend 1 + 4-3-2, midfield
1 + 3-3-3, attack 1 + 2-3-4; 7 players: defend 1 + 2-2-1, midfield 1 + 2-2-1,
attack 1 + 1-2-2.

Positions, for ball ``(bx, by)``::

    line player k of n:  x = u_line * L/2 + g_x * bx
                         y = (1 - g_y) * s * W/2 * v_k + g_y * by,   v_k = -1 + (2k + 1) / n
    supporter:           (bx - d_back, by - sign(by) * d_side)   behind the ball, towards the middle
    goalie:              on the segment from the own goal's centre to the ball, ``goalie_advance_m`` out,
                         |y| <= goal_width / 2 - goalie_post_margin_m

``u_line`` is the line's depth (fraction of L/2), ``g_x`` how much the
formation slides with the ball, ``s`` the lateral spread, ``g_y`` how much
it shifts towards the ball's side. The forwards then stand at least
``forward_lead_m`` ahead of the ball, ``x >= min(bx + forward_lead_m, L/2 -
forward_goal_gap_m)``: a kick toward the goal (5.6 m at 6 m/s) lands near
them, and the vote (time to where the ball stops) hands the ball on to the
forward there instead of the kicker walking after it. Then every field slot is clamped into the
field shrunk by ``edge_margin_m`` and pushed out of the own penalty area
grown by ``area_clearance_m`` (to its front line): the area is the goalie's.
Every field slot nearer the ball than ``ball_clearance_m`` (2.5 m) moves
radially out to that distance: the ball is the Hero's, and a formation
player standing by it is a second player going for it. Clamping can stack
slots (a ball in a corner) or pull one back toward the ball: pairs nearer
than ``min_separation_m`` are then pushed apart (each by half the deficit)
and the ball clearance applied again, a few relaxation steps, clamping
again after each (at a corner the edge wins: a slot may end nearer).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field as dataclass_field
from enum import StrEnum
from types import MappingProxyType
from typing import Mapping, Sequence

import numpy as np

from shared.field import FieldModel
from shared.team_message import Role

__all__ = [
    "FormationError",
    "FormationKind",
    "FormationShape",
    "FormationParams",
    "Formation",
    "line_counts",
    "slot_roles",
    "formation_targets",
    "make_formation",
    "zone_of",
    "FormationSelector",
]


class FormationError(ValueError):
    """Bad input to a formation function (team size, ball position, parameters)."""


class FormationKind(StrEnum):
    """The formations, deepest first."""

    DEFEND = "defend"
    MIDFIELD = "midfield"
    ATTACK = "attack"


_ORDER = (FormationKind.DEFEND, FormationKind.MIDFIELD, FormationKind.ATTACK)
_LINE_ROLES = (Role.DEFENDER, Role.MIDFIELDER, Role.FORWARD)


@dataclass(frozen=True)
class FormationShape:
    """One formation's lines: defence, midfield, attack.

    ``shares``: the fraction of the line players in each line (sum 1).
    ``depths``: each line's x at a ball on the centre spot, as a fraction of
    L/2 (-1 own goal line, +1 opponent's). ``ball_gain_x``: metres the lines
    move per metre of ball x (0 = fixed, 1 = rigidly with the ball).
    """

    shares: tuple[float, float, float]
    depths: tuple[float, float, float]
    ball_gain_x: float

    def __post_init__(self) -> None:
        if len(self.shares) != 3 or len(self.depths) != 3:
            raise FormationError("a formation shape has exactly three lines (defence, midfield, attack)")
        if any(not (math.isfinite(s) and s >= 0) for s in self.shares) or not math.isclose(sum(self.shares), 1.0):
            raise FormationError(f"line shares must be >= 0 and sum to 1, got {self.shares}")
        if any(not (math.isfinite(d) and -1.0 <= d <= 1.0) for d in self.depths):
            raise FormationError(f"line depths must be fractions of L/2 in [-1, 1], got {self.depths}")
        if not (math.isfinite(self.ball_gain_x) and 0.0 <= self.ball_gain_x <= 1.0):
            raise FormationError(f"ball_gain_x must be in [0, 1], got {self.ball_gain_x}")


def _default_shapes() -> Mapping[FormationKind, FormationShape]:
    return MappingProxyType(
        {
            # Ball in our third: four defenders deep, forwards at halfway waiting for the clearance.
            FormationKind.DEFEND: FormationShape((0.45, 0.35, 0.20), (-0.75, -0.50, 0.0), 0.25),
            # The forwards stand well up the field: a kick from midfield (5.6 m) lands at them, before the
            # opponents' defence, and walking there after the kick would take 8 s.
            FormationKind.MIDFIELD: FormationShape((0.35, 0.35, 0.30), (-0.55, -0.25, 0.35), 0.5),
            # Ball in their third: the lines push up, two defenders stay near halfway.
            FormationKind.ATTACK: FormationShape((0.25, 0.35, 0.40), (-0.40, -0.05, 0.45), 0.5),
        }
    )


@dataclass(frozen=True)
class FormationParams:
    """Zones, hysteresis and slot geometry (fractions of the field, metres where named ``_m``)."""

    shapes: Mapping[FormationKind, FormationShape] = dataclass_field(default_factory=_default_shapes)
    #: zone edges at +-zone_fraction * L/2
    zone_fraction: float = 1.0 / 3.0
    #: leave a formation when the ball is this fraction of L/2 beyond its zone
    hysteresis_fraction: float = 0.1
    #: half the lateral extent of a line, as a fraction of W/2
    spread: float = 0.8
    #: how far the lines shift towards the ball's y (0 none, 1 centred on the ball)
    ball_gain_y: float = 0.3
    supporter_back_m: float = 2.0
    supporter_side_m: float = 1.5
    goalie_advance_m: float = 0.5
    goalie_post_margin_m: float = 0.15
    edge_margin_m: float = 0.3
    area_clearance_m: float = 0.3
    #: a team of at least this many field players has a supporter slot
    supporter_from_field_players: int = 3
    #: the forwards stand at least this far ahead of the ball (x, m), but not nearer the goal line than
    #: forward_goal_gap_m
    forward_lead_m: float = 5.0
    forward_goal_gap_m: float = 2.0
    #: field slots keep this far from the ball (m): the ball is the Hero's (supporter: sqrt(2^2 + 1.5^2) = 2.5)
    ball_clearance_m: float = 2.5
    #: field slots are pushed apart to at least this distance (m) when clamping stacked them
    min_separation_m: float = 1.0
    separation_iterations: int = 50

    def __post_init__(self) -> None:
        missing = [k for k in _ORDER if k not in self.shapes]
        if missing:
            raise FormationError(f"formation shapes missing for {', '.join(missing)}")
        if not 0.0 < self.zone_fraction < 1.0:
            raise FormationError(f"zone_fraction must be in (0, 1), got {self.zone_fraction}")
        if not 0.0 <= self.hysteresis_fraction < 1.0:
            raise FormationError(f"hysteresis_fraction must be in [0, 1), got {self.hysteresis_fraction}")
        for name in ("spread", "ball_gain_y"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise FormationError(f"{name} must be in [0, 1], got {v}")
        for name in (
            "supporter_back_m", "supporter_side_m", "goalie_advance_m",
            "goalie_post_margin_m", "edge_margin_m", "area_clearance_m", "min_separation_m", "ball_clearance_m",
            "forward_lead_m", "forward_goal_gap_m",
        ):  # fmt: skip
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise FormationError(f"{name} must be a distance >= 0 m, got {v}")


_DEFAULT_PARAMS = FormationParams()


@dataclass(frozen=True)
class Formation:
    """A formation laid out for one ball position.

    ``targets``: (N, 2) slot positions (x, y) m in the team frame, slot 0 the
    goalie, the others in priority order. ``roles``: the :class:`Role` of
    each slot (``GOALIE``, ``SUPPORTER``, ``DEFENDER``, ``MIDFIELDER``,
    ``FORWARD``).
    """

    kind: FormationKind
    targets: np.ndarray
    roles: tuple[Role, ...]

    @property
    def players(self) -> int:
        return len(self.roles)


def _check_players(players: object) -> int:
    if isinstance(players, bool) or not isinstance(players, (int, np.integer)) or players < 1:
        raise FormationError(f"team size must be an int >= 1, got {players!r}")
    return int(players)


def _check_ball(ball_xy: Sequence[float]) -> tuple[float, float]:
    try:
        bx, by = (float(v) for v in ball_xy)
    except (TypeError, ValueError):
        raise FormationError(f"ball position must be (x, y) metres, got {ball_xy!r}") from None
    if not (math.isfinite(bx) and math.isfinite(by)):
        raise FormationError(f"ball position must be finite, got ({bx}, {by})")
    return bx, by


def line_counts(
    kind: FormationKind, players: int, params: FormationParams | None = None
) -> tuple[int, int, int, int]:
    """(supporters, defenders, midfielders, forwards) of ``kind`` for a team of ``players`` (goalie included)."""
    p = params or _DEFAULT_PARAMS
    players = _check_players(players)
    field_players = players - 1
    supporters = 1 if field_players >= p.supporter_from_field_players else 0
    n = field_players - supporters
    shares = np.asarray(p.shapes[FormationKind(kind)].shares)
    # Largest remainder (rounded first so that 0.35 * 9 is not 3.1499999...).
    quota = np.round(shares * n, 9)
    counts = np.floor(quota).astype(int)
    remainder = quota - counts
    # A stable sort of -remainder: equal remainders go to the deeper line first.
    for line in np.argsort(-remainder, kind="stable")[: n - int(counts.sum())]:
        counts[line] += 1
    if n >= 3:
        # Every line keeps a player: an empty line borrows from the largest (the deepest on ties).
        for line in np.flatnonzero(counts == 0):
            counts[int(np.argmax(counts))] -= 1
            counts[line] += 1
    return (supporters, int(counts[0]), int(counts[1]), int(counts[2]))


def slot_roles(kind: FormationKind, players: int, params: FormationParams | None = None) -> tuple[Role, ...]:
    """The role of each slot of ``kind`` for ``players`` (slot 0 ``GOALIE``, then the priority order)."""
    supporters, *lines = line_counts(kind, players, params)
    roles = [Role.GOALIE] + [Role.SUPPORTER] * supporters
    for role, n in zip(_LINE_ROLES, lines):
        roles += [role] * n
    return tuple(roles)


def formation_targets(
    kind: FormationKind,
    ball_xy: Sequence[float],
    field: FieldModel,
    players: int | None = None,
    params: FormationParams | None = None,
) -> np.ndarray:
    """The (N, 2) slot positions of ``kind`` for the ball at ``ball_xy`` (team frame, metres).

    ``players`` defaults to ``field.players_per_team``. Row 0 is the goalie,
    the rows follow :func:`slot_roles`. Math in the module docstring.
    """
    p = params or _DEFAULT_PARAMS
    kind = FormationKind(kind)
    n_players = _check_players(field.players_per_team if players is None else players)
    bx, by = _check_ball(ball_xy)
    shape = p.shapes[kind]
    hl, hw = field.half_length, field.half_width
    supporters, *lines = line_counts(kind, n_players, p)

    # Line players: depth per line, evenly spread across it.
    depth = np.repeat(np.asarray(shape.depths), lines)
    lateral = np.concatenate([-1.0 + (2.0 * np.arange(n) + 1.0) / n for n in lines if n > 0] or [np.empty(0)])
    line_xy = np.column_stack(
        (
            depth * hl + shape.ball_gain_x * bx,
            (1.0 - p.ball_gain_y) * p.spread * hw * lateral + p.ball_gain_y * by,
        )
    )
    # The forwards wait ahead of the ball, where a kick toward the goal lands (a 6 m/s kick rolls 5.6 m).
    n_forwards = lines[2]
    if n_forwards:
        lead_x = min(bx + p.forward_lead_m, hl - p.forward_goal_gap_m)
        line_xy[-n_forwards:, 0] = np.maximum(line_xy[-n_forwards:, 0], lead_x)
    side = math.copysign(1.0, by) if by != 0.0 else 0.0
    supporter_xy = np.tile([bx - p.supporter_back_m, by - side * p.supporter_side_m], (supporters, 1))
    field_xy = np.vstack((supporter_xy, line_xy)).reshape(-1, 2)

    _clear_ball(field_xy, bx, by, p.ball_clearance_m)
    _constrain(field_xy, field, p)
    # Clamping can stack slots (a ball in a corner) or pull them back to the ball; push them apart,
    # keeping them legal.
    for _ in range(p.separation_iterations):
        moved = _separate(field_xy, p.min_separation_m)
        moved = _clear_ball(field_xy, bx, by, p.ball_clearance_m) or moved
        if not moved:
            break
        _constrain(field_xy, field, p)
    # Where the edge and the ball fight (a corner), the separation has the last word.
    for _ in range(p.separation_iterations):
        if not _separate(field_xy, p.min_separation_m):
            break
        _constrain(field_xy, field, p)
    return np.vstack((_goalie_target(bx, by, field, p), field_xy))


def _constrain(xy: np.ndarray, field: FieldModel, p: FormationParams) -> None:
    """In place: into the field shrunk by the edge margin, then out of our penalty area (the goalie's)."""
    lim_x, lim_y = field.half_length - p.edge_margin_m, field.half_width - p.edge_margin_m
    xy[:, 0] = np.clip(xy[:, 0], -lim_x, lim_x)
    xy[:, 1] = np.clip(xy[:, 1], -lim_y, lim_y)
    area_front = -field.half_length + field.penalty_depth + p.area_clearance_m
    in_area = (xy[:, 0] < area_front) & (np.abs(xy[:, 1]) < field.penalty_width / 2 + p.area_clearance_m)
    xy[in_area, 0] = area_front


def _clear_ball(xy: np.ndarray, bx: float, by: float, clearance: float) -> bool:
    """In place: slots nearer than ``clearance`` to the ball move radially out to it. Returns whether any moved.

    A slot on the ball itself moves toward the own goal (-x), the supporter's side of it.
    """
    off = xy - np.array([bx, by])
    d = np.hypot(off[:, 0], off[:, 1])
    inside = d < clearance - 1e-9
    if not np.any(inside):
        return False
    unit = np.where((d > 1e-9)[:, None], off / np.maximum(d, 1e-9)[:, None], np.array([-1.0, 0.0]))
    xy[inside] = np.array([bx, by]) + clearance * unit[inside]
    return True


@functools.lru_cache(maxsize=32)
def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The index pairs (i < j) of ``n`` slots (cached: the formation is recomputed every cycle)."""
    i, j = np.triu_indices(n, k=1)
    i.flags.writeable = j.flags.writeable = False
    return i, j


def _separate(xy: np.ndarray, min_sep: float) -> bool:
    """In place, one relaxation step: every pair nearer than ``min_sep`` moves apart by half the deficit each.

    Coincident slots part along a direction fixed by their indices (the
    golden angle times i + j), so the result is deterministic. Returns
    whether any pair was too near.
    """
    diff = xy[:, None, :] - xy[None, :, :]  # i - j
    dist = np.hypot(diff[..., 0], diff[..., 1])
    i, j = _pairs(len(xy))
    near = dist[i, j] < min_sep
    if not np.any(near):
        return False
    i, j = i[near], j[near]
    d = dist[i, j]
    angle = 2.399963229728653 * (i + j)
    fallback = np.column_stack((np.cos(angle), np.sin(angle)))
    unit = np.where((d > 1e-9)[:, None], diff[i, j] / np.maximum(d, 1e-9)[:, None], fallback)
    push = 0.5 * (min_sep - d)[:, None] * unit
    step = np.zeros_like(xy)
    np.add.at(step, i, push)
    np.add.at(step, j, -push)
    xy += step
    return True


def _goalie_target(bx: float, by: float, field: FieldModel, p: FormationParams) -> np.ndarray:
    """On the segment from the own goal's centre to the ball, ``goalie_advance_m`` out, inside the posts."""
    gx = field.own_goal_x
    dx, dy = bx - gx, by
    dist = math.hypot(dx, dy)
    advance = min(p.goalie_advance_m, dist)
    if dist > 1e-9:
        x, y = gx + advance * dx / dist, advance * dy / dist
    else:
        x, y = gx + p.goalie_advance_m, 0.0
    post = max(field.goal_half_width - p.goalie_post_margin_m, 0.0)
    return np.array([max(x, gx + 0.05), min(max(y, -post), post)])


def make_formation(
    kind: FormationKind,
    ball_xy: Sequence[float],
    field: FieldModel,
    players: int | None = None,
    params: FormationParams | None = None,
) -> Formation:
    """:func:`formation_targets` and :func:`slot_roles` together."""
    n_players = field.players_per_team if players is None else players
    kind = FormationKind(kind)
    return Formation(
        kind,
        formation_targets(kind, ball_xy, field, n_players, params),
        slot_roles(kind, n_players, params),
    )


def zone_of(ball_x: float, field: FieldModel, params: FormationParams | None = None) -> FormationKind:
    """The formation whose zone holds ``ball_x`` (no hysteresis)."""
    p = params or _DEFAULT_PARAMS
    if not math.isfinite(ball_x):
        raise FormationError(f"ball x must be finite, got {ball_x}")
    edge = p.zone_fraction * field.half_length
    if ball_x < -edge:
        return FormationKind.DEFEND
    if ball_x > edge:
        return FormationKind.ATTACK
    return FormationKind.MIDFIELD


class FormationSelector:
    """The team's current formation, with hysteresis (module docstring).

    :meth:`update` takes the ball's (x, y) in the team frame, or None when
    the ball is unknown (the formation is kept). The first known ball picks
    its zone's formation; before that the formation is ``initial``.
    """

    def __init__(
        self,
        field: FieldModel,
        params: FormationParams | None = None,
        initial: FormationKind = FormationKind.MIDFIELD,
    ) -> None:
        self.field = field
        self.params = params or _DEFAULT_PARAMS
        self.initial = FormationKind(initial)
        self.kind = self.initial
        self._started = False

    def reset(self) -> None:
        """Forget the history (a new half, a goal): the next ball picks its zone again."""
        self.kind = self.initial
        self._started = False

    def zone_bounds(self, kind: FormationKind) -> tuple[float, float]:
        """The x interval (m) of ``kind``'s zone."""
        edge = self.params.zone_fraction * self.field.half_length
        return {
            FormationKind.DEFEND: (-math.inf, -edge),
            FormationKind.MIDFIELD: (-edge, edge),
            FormationKind.ATTACK: (edge, math.inf),
        }[FormationKind(kind)]

    def update(self, ball_xy: Sequence[float] | None) -> FormationKind:
        """The formation for this cycle's ball."""
        if ball_xy is None:
            return self.kind
        bx, _ = _check_ball(ball_xy)
        if not self._started:
            self.kind = zone_of(bx, self.field, self.params)
            self._started = True
            return self.kind
        lo, hi = self.zone_bounds(self.kind)
        margin = self.params.hysteresis_fraction * self.field.half_length
        if bx < lo - margin or bx > hi + margin:
            self.kind = zone_of(bx, self.field, self.params)
        return self.kind
