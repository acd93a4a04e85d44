"""Role assignment: bottleneck-first matching, slots and roles, the team consensus."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from shared.field import SIMSPARK_FIELD
from shared.team_message import Role
from services.coordinator.formation import FormationKind, make_formation, slot_roles
from services.coordinator.roles import (
    RoleError,
    assign_slots,
    bottleneck_assignment,
    consensus,
    normalize_roles,
    plan_roles,
)

FIELD = SIMSPARK_FIELD
N = 11
U, H, G, D, M, F, S = (Role.UNKNOWN, Role.HERO, Role.GOALIE, Role.DEFENDER, Role.MIDFIELDER,
                       Role.FORWARD, Role.SUPPORTER)


def _brute_force(cost):
    """(max, sum) lexicographic optimum over every injective assignment."""
    k, m = cost.shape
    best = None
    for cols in itertools.permutations(range(m), k):
        vals = cost[np.arange(k), list(cols)]
        key = (vals.max(), vals.sum())
        if best is None or key < best:
            best = key
    return best


# --- bottleneck-first ------------------------------------------------------------------------
def test_bottleneck_first_differs_from_min_total():
    cost = np.array([[0.0, 4.0], [4.0, 5.0]])
    rows, cols = linear_sum_assignment(cost)
    assert list(cols) == [0, 1]  # min total 5, but one player walks 5
    a = bottleneck_assignment(cost)
    assert list(a.cols) == [1, 0]  # longest walk 4 (total 8)
    assert (a.bottleneck, a.total) == (4.0, 8.0)


def test_total_is_minimized_within_the_bottleneck():
    # Row 2 forces a bottleneck of 9; among the assignments within it the total picks [0, 1, 2].
    cost = np.array([[1.0, 2.0, 9.0], [2.0, 1.0, 9.0], [9.0, 9.0, 9.0]])
    a = bottleneck_assignment(cost)
    assert list(a.cols) == [0, 1, 2] and a.bottleneck == 9.0 and a.total == 11.0


@pytest.mark.parametrize("shape", [(5, 5), (4, 6), (3, 7), (1, 4)])
def test_matches_brute_force(shape):
    rng = np.random.default_rng(11)
    for _ in range(25):
        cost = np.round(rng.uniform(0.0, 10.0, shape), 1)  # rounding makes ties common
        a = bottleneck_assignment(cost)
        assert len(set(a.cols.tolist())) == shape[0]
        assert (a.bottleneck, a.total) == pytest.approx(_brute_force(cost))


def test_bottleneck_bad_input():
    with pytest.raises(RoleError):
        bottleneck_assignment(np.zeros((3, 2)))
    with pytest.raises(RoleError):
        bottleneck_assignment(np.array([[np.nan, 1.0]]))
    assert bottleneck_assignment(np.zeros((0, 3))).cols.size == 0


# --- slots and roles ------------------------------------------------------------------------------
def _positions(rng, n=N, missing=()):
    return {u: tuple(rng.uniform([-14, -9], [14, 9])) for u in range(1, n + 1) if u not in missing}


def _check_valid(a, formation):
    taken = [s for s in a.slots if s is not None]
    assert len(taken) == len(set(taken)), "two players in one slot"
    assert a.roles.count(H) <= 1 and a.roles.count(G) <= 1
    for unum, s in enumerate(a.slots, start=1):
        if s is not None:
            assert a.roles[unum - 1] == formation.roles[s]
            np.testing.assert_array_equal(a.targets[unum - 1], formation.targets[s])


def test_hero_has_no_slot_and_goalie_keeps_the_goal():
    rng = np.random.default_rng(3)
    formation = make_formation(FormationKind.ATTACK, (8.0, 2.0), FIELD)
    pos = _positions(rng)
    a = assign_slots(pos, formation, hero=6)
    _check_valid(a, formation)
    assert a.roles[5] == H and a.slots[5] is None and a.target_of(6) is None
    assert a.roles[0] == G and a.slots[0] == 0
    # 9 field players for 10 field slots: the first 9 in priority order are used, a forward is dropped.
    assert sorted(s for s in a.slots[1:] if s is not None) == list(range(1, 10))
    # The goalie as Hero: nobody else takes the goal.
    b = assign_slots(pos, formation, hero=1)
    _check_valid(b, formation)
    assert b.roles[0] == H and 0 not in b.slots and G not in b.roles


def test_players_without_a_position_get_no_slot():
    formation = make_formation(FormationKind.MIDFIELD, (0.0, 0.0), FIELD)
    a = assign_slots(_positions(np.random.default_rng(4), missing=(4, 9)), formation, hero=None)
    _check_valid(a, formation)
    assert a.roles[3] == U and a.roles[8] == U and a.slots[3] is None
    assert sum(s is not None for s in a.slots) == N - 2


def test_the_assignment_keeps_the_longest_walk_short():
    # A defender slot and a midfielder slot on one line; player 2 on the defender slot, player 3 behind it.
    formation = make_formation(FormationKind.MIDFIELD, (0.0, 0.0), FIELD, players=3)
    d_xy, m_xy = formation.targets[1], formation.targets[2]  # slot 0 is the goalie's
    pos = {2: tuple(d_xy), 3: tuple(d_xy + (d_xy - m_xy) * 0.2 + (0.0, 0.5))}
    dist = np.array([[np.hypot(*(np.array(pos[u]) - s)) for s in (d_xy, m_xy)] for u in (2, 3)])
    assert list(linear_sum_assignment(dist)[1]) == [0, 1]  # min total: 3 walks past 2, the longest walk
    a = assign_slots(pos, formation, hero=None)
    assert a.slots[1] == 2 and a.slots[2] == 1  # bottleneck-first: 2 steps up, 3 takes the defender slot
    assert a.bottleneck_m == pytest.approx(dist[0, 1]) and a.bottleneck_m < dist[1, 1]


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 2**31 - 1),
    st.sampled_from(list(FormationKind)),
    st.one_of(st.none(), st.integers(1, N)),
    st.sets(st.integers(2, N), max_size=4),
)
def test_no_slot_is_taken_twice_property(seed, kind, hero, missing):
    rng = np.random.default_rng(seed)
    ball = tuple(rng.uniform([-15, -10], [15, 10]))
    formation = make_formation(kind, ball, FIELD)
    pos = _positions(rng, missing=missing)
    a = assign_slots(pos, formation, hero)
    _check_valid(a, formation)
    slotted = {u for u, s in enumerate(a.slots, start=1) if s is not None}
    expected = {u for u in pos if u != hero} | ({1} if hero != 1 else set())
    assert slotted == expected


def test_preferences_keep_codes_where_the_formation_has_room():
    formation = make_formation(FormationKind.MIDFIELD, (0.0, 0.0), FIELD)
    rng = np.random.default_rng(5)
    pos = _positions(rng)
    free = assign_slots(pos, formation, hero=None)
    # Ask for the roles of the free assignment with two players' codes swapped.
    i = free.roles.index(D)
    j = free.roles.index(F)
    wanted = list(free.roles)
    wanted[i], wanted[j] = F, D
    a = assign_slots(pos, formation, hero=None, preferred=wanted)
    _check_valid(a, formation)
    assert a.roles == tuple(wanted)


# --- consensus -----------------------------------------------------------------------------------------
def test_normalize_roles_moves_a_stale_hero():
    stale = (G, D, H, M, F, U)
    assert normalize_roles(stale, hero=4) == (G, D, M, H, F, U)  # 3 takes 4's old role
    assert normalize_roles(stale, hero=None) == (G, D, U, M, F, U)
    assert normalize_roles((D, G, M), hero=None) == (G, U, M)  # the goalie rule
    assert normalize_roles((H, D, M), hero=1) == (H, D, M)


def test_consensus_is_the_plurality_and_ties_go_to_the_lowest_sender():
    a = (G, D, M, F, S)
    b = (G, M, D, F, S)
    proposal = (G, F, M, D, S)
    assert consensus({2: a, 3: b, 5: b}, proposal, hero=None) == b
    assert consensus({3: b, 2: a}, proposal, hero=None) == a  # 1 vs 1: lowest sender
    # A vector with only its sender's role (the compact codec) is no team view.
    assert consensus({4: (U, U, U, F, U)}, proposal, hero=None) == proposal
    assert consensus({}, proposal, hero=None) == proposal
    # Vectors that differ only by a stale Hero agree after normalization.
    c = (G, D, H, F, S)
    d = (G, D, M, F, H)
    assert consensus({2: c, 3: d, 4: a}, proposal, hero=5) == (G, D, M, F, H)
    with pytest.raises(RoleError):
        consensus({2: (G, D)}, proposal, hero=None)


def test_two_agents_with_the_same_inputs_never_claim_the_same_slot():
    rng = np.random.default_rng(9)
    for _ in range(20):
        ball = tuple(rng.uniform([-15, -10], [15, 10]))
        kind = FormationKind(rng.choice([k.value for k in FormationKind]))
        formation = make_formation(kind, ball, FIELD)
        pos = _positions(rng)
        hero = int(rng.integers(1, N + 1))
        # Heard vectors: a mix of proposals computed from slightly different data.
        vectors = {}
        for sender in range(1, N + 1):
            jitter = {u: (x + rng.normal(0, 0.5), y + rng.normal(0, 0.5)) for u, (x, y) in pos.items()}
            vectors[sender] = assign_slots(jitter, formation, hero).roles
        shuffled = dict(sorted(vectors.items(), key=lambda kv: rng.random()))
        plan_a = plan_roles(pos, formation, hero, vectors)
        plan_b = plan_roles(dict(reversed(list(pos.items()))), formation, hero, shuffled)
        assert plan_a.assignment.slots == plan_b.assignment.slots
        assert plan_a.team_roles == plan_b.team_roles
        _check_valid(plan_a.assignment, formation)


def test_a_stale_vector_from_another_formation_still_gives_distinct_slots():
    rng = np.random.default_rng(10)
    pos = _positions(rng)
    old = make_formation(FormationKind.DEFEND, (-8.0, 0.0), FIELD)  # 4 defenders
    new = make_formation(FormationKind.ATTACK, (8.0, 0.0), FIELD)  # 2 defenders
    stale = assign_slots(pos, old, hero=7).roles
    plan = plan_roles(pos, new, hero=7, vectors={u: stale for u in range(2, 9)})
    assert plan.team_roles == stale
    _check_valid(plan.assignment, new)
    assert plan.assignment.roles.count(D) == slot_roles(FormationKind.ATTACK, N).count(D)


def test_bad_input_raises():
    formation = make_formation(FormationKind.MIDFIELD, (0.0, 0.0), FIELD)
    with pytest.raises(RoleError):
        assign_slots({12: (0.0, 0.0)}, formation, hero=None)
    with pytest.raises(RoleError):
        assign_slots({2: (np.inf, 0.0)}, formation, hero=None)
    with pytest.raises(RoleError):
        assign_slots({2: (0.0, 0.0)}, formation, hero=0)
    with pytest.raises(RoleError):
        assign_slots({2: (0.0, 0.0)}, formation, hero=None, preferred=[D] * 3)
