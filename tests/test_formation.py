"""Formations: team-size and field parameterization, clamping, slot roles, selection hysteresis."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from shared.field import SIMSPARK_FIELD
from shared.team_message import Role
from services.coordinator.formation import (
    FormationError,
    FormationKind,
    FormationParams,
    FormationSelector,
    formation_targets,
    line_counts,
    make_formation,
    slot_roles,
    zone_of,
)

# The rcssservermj 7-v-7 field (spec/rcssservermj.md: 55 x 36 m, goal 3.66 m, the server's penalty area).
MJ7 = dataclasses.replace(
    SIMSPARK_FIELD, name="mj7", length=55.0, width=36.0, goal_width=3.66,
    penalty_depth=9.0, penalty_width=33.0, players_per_team=7,
)
PARAMS = FormationParams()


def _balls(field, n=9):
    """Ball positions over the field and a little beyond it (the margin a ball can roll into)."""
    xs = np.linspace(-field.half_length - 1.5, field.half_length + 1.5, n)
    ys = np.linspace(-field.half_width - 1.5, field.half_width + 1.5, n)
    return [(float(x), float(y)) for x in xs for y in ys]


@pytest.mark.parametrize(
    "players, expected",
    [
        (11, {"defend": (1, 4, 3, 2), "midfield": (1, 3, 3, 3), "attack": (1, 2, 3, 4)}),
        (7, {"defend": (1, 2, 2, 1), "midfield": (1, 2, 2, 1), "attack": (1, 1, 2, 2)}),
    ],
)
def test_line_counts_for_both_team_sizes(players, expected):
    for kind, counts in expected.items():
        assert line_counts(FormationKind(kind), players) == counts
        assert sum(counts) == players - 1


def test_small_teams_have_no_supporter_and_keep_every_player():
    assert line_counts(FormationKind.MIDFIELD, 3) == (0, 1, 1, 0)
    assert line_counts(FormationKind.ATTACK, 1) == (0, 0, 0, 0)
    for n in range(1, 12):
        for kind in FormationKind:
            assert sum(line_counts(kind, n)) == n - 1


@pytest.mark.parametrize("field", [SIMSPARK_FIELD, MJ7], ids=["simspark", "mj7"])
def test_slot_roles_goalie_first_then_priority_order(field):
    n = field.players_per_team
    for kind in FormationKind:
        roles = slot_roles(kind, n)
        assert len(roles) == n
        assert roles[0] == Role.GOALIE and roles.count(Role.GOALIE) == 1
        assert roles[1] == Role.SUPPORTER
        assert Role.HERO not in roles
        # Defenders before midfielders before forwards: a short team drops forwards first.
        order = [r for r in roles[2:]]
        assert order == sorted(order, key=[Role.DEFENDER, Role.MIDFIELDER, Role.FORWARD].index)


@pytest.mark.parametrize("field", [SIMSPARK_FIELD, MJ7], ids=["simspark", "mj7"])
def test_targets_are_clamped_to_the_field_and_out_of_the_own_area(field):
    n = field.players_per_team
    lim_x = field.half_length - PARAMS.edge_margin_m + 1e-9
    lim_y = field.half_width - PARAMS.edge_margin_m + 1e-9
    area_front = -field.half_length + field.penalty_depth + PARAMS.area_clearance_m
    for kind in FormationKind:
        for ball in _balls(field):
            t = formation_targets(kind, ball, field)
            assert t.shape == (n, 2) and np.all(np.isfinite(t))
            assert np.all(np.abs(t[1:, 0]) <= lim_x) and np.all(np.abs(t[1:, 1]) <= lim_y)
            # Field players stay out of our penalty area (grown by the clearance) ...
            inside = (t[1:, 0] < area_front - 1e-9) & (
                np.abs(t[1:, 1]) < field.penalty_width / 2 + PARAMS.area_clearance_m - 1e-9
            )
            assert not np.any(inside), (kind, ball, t)
            # ... the goalie stays in front of its goal, between the posts.
            assert field.own_goal_x < t[0, 0] <= field.own_goal_x + PARAMS.goalie_advance_m + 1e-9
            assert abs(t[0, 1]) <= field.goal_half_width - PARAMS.goalie_post_margin_m + 1e-9
            # Clamping never stacks two field slots.
            d = np.hypot(*(t[1:, None, :] - t[None, 1:, :]).transpose(2, 0, 1))
            np.fill_diagonal(d, np.inf)
            assert d.min() >= PARAMS.min_separation_m - 1e-6, (kind, ball)


def test_field_slots_keep_clear_of_the_ball_except_where_an_edge_forbids():
    """No field slot within ball_clearance_m of the ball, wherever the ball is (corners aside)."""
    for field in (SIMSPARK_FIELD, MJ7):
        for kind in FormationKind:
            for ball in [(0.0, 0.0), (3.0, -2.0), (-6.0, 4.0), (0.5 * field.half_length, 0.0)]:
                t = formation_targets(kind, ball, field)
                d = np.hypot(t[1:, 0] - ball[0], t[1:, 1] - ball[1])
                assert d.min() >= PARAMS.ball_clearance_m - 1e-6, (kind, ball)
    # Without the clearance the centre midfielder of the midfield formation stands on a ball at
    # x = -7.5 m (its line: -0.25 L/2 + 0.5 x = x).
    t = formation_targets(FormationKind.MIDFIELD, (-7.5, 0.0), SIMSPARK_FIELD,
                          params=dataclasses.replace(PARAMS, ball_clearance_m=0.0))
    assert np.hypot(t[1:, 0] + 7.5, t[1:, 1]).min() < 1.0


def test_lines_scale_with_the_field():
    """The same formation on the two fields: line depths are the same fractions of L/2."""
    no_clearance = dataclasses.replace(PARAMS, ball_clearance_m=0.0)  # the forward on the centre spot stays
    for field in (SIMSPARK_FIELD, MJ7):
        f = make_formation(FormationKind.MIDFIELD, (0.0, 0.0), field, params=no_clearance)
        depths = PARAMS.shapes[FormationKind.MIDFIELD].depths
        for role, depth in zip((Role.MIDFIELDER, Role.FORWARD), depths[1:]):
            xs = f.targets[[i for i, r in enumerate(f.roles) if r == role], 0]
            np.testing.assert_allclose(xs, depth * field.half_length)
        # The lines span the same fraction of the width.
        ys = f.targets[[i for i, r in enumerate(f.roles) if r == Role.MIDFIELDER], 1]
        assert ys.max() <= PARAMS.spread * field.half_width * (1 - PARAMS.ball_gain_y) + 1e-9
        assert ys.max() > 0.2 * field.half_width


def test_forwards_wait_ahead_of_the_ball_where_a_kick_lands_but_not_on_the_goal_line():
    kind = FormationKind.MIDFIELD
    forwards = lambda f: f.targets[[i for i, r in enumerate(f.roles) if r == Role.FORWARD], 0]
    # Ball at x = 3: the line alone would put them at 0.35 * 15 + 0.5 * 3 = 6.75 m; the lead makes it 8 m.
    f = make_formation(kind, (3.0, -1.0), SIMSPARK_FIELD)
    np.testing.assert_allclose(forwards(f), 3.0 + PARAMS.forward_lead_m)
    # Near their goal the lead stops forward_goal_gap_m before the goal line (give or take the
    # separation of the four forwards round the ball).
    f = make_formation(FormationKind.ATTACK, (11.0, 0.0), SIMSPARK_FIELD)
    np.testing.assert_allclose(forwards(f), SIMSPARK_FIELD.half_length - PARAMS.forward_goal_gap_m, atol=0.1)
    # Without the lead they stand on their line.
    no_lead = dataclasses.replace(PARAMS, forward_lead_m=0.0)
    f = make_formation(kind, (3.0, -1.0), SIMSPARK_FIELD, params=no_lead)
    np.testing.assert_allclose(forwards(f), PARAMS.shapes[kind].depths[2] * SIMSPARK_FIELD.half_length + 1.5)


def test_team_size_comes_from_the_argument_not_only_the_field():
    assert formation_targets(FormationKind.ATTACK, (3.0, 1.0), SIMSPARK_FIELD, players=7).shape == (7, 2)
    assert formation_targets(FormationKind.ATTACK, (3.0, 1.0), MJ7, players=11).shape == (11, 2)


def test_lines_follow_the_ball():
    kind = FormationKind.MIDFIELD
    a = make_formation(kind, (0.0, 0.0), SIMSPARK_FIELD)
    b = make_formation(kind, (2.0, 1.0), SIMSPARK_FIELD)
    mids = [i for i, r in enumerate(a.roles) if r == Role.MIDFIELDER]
    gain = PARAMS.shapes[kind].ball_gain_x
    np.testing.assert_allclose(b.targets[mids, 0] - a.targets[mids, 0], gain * 2.0)
    np.testing.assert_allclose(b.targets[mids, 1] - a.targets[mids, 1], PARAMS.ball_gain_y * 1.0)
    # The supporter stands behind the ball, towards the middle.
    sx, sy = b.targets[1]
    assert sx == pytest.approx(2.0 - PARAMS.supporter_back_m)
    assert sy == pytest.approx(1.0 - PARAMS.supporter_side_m)
    # Deeper formations stand deeper for the same ball.
    means = [make_formation(k, (0.0, 0.0), SIMSPARK_FIELD).targets[1:, 0].mean() for k in FormationKind]
    assert means[0] < means[1] < means[2]


def test_goalie_narrows_the_angle():
    g = formation_targets(FormationKind.DEFEND, (-10.0, 4.0), SIMSPARK_FIELD)[0]
    assert g[1] > 0.0 and g[0] > SIMSPARK_FIELD.own_goal_x
    g2 = formation_targets(FormationKind.DEFEND, (-10.0, -4.0), SIMSPARK_FIELD)[0]
    assert g2[1] == pytest.approx(-g[1])


def test_zones():
    edge = PARAMS.zone_fraction * SIMSPARK_FIELD.half_length  # 5 m
    assert zone_of(-edge - 0.01, SIMSPARK_FIELD) == FormationKind.DEFEND
    assert zone_of(-edge + 0.01, SIMSPARK_FIELD) == FormationKind.MIDFIELD
    assert zone_of(edge + 0.01, SIMSPARK_FIELD) == FormationKind.ATTACK


@pytest.mark.parametrize("field", [SIMSPARK_FIELD, MJ7], ids=["simspark", "mj7"])
def test_selector_hysteresis(field):
    edge = PARAMS.zone_fraction * field.half_length
    margin = PARAMS.hysteresis_fraction * field.half_length
    sel = FormationSelector(field)
    assert sel.update(None) == FormationKind.MIDFIELD  # no ball yet: the initial formation
    assert sel.update((0.0, 0.0)) == FormationKind.MIDFIELD
    # Over the edge, but not by the margin: no switch.
    assert sel.update((edge + 0.9 * margin, 0.0)) == FormationKind.MIDFIELD
    assert sel.update((edge + 1.1 * margin, 0.0)) == FormationKind.ATTACK
    # Back inside the midfield zone, within the margin: stays attack.
    assert sel.update((edge - 0.9 * margin, 0.0)) == FormationKind.ATTACK
    assert sel.update(None) == FormationKind.ATTACK  # ball unknown: kept
    assert sel.update((edge - 1.1 * margin, 0.0)) == FormationKind.MIDFIELD
    # A jump over a zone (a long kick) goes straight to the ball's zone.
    sel.update((edge + 2 * margin, 0.0))
    assert sel.update((-field.half_length + 1.0, 0.0)) == FormationKind.DEFEND
    sel.reset()
    assert sel.kind == FormationKind.MIDFIELD
    assert sel.update((edge + 0.5 * margin, 0.0)) == FormationKind.ATTACK  # the first ball picks its zone


def test_a_ball_oscillating_on_an_edge_does_not_flip_the_formation():
    edge = PARAMS.zone_fraction * SIMSPARK_FIELD.half_length
    sel = FormationSelector(SIMSPARK_FIELD)
    sel.update((edge + 2.0, 0.0))
    rng = np.random.default_rng(7)
    kinds = {sel.update((edge + float(dx), 0.0)) for dx in rng.uniform(-1.2, 1.2, 200)}
    assert kinds == {FormationKind.ATTACK}


def test_bad_input_raises():
    with pytest.raises(FormationError):
        formation_targets(FormationKind.DEFEND, (float("nan"), 0.0), SIMSPARK_FIELD)
    with pytest.raises(FormationError):
        formation_targets(FormationKind.DEFEND, (0.0,), SIMSPARK_FIELD)
    with pytest.raises(FormationError):
        formation_targets(FormationKind.DEFEND, (0.0, 0.0), SIMSPARK_FIELD, players=0)
    with pytest.raises(ValueError):
        formation_targets("offside-trap", (0.0, 0.0), SIMSPARK_FIELD)
    with pytest.raises(FormationError):
        FormationParams(zone_fraction=1.5)
    with pytest.raises(FormationError):
        FormationSelector(SIMSPARK_FIELD).update((float("inf"), 0.0))
