"""Role assignment: the non-Hero players take the formation's slots, and the team agrees on it (paper, Section 4).

"Each role (or position) is assigned according to the robot's location in
the current formation. Meanwhile, we also have to synchronize other roles
among agents, to prevent potential risk of collision."

Frame: the team frame (own goal at negative x), metres. Players are unums
1..N, player 1 the goalie; slots are a :class:`~services.coordinator.formation.Formation`'s
rows (slot 0 the goalie's, then the field slots in priority order).

Bottleneck-first assignment
---------------------------
Given a k x m cost matrix ``C`` (k players, m >= k slots, metres), find the
assignment (each player one slot, no slot twice) that minimizes the longest
walk first and then the total -- the "positioning to win" / SCRAM family: a
minimal bottleneck keeps the team's slowest repositioning short, the total
then removes crossings among the assignments within it:

1. ``t* = min t`` such that a complete assignment exists using only entries
   ``<= t``: binary search over the sorted distinct entries; feasibility of
   ``t`` = the optimal assignment of the 0/1 matrix ``[C > t]`` costs 0
   (``scipy.optimize.linear_sum_assignment``).
2. Among the assignments within ``t*``, the one of least total: the
   assignment of ``C`` with every entry above ``t*`` replaced by ``B = k max(C)
   + 1`` (no assignment that uses such an entry can beat one that does not).

Who goes where (:func:`assign_slots`)
-------------------------------------
The Hero (from the election) has role ``HERO`` and no slot. Player 1 is the
goalie (slot 0) unless it is the Hero; no one else ever takes the goal. The
other players with a known position, in unum order, take the first ``k``
field slots (priority order: a short team drops forwards first) by the
bottleneck-first assignment of their distances. A player without a known
position gets ``UNKNOWN``. Optionally each player has a preferred role
code (the team's consensus, below): a slot of another code then costs an
extra ``mismatch_cost_m``, so players keep their code whenever the
formation has room for it.

Consensus (:func:`consensus`, :func:`plan_roles`)
-------------------------------------------------
Every agent says its *proposal* (the full role vector of :func:`assign_slots`
on its data) in the roles field. The team's roles are then the **plurality
of the latest full role vectors heard** -- the agent's own included *as it
was sent* -- after normalizing each one to the elected Hero (the Hero's entry
becomes ``HERO``; whoever the vector called Hero takes the role the new
Hero had) and to the goalie rule; ties go to the vector of the lowest sender
unum. A vector naming only its sender's role (the rcssservermj compact
codec carries no more) is not a team view and does not count; with no
vector at all the own proposal stands. Finally every agent runs
:func:`assign_slots` with those roles as preferences on the shared
positions (the players' own positions from their latest messages).

Why no two players take the same slot: everything above is a deterministic
function of (positions, formation, Hero, heard vectors) -- sorted by unum,
ties broken by unum, the same float operations in the same order -- and
every teammate hears the same messages in the same cycle. Two agents with
the same inputs compute the same assignment, which gives each slot to at
most one player. Inputs differ only when a message is lost or an agent has
just joined; the plurality then absorbs a single divergent vector.
"""

from __future__ import annotations

import functools
import math
from collections import Counter
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from shared.field import GOALIE_UNUM
from shared.team_message import Role
from services.coordinator.formation import Formation

__all__ = [
    "RoleError",
    "Assignment",
    "RoleAssignment",
    "RolePlan",
    "bottleneck_assignment",
    "assign_slots",
    "normalize_roles",
    "consensus",
    "plan_roles",
    "GOALIE_UNUM",
    "MISMATCH_COST_M",
]

#: Extra cost of a slot of another role code than the player's preference:
#: more than any walk on any field (the 105 x 68 m field's diagonal is 125 m).
MISMATCH_COST_M = 1000.0


class RoleError(ValueError):
    """Bad input to the role assignment (a shape, a non-finite distance, an unum out of range)."""


@dataclass(frozen=True)
class Assignment:
    """``cols[i]``: the column (slot) of row i; ``bottleneck`` its largest cost, ``total`` the sum."""

    cols: np.ndarray
    bottleneck: float
    total: float


def _feasible(cost: np.ndarray, threshold: float) -> bool:
    """A complete assignment using only entries <= threshold exists."""
    above = (cost > threshold).astype(float)
    rows, cols = linear_sum_assignment(above)
    return above[rows, cols].sum() == 0.0


def bottleneck_assignment(cost: np.ndarray) -> Assignment:
    """The assignment of rows to distinct columns minimizing the largest cost, then the total.

    ``cost``: (k, m), k <= m, finite. Math in the module docstring.
    Deterministic: the same matrix always gives the same assignment.
    """
    cost = np.asarray(cost, dtype=float)
    if cost.ndim != 2:
        raise RoleError(f"cost must be a 2-D matrix, got shape {cost.shape}")
    k, m = cost.shape
    if k > m:
        raise RoleError(f"more rows ({k}) than columns ({m}): someone would have no slot")
    if not np.all(np.isfinite(cost)):
        raise RoleError("cost matrix must be finite")
    if k == 0:
        return Assignment(np.zeros(0, dtype=int), 0.0, 0.0)
    levels = np.unique(cost)
    # Every row needs an entry <= t*, and with as many rows as columns every column too: the
    # search starts at that bound, where the bottleneck usually is (one test instead of log2 of
    # the levels).
    bound = float(np.max(np.min(cost, axis=1)))
    if k == m:
        bound = max(bound, float(np.max(np.min(cost, axis=0))))
    lo, hi = int(np.searchsorted(levels, bound)), len(levels) - 1  # levels[hi] is always feasible
    if lo < hi and _feasible(cost, levels[lo]):
        hi = lo
    while lo < hi:
        mid = (lo + hi) // 2
        if _feasible(cost, levels[mid]):
            hi = mid
        else:
            lo = mid + 1
    bottleneck = float(levels[lo])
    big = k * float(np.max(np.abs(cost))) + 1.0
    capped = np.where(cost <= bottleneck, cost, big)
    rows, cols = linear_sum_assignment(capped)
    out = np.empty(k, dtype=int)
    out[rows] = cols
    return Assignment(out, bottleneck, float(cost[np.arange(k), out].sum()))


@dataclass(frozen=True)
class RoleAssignment:
    """Who does what. Index ``unum - 1`` everywhere.

    ``roles``: one :class:`Role` per player (at most one ``HERO`` and one
    ``GOALIE``). ``slots``: the formation slot of each player, None for the
    Hero and players without a position. ``targets``: (N, 2) slot positions,
    NaN where there is no slot. ``bottleneck_m`` / ``total_m``: the longest
    and the summed distance of the field players to their slots.
    """

    roles: tuple[Role, ...]
    slots: tuple[int | None, ...]
    targets: np.ndarray
    bottleneck_m: float
    total_m: float

    def target_of(self, unum: int) -> tuple[float, float] | None:
        t = self.targets[unum - 1]
        return None if np.isnan(t[0]) else (float(t[0]), float(t[1]))


def _check_unum(unum: object, players: int, what: str) -> int:
    if isinstance(unum, bool) or not isinstance(unum, (int, np.integer)) or not 1 <= unum <= players:
        raise RoleError(f"{what} must be an unum 1..{players}, got {unum!r}")
    return int(unum)


def _check_positions(positions: Mapping[int, Sequence[float]], players: int) -> dict[int, tuple[float, float]]:
    out = {}
    for unum, xy in positions.items():
        _check_unum(unum, players, "a position's key")
        try:
            x, y = (float(v) for v in xy)
        except (TypeError, ValueError):
            raise RoleError(f"player {unum}: position must be (x, y) metres, got {xy!r}") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise RoleError(f"player {unum}: position must be finite, got ({x}, {y})")
        out[int(unum)] = (x, y)
    return out


def assign_slots(
    positions: Mapping[int, Sequence[float]],
    formation: Formation,
    hero: int | None,
    preferred: Sequence[Role | int] | None = None,
    mismatch_cost_m: float = MISMATCH_COST_M,
) -> RoleAssignment:
    """The roles and slots of the whole team (module docstring, "Who goes where").

    ``positions``: unum -> (x, y) m for the players whose position is known.
    ``hero``: the elected Hero or None. ``preferred``: one role code per
    player (the team's consensus), or None for pure distance.
    """
    n = formation.players
    pos = _check_positions(positions, n)
    if hero is not None:
        hero = _check_unum(hero, n, "hero")
    if preferred is not None and len(preferred) != n:
        raise RoleError(f"preferred roles must have one entry per player ({n}), got {len(preferred)}")
    roles = [Role.UNKNOWN] * n
    slots: list[int | None] = [None] * n
    targets = np.full((n, 2), np.nan)
    if hero is not None:
        roles[hero - 1] = Role.HERO
    if hero != GOALIE_UNUM:
        roles[0], slots[0] = Role.GOALIE, 0
        targets[0] = formation.targets[0]

    players = [u for u in range(2, n + 1) if u != hero and u in pos]
    field_slots = list(range(1, n))[: len(players)]
    if players:
        xy = np.array([pos[u] for u in players])
        slot_xy = formation.targets[field_slots]
        dist = np.hypot(xy[:, None, 0] - slot_xy[None, :, 0], xy[:, None, 1] - slot_xy[None, :, 1])
        cost = dist
        if preferred is not None:
            want = np.array([int(preferred[u - 1]) for u in players])
            have = np.array([int(formation.roles[s]) for s in field_slots])
            cost = dist + mismatch_cost_m * (want[:, None] != have[None, :])
        chosen = bottleneck_assignment(cost).cols
        for i, u in enumerate(players):
            s = field_slots[chosen[i]]
            roles[u - 1], slots[u - 1] = formation.roles[s], s
            targets[u - 1] = formation.targets[s]
        walked = dist[np.arange(len(players)), chosen]
        bottleneck, total = float(walked.max()), float(walked.sum())
    else:
        bottleneck = total = 0.0
    return RoleAssignment(tuple(roles), tuple(slots), targets, bottleneck, total)


def normalize_roles(roles: Sequence[Role | int], hero: int | None) -> tuple[Role, ...]:
    """``roles`` made consistent with the elected ``hero`` and the goalie rule.

    The Hero's entry becomes ``HERO`` and the player the vector called Hero
    takes the role the Hero had; with no Hero the old one becomes
    ``UNKNOWN``. Player 1 is ``GOALIE`` unless it is the Hero; nobody else is.
    """
    try:
        codes = tuple(int(r) for r in roles)
        hash(hero)
    except (TypeError, ValueError):  # not integer codes, or an unhashable hero: the slow path says what is wrong
        return _normalize_roles(roles, hero)
    return _normalized(codes, hero)


@functools.lru_cache(maxsize=4096, typed=True)  # typed: a hero True is refused, not taken for 1
def _normalized(codes: tuple[int, ...], hero: int | None) -> tuple[Role, ...]:
    """:func:`normalize_roles` of integer codes, memoized: every agent normalizes the same heard vectors
    every cycle (a vector changes only when its sender speaks again)."""
    return _normalize_roles(codes, hero)


def _normalize_roles(roles: Sequence[Role | int], hero: int | None) -> tuple[Role, ...]:
    try:
        out = [Role(int(r)) for r in roles]
    except ValueError as exc:
        raise RoleError(f"roles hold a code that is not a Role: {exc}") from None
    n = len(out)
    if hero is not None:
        _check_unum(hero, n, "hero")
    old = [i for i, r in enumerate(out) if r == Role.HERO]
    if hero is not None and out[hero - 1] != Role.HERO:
        vacated = out[hero - 1]
        for i in old:
            out[i] = vacated
        out[hero - 1] = Role.HERO
    elif hero is None:
        for i in old:
            out[i] = Role.UNKNOWN
    for i in range(1, n):
        if out[i] == Role.GOALIE:
            out[i] = Role.UNKNOWN
    if n and hero != GOALIE_UNUM:
        out[0] = Role.GOALIE
    return tuple(out)


def _is_team_view(roles: Sequence[int], sender: int) -> bool:
    """More than the sender's own role: a compact-codec message is not a team view."""
    return any(int(r) != Role.UNKNOWN for i, r in enumerate(roles) if i != sender - 1)


def consensus(
    vectors: Mapping[int, Sequence[Role | int]],
    proposal: Sequence[Role | int],
    hero: int | None,
) -> tuple[Role, ...]:
    """The team's role vector: the plurality of the heard full vectors (module docstring).

    ``vectors``: per sender unum, the role vector of its latest message (the
    agent's own as sent). ``proposal``: the agent's own current vector, used
    only when no full vector is known. Both are normalized to ``hero``.
    """
    n = len(proposal)
    counts: Counter[tuple[Role, ...]] = Counter()
    first_sender: dict[tuple[Role, ...], int] = {}
    for sender in sorted(vectors):
        _check_unum(sender, n, "a sender")
        v = vectors[sender]
        if len(v) != n:
            raise RoleError(f"player {sender}'s role vector has {len(v)} entries, the team {n}")
        if not _is_team_view(v, sender):
            continue
        key = normalize_roles(v, hero)
        counts[key] += 1
        first_sender.setdefault(key, sender)
    if not counts:
        return normalize_roles(proposal, hero)
    return min(counts, key=lambda key: (-counts[key], first_sender[key]))


@dataclass(frozen=True)
class RolePlan:
    """One cycle's roles: ``proposal`` (to say), ``team_roles`` (the consensus), ``assignment`` (to do)."""

    proposal: RoleAssignment
    team_roles: tuple[Role, ...]
    assignment: RoleAssignment


def plan_roles(
    positions: Mapping[int, Sequence[float]],
    formation: Formation,
    hero: int | None,
    vectors: Mapping[int, Sequence[Role | int]] | None = None,
) -> RolePlan:
    """The proposal from ``positions``, the consensus with the heard ``vectors``, and the slots that follow.

    Use the shared positions (each player's own position from its latest
    message, the agent's own as sent) so that every agent computes the same.
    """
    proposal = assign_slots(positions, formation, hero)
    team_roles = consensus(vectors or {}, proposal.roles, hero)
    if team_roles == proposal.roles:
        # The team agrees with the proposal (most cycles): the proposal keeps every player's code and
        # has the least bottleneck, then the least total, of all assignments, so it is also the best of
        # those that keep every code, which is what the assignment with these preferences solves for.
        return RolePlan(proposal, team_roles, proposal)
    assignment = assign_slots(positions, formation, hero, preferred=team_roles)
    return RolePlan(proposal, team_roles, assignment)
