"""The behaviour from the tactic decision, and the per-agent tactic core for the three experiment profiles.

:func:`decide_action` turns one agent's role into an :class:`~shared.schemas.Action`:

* fallen: get up (``Action.get_up``), nothing else;
* Hero: :func:`~services.coordinator.hero_behaviour.hero_action` -- meet
  the ball where it will stop, get behind it on the line from the opponent
  goal's centre (round it when in front), kick it toward the goal as soon as
  it is in the kick window (dribble where an opponent blocks the kick's
  lane); in an opponent's set piece wait away from the ball;
* goalie: stays on its goal line ``goalie_line_offset_m`` out, at the
  tracker's predicted goal-line crossing ``cross_y`` when the ball is rolling
  toward the goal mouth (clamped to the posts), else at its formation slot;
  always facing the ball (it steps sideways, never turns its back);
* the others: walk to their slot facing the ball, round the ball at
  ``avoid_ball_m`` (never through it, and out of the Hero's way: a player
  inside that radius first steps straight away from the ball); within
  ``keep_off_ball_m`` of the ball or of where it will stop a formation
  player never walks toward either (:func:`keep_off_ball`).

Every walk, the Hero's and the others', closes on a robot within
``contact_avoid_m`` no faster than :func:`limit_closing` allows: the server
topples players that meet fast, and a fallen Hero next to the ball leaves
the team without one for the 2 s it takes to get up. Other players lose
only the component toward the robot (they slide round it); the Hero's
walk slows as a whole (``hero_contact_slows``), so it keeps heading for
the ball instead of being turned aside by an opponent contesting it.

Before kick-off and after a goal the skeleton's beam logic runs unchanged.

:class:`Tactician` is the stateful per-agent core: formation (with
hysteresis), Hero (by profile), roles (consensus), then the action.
Profiles (:class:`Profile`):

* ``voting`` (the paper): the Hero is the tally of the latest vote of every
  player (heard messages, the own one as sent); formation ball, positions and
  role vectors come from the same messages, so all agents compute the same;
* ``nearest``: the same messages, but each agent is Hero when it believes it
  is nearest the ball (:func:`~services.coordinator.hero_vote.nearest_hero`), no vote;
* ``no-comm``: no messages at all; each agent follows its own vote on its
  own tracker's view, and assigns roles on its own data.

Wiring (one agent, each cycle)::

    decision = tactician.step(percept, pose, world, channel.latest().values())
    text = channel.compose(cycle, pose4, ball_xy, sees_ball, fallen, decision.proposal,
                           decision.vote.hero if decision.vote else None,
                           decision.vote.weight if decision.vote else 0.0)   # not in no-comm
    if text is not None:
        tactician.remember_sent(channel.decode_sent(text), cycle)
    publish(decision.action)

In the first turn (before every player has spoken once) agents still miss
each other's messages and may disagree for a few cycles; from then on, with
every message heard by everyone, they compute the same Hero and slots.

Frame: the agent's team frame (own goal at negative x), metres, radians, seconds.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field as dataclass_field
from enum import StrEnum
from typing import Iterable, Sequence

import numpy as np

from shared import ball_roll
from shared.field import FieldModel, wrap_angle
from shared.schemas import Action, AgentId, BallEstimate, Percept, Pose, TeamReport, WorldModel
from shared.team_message import Role, TeamMessage
from services.coordinator.hero_behaviour import HeroParams, around_ball, hero_action
from services.coordinator.formation import Formation, FormationKind, FormationParams, FormationSelector, make_formation
from services.coordinator.hero_vote import (
    GOALIE_UNUM,
    BallView,
    HeroElection,
    PlayerView,
    Vote,
    VoteParams,
    nearest_hero,
    quantize_weight,
    reference_ball,
    votes_from_reports,
)
from services.coordinator.roles import RolePlan, plan_roles
from services.coordinator.skeleton_behaviour import (
    BEAM_MODES,
    BehaviourParams,
    _opponent_set_piece,
    decide as skeleton_decide,
    is_fallen,
    kickoff_position,
    walk_to,
)
from services.tracker.ball import BallModel, TrackerInputError
from services.tracker.prediction import BallPrediction, predict_ball

__all__ = [
    "Profile",
    "TacticsParams",
    "Decision",
    "decide_action",
    "Tactician",
    "own_report",
    "limit_closing",
    "keep_off_ball",
]


class Profile(StrEnum):
    """The experiment's switches (module docstring)."""

    VOTING = "voting"
    NEAREST = "nearest"
    NO_COMM = "no-comm"


@dataclass(frozen=True)
class TacticsParams:
    """Behaviour gains and limits (m, m/s, rad, s) plus the vote's and the formation's parameters."""

    behaviour: BehaviourParams = dataclass_field(default_factory=BehaviourParams)
    vote: VoteParams = dataclass_field(default_factory=VoteParams)
    formation: FormationParams = dataclass_field(default_factory=FormationParams)
    hero: HeroParams = dataclass_field(default_factory=HeroParams)
    #: the others' paths keep this far from the ball (the formation keeps their slots farther)
    avoid_ball_m: float = 2.0
    #: at the slot when this near (then only turn to the ball)
    arrive_m: float = 0.15
    goalie_line_offset_m: float = 0.3
    goalie_post_margin_m: float = 0.15
    #: a predicted crossing this far outside a post still moves the goalie (to the post)
    goalie_cross_slack_m: float = 0.5
    #: heard reports older than this are ignored (below the slot counter's 1.28 s wrap)
    max_report_age_s: float = 1.0
    cycle_s: float = 0.02
    #: a said message reaches the teammates this many cycles later
    delivery_cycles: int = 1
    #: contact avoidance (:func:`limit_closing`): within ``contact_avoid_m`` of another robot (centres) the
    #: walk closes on it at most ``contact_floor_mps + contact_gain_per_s * (d - contact_body_m)``
    contact_avoid_m: float = 1.1
    contact_body_m: float = 0.35
    contact_floor_mps: float = 0.16
    contact_gain_per_s: float = 0.8
    #: the Hero's walk near a robot slows as a whole (keeps heading for the ball) instead of losing only
    #: its component toward the robot (which turns it aside)
    hero_contact_slows: bool = True
    #: a formation player this near the ball (or its rest point) never walks toward it (:func:`keep_off_ball`)
    keep_off_ball_m: float = 2.6
    #: near a rolling ball, a formation player also keeps off its rest point however far and off where it
    #: would meet it (:func:`keep_off_ball`); off: no measurable gain for voting in 16 games, and it took
    #: the no-comm team's accidental Heroes away (``experiments/hero-60s-c74375e/``)
    keep_off_ball_path: bool = False
    #: voting: a field player whose own vote names itself while the team elects another holds still,
    #: facing the ball, for up to this long (s) instead of walking to its slot (:meth:`Tactician.step`,
    #: "the understudy"); 0: never
    understudy_hold_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("avoid_ball_m", "arrive_m", "goalie_line_offset_m",
                     "goalie_post_margin_m", "goalie_cross_slack_m", "max_report_age_s", "cycle_s",
                     "contact_avoid_m", "contact_body_m", "contact_floor_mps", "contact_gain_per_s", "keep_off_ball_m",
                     "understudy_hold_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v}")
        for name in ("hero_contact_slows", "keep_off_ball_path"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        if self.cycle_s <= 0.0 or self.delivery_cycles < 0:
            raise ValueError("cycle_s must be > 0 and delivery_cycles >= 0")


# --- geometry helpers ---------------------------------------------------------------------------
def _way_to_slot(
    start: tuple[float, float], slot: tuple[float, float], ball: tuple[float, float], radius: float
) -> tuple[float, float]:
    """The next waypoint from ``start`` to ``slot`` keeping ``radius`` from the ball.

    Inside the radius, and the way to the slot not leading away from the
    ball, first step straight out of it (to ``1.2 radius``); otherwise
    :func:`~services.coordinator.hero_behaviour.around_ball`.
    """
    off = np.asarray(start, dtype=float) - np.asarray(ball, dtype=float)
    d = float(np.hypot(*off))
    if 1e-6 < d < radius and float(np.hypot(slot[0] - ball[0], slot[1] - ball[1])) >= radius:
        to_slot = np.asarray(slot, dtype=float) - np.asarray(start, dtype=float)
        if float(to_slot @ off) <= 0.5 * float(np.hypot(*to_slot)) * d:  # not within 60 deg of straight out
            w = np.asarray(ball) + 1.2 * radius * off / d
            return (float(w[0]), float(w[1]))
    return around_ball(start, slot, ball, radius)


def _look_at(pose: Pose, x: float, y: float, tilt: float) -> tuple[float, float]:
    pan = wrap_angle(math.atan2(y - pose.y, x - pose.x) - pose.theta)
    return (max(-1.5, min(1.5, pan)), tilt)


def _scan(t: float, p: BehaviourParams) -> tuple[float, float]:
    """The skeleton's slow sinusoidal head scan (keeps landmarks and the ball coming into view)."""
    return (p.scan_amplitude * math.sin(2 * math.pi * t / p.scan_period_s), -0.3)


def _cap_closing(
    pose: Pose, walk: tuple[float, float, float], caps: Sequence[tuple[float, float, float]],
    keep_direction: bool = False,
) -> tuple[float, float, float]:
    """``walk`` (body frame) with its team-frame component toward each point ``(x, y, allowed m/s)`` cut to
    ``allowed``, in the order given; the component across each line and the turn are kept.

    ``keep_direction``: instead, the whole walk is slowed (its direction and the turn kept) until no
    component toward a point exceeds its ``allowed`` (> 0; a point that allows 0 still cuts its component).
    """
    vx, vy, omega = walk
    if not caps or (vx == 0.0 and vy == 0.0):
        return walk
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    wx, wy = c * vx - s * vy, s * vx + c * vy  # the walk in the team frame
    scale = 1.0
    for tx, ty, allowed in caps:
        d = math.hypot(tx - pose.x, ty - pose.y)
        if d < 1e-6:
            continue
        nx, ny = (tx - pose.x) / d, (ty - pose.y) / d
        closing = wx * nx + wy * ny
        if closing > allowed:
            if keep_direction and allowed > 0.0:
                scale = min(scale, allowed / closing)
                continue
            wx -= (closing - allowed) * nx
            wy -= (closing - allowed) * ny
    wx, wy = scale * wx, scale * wy
    return (c * wx + s * wy, -s * wx + c * wy, omega)


def limit_closing(
    pose: Pose, walk: tuple[float, float, float], robots: Sequence[tuple[float, float]], p: TacticsParams,
    keep_direction: bool = False,
) -> tuple[float, float, float]:
    """``walk`` (body frame vx, vy m/s, omega rad/s) with its speed toward each near robot capped.

    The embedded server (and a real one) may topple both players of a
    contact closing faster than 0.4 m/s; two players of the same code capping
    their own closing speed at ``contact_floor_mps`` near contact close
    slower than that. For each robot at ``d < contact_avoid_m`` (nearest
    first, team-frame positions) the walk's component toward it is cut to
    ``min(max_speed, contact_floor_mps + contact_gain_per_s * max(d -
    contact_body_m, 0))``; the component across it (walking round) and the
    turn are kept. ``keep_direction`` (the Hero with ``hero_contact_slows``):
    the whole walk slows instead, so it still heads where it was going.
    """
    near = sorted((math.hypot(rx - pose.x, ry - pose.y), rx, ry) for rx, ry in robots)
    caps = [(rx, ry, min(p.behaviour.max_speed, p.contact_floor_mps + p.contact_gain_per_s
                         * max(d - p.contact_body_m, 0.0)))
            for d, rx, ry in near if d < p.contact_avoid_m]
    return _cap_closing(pose, walk, caps, keep_direction)


def keep_off_ball(
    pose: Pose, walk: tuple[float, float, float], ball: tuple[float, float], ball_velocity: tuple[float, float],
    p: TacticsParams,
) -> tuple[float, float, float]:
    """A formation player's ``walk`` without any component toward the ball, where it will stop, or where
    the player would meet it.

    Within ``keep_off_ball_m`` of the ball, or of its rest point ``ball + v / k``
    (``k`` the ball's speed decay, :class:`~services.coordinator.hero_behaviour.HeroParams`),
    the walk's component toward that point is removed: the ball is the
    Hero's, and a player walking at it (to a slot beyond it, or backing away
    along the path of a ball rolling at it) would be a second Hero.

    With ``p.keep_off_ball_path``, near the ball so is one following it to
    where it stops however far that is, or cutting across to where it would
    meet the rolling ball walking at ``p.behaviour.max_speed``
    (:func:`shared.ball_roll.meeting_points`): in the traces of 6a97095 most
    second Heroes were formation players within 2 m of a rolling ball
    walking toward its rest point, more than ``keep_off_ball_m`` away. Off
    by default: in 16 games it gained voting nothing measurable.
    """
    k = p.hero.ball_decay_per_s
    rest = (ball[0] + ball_velocity[0] / k, ball[1] + ball_velocity[1] / k)
    near_ball = p.keep_off_ball_path and math.hypot(ball[0] - pose.x, ball[1] - pose.y) < p.keep_off_ball_m
    points = [ball, rest]
    if near_ball and math.hypot(*ball_velocity) > 0.0:
        (mx, my), = ball_roll.meeting_points(np.asarray([[pose.x, pose.y]]), np.asarray(ball),
                                             np.asarray(ball_velocity), p.behaviour.max_speed, k,
                                             p.hero.intercept_max_s, p.hero.intercept_step_s)
        points.append((float(mx), float(my)))
    caps = [(x, y, 0.0) for x, y in points
            if near_ball or math.hypot(x - pose.x, y - pose.y) < p.keep_off_ball_m]
    if not p.keep_off_ball_path:  # one pass of cuts, as measured in every experiment before session 14
        return _cap_closing(pose, walk, caps)
    # Cutting one component can bring back another: repeat the cuts (they converge) until all hold.
    for _ in range(8):
        capped = _cap_closing(pose, walk, caps)
        if np.allclose(capped, walk, atol=1e-9):
            break
        walk = capped
    return walk


# --- the behaviour ---------------------------------------------------------------------------------
def _goalie_target(
    field: FieldModel, slot: tuple[float, float] | None, prediction: BallPrediction | None, p: TacticsParams
) -> tuple[float, float]:
    post = max(field.goal_half_width - p.goalie_post_margin_m, 0.0)
    if (
        prediction is not None
        and prediction.crosses_goal_line
        and prediction.cross_y is not None
        and abs(prediction.cross_y) <= field.goal_half_width + p.goalie_cross_slack_m
    ):
        return (field.own_goal_x + p.goalie_line_offset_m, min(max(prediction.cross_y, -post), post))
    if slot is not None:
        return slot
    return (field.own_goal_x + p.goalie_line_offset_m, 0.0)


def decide_action(
    agent: AgentId,
    field: FieldModel,
    percept: Percept,
    pose: Pose | None,
    world: WorldModel | None,
    role: Role,
    target_xy: tuple[float, float] | None,
    prediction: BallPrediction | None = None,
    params: TacticsParams | None = None,
    beamed: bool = False,
    players: int | None = None,
    hold: bool = False,
) -> Action:
    """This cycle's action for an agent in ``role`` with slot ``target_xy`` (module docstring).

    ``field`` in the agent's team frame; ``prediction``: the tracker's ball
    prediction (the goalie's crossing point); ``beamed``: a beam was sent
    recently (the skeleton's beam logic); ``players``: the team size (default
    the field's), for the kick-off spots. A field player without a slot
    holds its kick-off spot. ``hold``: a field player that is neither Hero
    nor goalie stands where it is, turning to face the ball (the understudy,
    :meth:`Tactician.step`).
    """
    p = params or TacticsParams()
    b = p.behaviour
    cycle = percept.cycle
    players = field.players_per_team if players is None else players
    if percept.play_mode in BEAM_MODES:
        return skeleton_decide(agent, field, percept, pose, world, b, beamed=beamed, players=players)
    if is_fallen(percept, b, pose):
        return Action(agent, cycle, get_up=True, walk=(0.0, 0.0, 0.0), head=(0.0, 0.0))
    scan = _scan(percept.server_time_s, b)
    if pose is None:
        return Action(agent, cycle, walk=(0.0, 0.0, 0.6), head=scan)
    ball_est = world.ball if world is not None else None
    if ball_est is None or ball_est.age_s > b.ball_memory_s:
        return Action(agent, cycle, walk=(0.0, 0.0, 0.8), head=scan)
    ball = (ball_est.x, ball_est.y)
    others = [pl for pl in (world.players if world else []) if not pl.lost and pl.age_s <= p.max_report_age_s
              and not (pl.teammate and pl.unum == agent.unum)]
    robots = [(pl.x, pl.y) for pl in others]

    if role == Role.HERO:
        theirs = [pl for pl in others if not pl.teammate]
        ours = [pl for pl in others if pl.teammate and pl.unum != GOALIE_UNUM]
        opp_set_piece = _opponent_set_piece(percept.play_mode, agent.side)
        action = hero_action(agent, cycle, field, pose, ball, (ball_est.vx, ball_est.vy),
                             [(pl.x, pl.y) for pl in theirs], opp_set_piece, p.hero, b,
                             teammates=[(pl.x, pl.y) for pl in ours],
                             opponent_velocities=[(pl.vx, pl.vy) for pl in theirs],
                             teammate_velocities=[(pl.vx, pl.vy) for pl in ours])
        if action.walk is not None and action.kick is None:
            action = dataclasses.replace(action, walk=limit_closing(pose, action.walk, robots, p,
                                                                    keep_direction=p.hero_contact_slows))
        return action

    face = math.atan2(ball[1] - pose.y, ball[0] - pose.x)
    if role == Role.GOALIE:
        final = _goalie_target(field, target_xy, prediction, p)
        waypoint = final
        walk = walk_to(pose, final[0], final[1], face, b, face_travel_beyond_m=math.inf)
        head = _look_at(pose, ball[0], ball[1], -0.4)
    else:
        if target_xy is None:
            hx, hy, _ = kickoff_position(field, agent.unum, players)
            target_xy = (hx, hy)
        final = (float(target_xy[0]), float(target_xy[1]))
        waypoint = _way_to_slot((pose.x, pose.y), final, ball, p.avoid_ball_m)
        walk = walk_to(pose, waypoint[0], waypoint[1], face, b)
        head = scan
    if waypoint == final and math.hypot(final[0] - pose.x, final[1] - pose.y) < p.arrive_m:
        walk = (0.0, 0.0, walk[2])  # at the slot: only keep turning to the ball
    elif hold and role != Role.GOALIE:
        # The understudy: stand, turning to face the ball.
        walk = walk_to(pose, pose.x, pose.y, face, b)
    if role != Role.GOALIE:
        walk = keep_off_ball(pose, walk, ball, (ball_est.vx, ball_est.vy), p)
    return Action(agent, cycle, walk=limit_closing(pose, walk, robots, p), head=head)


def _team_roles(roles: Sequence[int], players: int) -> list[int] | None:
    """A heard role vector cut to the team's ``players`` entries; None when it does not fit.

    The codec may be laid out for more players than the team has (11 slots
    for a 3-player team): the extra entries are then ``UNKNOWN`` and dropped.
    """
    if len(roles) < players or any(int(r) != Role.UNKNOWN for r in roles[players:]):
        return None
    return [int(r) for r in roles[:players]]


# --- the per-agent tactic core ------------------------------------------------------------------------
@dataclass(frozen=True)
class Decision:
    """One cycle's tactic decision of one agent.

    ``hero``: who this agent believes is the Hero. ``vote``: its vote this
    cycle (None: none; in ``nearest`` never). ``proposal``: the role vector
    to say (the message's roles field). ``role`` / ``target``: what this
    agent does. ``plan``: the role plan (proposal, consensus, assignment).
    """

    profile: Profile
    hero: int | None
    vote: Vote | None
    formation: FormationKind
    proposal: tuple[Role, ...]
    role: Role
    target: tuple[float, float] | None
    action: Action
    plan: RolePlan | None = None


def own_report(
    agent: AgentId, message: TeamMessage, sent_cycle: int, params: TacticsParams | None = None
) -> TeamReport:
    """Our own said ``message`` as the teammates get it: heard ``delivery_cycles`` after ``sent_cycle``."""
    p = params or TacticsParams()
    return TeamReport(
        listener=agent,
        cycle=sent_cycle + p.delivery_cycles,
        sender=message.sender,
        age_s=p.delivery_cycles * p.cycle_s,
        fallen=message.fallen,
        sees_ball=message.sees_ball,
        position_confident=message.position_confident,
        ball=message.ball,
        position=message.position,
        roles=[int(r) for r in message.roles],
        vote_hero=message.vote_hero,
        vote_weight=message.vote_weight,
        slot_counter=message.slot_counter,
    )


class Tactician:
    """One agent's tactic core (module docstring): call :meth:`step` once per percept.

    ``field``: in the agent's team frame. ``players``: the team size (default
    the field's). After saying a message, pass it (as decoded by the
    team's codec, so quantized as the teammates hear it) to
    :meth:`remember_sent`: it joins the agent's own data ``delivery_cycles``
    later, when the teammates hear it.
    """

    def __init__(
        self,
        agent: AgentId,
        field: FieldModel,
        players: int | None = None,
        profile: Profile | str = Profile.VOTING,
        params: TacticsParams | None = None,
    ) -> None:
        self.agent = agent
        self.field = field
        self.players = field.players_per_team if players is None else int(players)
        if not 1 <= agent.unum <= self.players:
            raise ValueError(f"agent {agent.unum} is not in a team of {self.players}")
        self.profile = Profile(profile)
        self.params = params or TacticsParams()
        self.formations = FormationSelector(field, self.params.formation)
        self.election = HeroElection(field, self.params.vote)
        self._sent: list[TeamReport] = []
        self._last_agreed_ball: tuple[float, float] | None = None
        #: the inputs of the last formation and role plan, and what they gave (see :meth:`_formation_and_plan`)
        self._plan_key: tuple | None = None
        self._plan_memo: RolePlan | None = None
        #: the formation laid out for the last (kind, ball) (it is never mutated)
        self._formation_key: tuple | None = None
        self._formation_memo: Formation | None = None
        #: role plans computed, and reused because their inputs had not changed
        self.plans_computed = 0
        self.plans_reused = 0
        #: the cycle this agent became the understudy (its vote names itself, the team elects another)
        self._understudy_since: int | None = None
        #: cycles it held still as the understudy
        self.understudy_cycles = 0

    # -- own messages ------------------------------------------------------------------------
    def remember_sent(self, message: TeamMessage, sent_cycle: int) -> None:
        """Record what this agent said in ``sent_cycle`` (see the class docstring)."""
        if message.sender != self.agent.unum:
            raise ValueError(f"message of player {message.sender}, this is player {self.agent.unum}")
        self._sent.append(own_report(self.agent, message, sent_cycle, self.params))
        del self._sent[:-4]

    def _own_sent(self, cycle: int) -> TeamReport | None:
        delivered = [r for r in self._sent if r.cycle <= cycle]
        return delivered[-1] if delivered else None

    # -- the views ----------------------------------------------------------------------------
    def _age_now(self, report: TeamReport, cycle: int) -> float:
        return report.age_s + (cycle - report.cycle) * self.params.cycle_s

    def _fresh_reports(self, reports: Iterable[TeamReport], cycle: int) -> dict[int, TeamReport]:
        """The latest delivered report per sender, own sent message included, none older than the limit."""
        latest: dict[int, TeamReport] = {}
        own = self._own_sent(cycle)
        for r in [*reports, *([own] if own is not None else [])]:
            if r.cycle > cycle or not 1 <= r.sender <= self.players:
                continue
            if r.sender == self.agent.unum and r is not own:
                continue  # only our own record stands for us
            age = self._age_now(r, cycle)
            if age > self.params.max_report_age_s:
                continue
            held = latest.get(r.sender)
            if held is None or age < self._age_now(held, cycle):
                latest[r.sender] = r
        return latest

    def _mates(self, world: WorldModel | None, fresh: dict[int, TeamReport], cycle: int) -> list[PlayerView]:
        """Teammates: from their messages when heard, else from the own tracker."""
        views: dict[int, PlayerView] = {}
        for unum, r in fresh.items():
            if unum != self.agent.unum:
                v = PlayerView.from_report(r, self._age_now(r, cycle))
                if v is not None:
                    views[unum] = v
        for est in world.players if world is not None else []:
            if est.teammate and est.unum != self.agent.unum and est.unum not in views \
                    and 1 <= est.unum <= self.players and est.age_s <= self.params.max_report_age_s:
                v = PlayerView.from_estimate(est)
                if v is not None:
                    views[est.unum] = v
        return [views[u] for u in sorted(views)]

    def _agreed_ball(self, fresh: dict[int, TeamReport], own_ball: BallEstimate | None, cycle: int):
        """The ball everyone computes from the same messages (:func:`reference_ball`), else the own."""
        ball = reference_ball(fresh.values(), cycle, self.params.cycle_s)
        if ball is not None:
            return ball
        if own_ball is not None and own_ball.age_s <= self.params.behaviour.ball_memory_s:
            return (own_ball.x, own_ball.y)
        return None

    def _formation_and_plan(
        self,
        kind: FormationKind,
        ball_xy: tuple[float, float],
        positions: dict[int, tuple[float, float]],
        hero: int | None,
        vectors: dict[int, list[int]],
    ) -> RolePlan:
        """The formation laid out for ``ball_xy`` and the role plan on it, reused while the inputs are the same.

        Both are pure functions of these inputs, and with voting the inputs are
        the heard messages (a new one every two cycles): the last plan is
        returned as is when nothing changed, the same plan a new computation
        would give (it is never mutated).
        """
        key = (kind, tuple(ball_xy), tuple(sorted((u, tuple(xy)) for u, xy in positions.items())), hero,
               tuple(sorted((u, tuple(v)) for u, v in vectors.items())))
        if key == self._plan_key and self._plan_memo is not None:
            self.plans_reused += 1
            return self._plan_memo
        formation_key = (kind, tuple(ball_xy))
        if formation_key != self._formation_key:
            # the agreed ball moves only when a message is heard: the layout often stays
            self._formation_key = formation_key
            self._formation_memo = make_formation(kind, ball_xy, self.field, self.players, self.params.formation)
            self._formation_memo.targets.flags.writeable = False
        plan = plan_roles(positions, self._formation_memo, hero, vectors)
        self._plan_key, self._plan_memo = key, plan
        self.plans_computed += 1
        return plan

    def _understudy(self, cycle: int, vote: Vote | None, hero: int | None) -> bool:
        """Whether to hold still this cycle as the understudy (``TacticsParams.understudy_hold_s``).

        With voting the team's Hero is the tally of the heard votes, a new one
        every two cycles; when the ball is kicked toward a player, its own
        vote names it at once, but the team elects it only a few messages
        later. Walking on to its slot meanwhile (away from the ball: the slots
        keep clear of it) it must then turn round, about 0.4 s at the walk's
        1.5 m/s^2, during which nobody goes for the ball. Holding still,
        facing the ball, it starts from rest instead. The hold ends when the
        team elects it or another player in its own vote, or after
        ``understudy_hold_s`` (its view may simply be wrong).
        """
        hold_s = self.params.understudy_hold_s
        me = self.agent.unum
        if not (self.profile == Profile.VOTING and hold_s > 0.0 and vote is not None and vote.hero == me
                and hero is not None and hero != me):
            self._understudy_since = None
            return False
        if self._understudy_since is None:
            self._understudy_since = cycle
        if (cycle - self._understudy_since) * self.params.cycle_s > hold_s:
            return False
        self.understudy_cycles += 1
        return True

    # -- one cycle ----------------------------------------------------------------------------------
    def step(
        self,
        percept: Percept,
        pose: Pose | None,
        world: WorldModel | None,
        reports: Iterable[TeamReport] = (),
        prediction: BallPrediction | None = None,
        beamed: bool = False,
    ) -> Decision:
        """The decision for ``percept``'s cycle from the own estimates and the heard ``reports``.

        ``reports``: the teammates' reports (e.g. ``TeamChannelAgent.latest().values()``);
        ignored in ``no-comm``. ``prediction``: the tracker's; computed from
        the world model's ball when None.
        """
        p = self.params
        cycle = percept.cycle
        me_unum = self.agent.unum
        comm = self.profile != Profile.NO_COMM
        fresh = self._fresh_reports(reports, cycle) if comm else {}
        ball_est = world.ball if world is not None else None
        ball_ok = ball_est is not None and ball_est.age_s <= p.behaviour.ball_memory_s
        ball_view = BallView.from_estimate(ball_est) if ball_ok else None
        fallen = is_fallen(percept, p.behaviour, pose)
        me = PlayerView.from_pose(pose, fallen, bool(ball_ok and ball_est.seen)) if pose is not None else None
        if me is not None:
            # Scored as the teammates score it: the message carries no heading, so they assume it faces
            # the ball. Scoring itself with its own heading would make each agent rate itself differently
            # from how it rates (and is rated by) the others, and the votes split.
            me = dataclasses.replace(me, theta=None)
        mates = self._mates(world, fresh, cycle)

        # The Hero.
        vote: Vote | None = None
        if self.profile == Profile.NEAREST:
            hero = nearest_hero(me, mates, ball_view.xy) if me is not None and ball_view is not None else None
            self.election.last_hero = hero
        else:
            vote = self.election.vote(me, mates, ball_view) if me is not None else None
            if self.profile == Profile.VOTING:
                ballot = votes_from_reports(fresh.values(), cycle, p.cycle_s, p.vote.moved_ball_sd_m)
                if vote is not None and me_unum not in fresh:
                    # Nothing said yet (the first turn): our unsent vote, quantized as it will be heard.
                    ballot.append(Vote(me_unum, vote.hero, quantize_weight(vote.weight), 0.0))
                hero = self.election.elect(ballot)
            else:
                hero = self.election.elect([vote] if vote is not None else [])

        # The formation and the roles, on the shared data.
        agreed = self._agreed_ball(fresh, ball_est, cycle)
        if agreed is not None:
            self._last_agreed_ball = agreed
        kind = self.formations.update(agreed)
        # Shared positions: each player's own, from its latest message. A player not heard yet (the
        # first turn, or no-comm) is placed where this agent's tracker sees it: only those differ
        # between agents, and leaving them out would make everyone claim the first slots.
        positions = {u: r.position for u, r in fresh.items() if r.position is not None}
        if me_unum not in positions and pose is not None:
            positions[me_unum] = (pose.x, pose.y)
        for m in mates:
            positions.setdefault(m.unum, (m.x, m.y))
        vectors = {u: v for u, v in ((u, _team_roles(r.roles, self.players)) for u, r in fresh.items())
                   if v is not None}
        plan = self._formation_and_plan(kind, self._last_agreed_ball or (0.0, 0.0), positions, hero, vectors)
        role = plan.assignment.roles[me_unum - 1]
        target = plan.assignment.target_of(me_unum)

        # Only the goalie uses the prediction (its goal-line crossing): the others skip its cost.
        if prediction is None and role == Role.GOALIE and ball_est is not None and len(ball_est.cov) == 16:
            try:
                prediction = predict_ball(
                    np.array([ball_est.x, ball_est.y, ball_est.vx, ball_est.vy]),
                    np.array(ball_est.cov).reshape(4, 4), BallModel(), self.field,
                )
            except TrackerInputError:
                prediction = None
        action = decide_action(self.agent, self.field, percept, pose, world, role, target, prediction, p, beamed,
                               self.players, hold=self._understudy(cycle, vote, hero))
        return Decision(self.profile, hero, vote, kind, plan.proposal.roles, role, target, action, plan)
