"""The walking skeleton's behaviour: beam, search, chase the ball when nearest, kick at goal.

A pure function of the agent's own estimates (its pose, its world model, its
percept): no ground truth, no team messages. The tactics issue replaces it
with formations, the Hero vote and role assignment; until then it is an
honest baseline that plays.

Frames: the agent's team frame (own goal at negative x), metres, radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

from shared.field import GOALIE_UNUM, FieldModel, wrap_angle
from shared.geometry import torso_tilt_from_acc
from shared.schemas import Action, AgentId, Percept, Pose, WorldModel

#: Play modes in which players may be beamed to their kick-off positions.
BEAM_MODES = ("BeforeKickOff", "Goal_Left", "Goal_Right")


@dataclass
class BehaviourParams:
    """Gains and limits of the skeleton behaviour (m, m/s, rad, rad/s, s)."""

    max_speed: float = 0.7
    turn_gain: float = 2.0
    max_turn: float = 2.0
    #: stand this far behind the ball (towards our goal) before kicking
    approach_behind: float = 0.22
    kick_reach: float = 0.30
    kick_align: float = 0.35
    kick_speed: float = 5.0
    #: the ball estimate is trusted for this long after it was last seen
    ball_memory_s: float = 4.0
    #: head scan: amplitude (rad) and period (s)
    scan_amplitude: float = 1.5
    scan_period_s: float = 4.0
    #: fallen when the torso tilts more than this (rad)
    fallen_tilt: float = 1.0
    #: beam again when the pose estimate is farther than this from the kick-off spot (m)
    beam_tolerance: float = 0.3
    #: cycles to wait after a beam before judging whether it worked
    beam_settle_cycles: int = 25


def kickoff_position(field: FieldModel, unum: int, players: int) -> tuple[float, float, float]:
    """A kick-off formation spot (x, y, theta) in the own half for player ``unum``.

    Player 1 keeps goal; the others stand in three lines (defence,
    midfield, attack) scaled to the field.
    """
    hl, hw = field.half_length, field.half_width
    if unum == GOALIE_UNUM:
        return (-hl + 0.5, 0.0, 0.0)
    others = players - 1
    i = unum - 2
    lines = [(-0.70, 4), (-0.42, 3), (-0.15, 3)] if others >= 10 else [(-0.6, 2), (-0.35, 2), (-0.12, 2)]
    counts = [n for _, n in lines]
    scale = others / sum(counts)
    counts = [max(1, round(n * scale)) for n in counts]
    while sum(counts) > others:
        counts[counts.index(max(counts))] -= 1
    while sum(counts) < others:
        counts[counts.index(min(counts))] += 1
    for (fx, _), n in zip(lines, counts):
        if i < n:
            y = (i - (n - 1) / 2) * (2 * hw * 0.8 / max(n, 1))
            return (fx * hl, y, 0.0)
        i -= n
    return (-hl / 2, 0.0, 0.0)


def is_fallen(percept: Percept, params: BehaviourParams, pose: Optional[Pose] = None) -> bool:
    """Whether the torso tilts beyond ``params.fallen_tilt``: by the localizer's filtered tilt
    (``pose.tilt``) when the pose carries one, else by this percept's accelerometer alone, which a
    walking robot's step can point anywhere for one sample."""
    tilt = pose.tilt if pose is not None else None
    roll, pitch = tilt if tilt is not None else torso_tilt_from_acc(percept.acc_mps2)
    return abs(roll) > params.fallen_tilt or abs(pitch) > params.fallen_tilt


def walk_to(
    pose: Pose,
    tx: float,
    ty: float,
    face: float,
    p: BehaviourParams,
    face_travel_beyond_m: float = 1.0,
) -> tuple[float, float, float]:
    """An omnidirectional walk command (body frame) towards (tx, ty), turning to ``face``.

    Farther than ``face_travel_beyond_m`` from the target the body turns to
    the direction of travel (the walk is fastest forwards); nearer, to
    ``face``. ``math.inf`` always faces ``face`` (a goalie stepping sideways).
    """
    dx, dy = tx - pose.x, ty - pose.y
    dist = math.hypot(dx, dy)
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    bx, by = c * dx + s * dy, -s * dx + c * dy
    speed = min(p.max_speed, 1.5 * dist)
    vx = speed * bx / dist if dist > 1e-6 else 0.0
    vy = speed * by / dist if dist > 1e-6 else 0.0
    # Far away: face the direction of travel; near: face the requested heading.
    heading = math.atan2(dy, dx) if dist > face_travel_beyond_m else face
    omega = max(-p.max_turn, min(p.max_turn, p.turn_gain * wrap_angle(heading - pose.theta)))
    return vx, vy, omega


#: The name the skeleton's own code uses.
_walk_to = walk_to


def decide(
    agent: AgentId,
    field: FieldModel,
    percept: Percept,
    pose: Pose | None,
    world: WorldModel | None,
    params: BehaviourParams | None = None,
    beamed: bool = False,
    players: int | None = None,
) -> Action:
    """The action for this cycle from the agent's own percept, pose and world model.

    ``players``: the team size the kick-off formation is laid out for
    (default the field's). ``beamed``: a beam was sent recently and may
    still be taking effect. Before
    kick-off the agent beams whenever its pose estimate says it is not at its
    kick-off spot (a beam can be lost, e.g. answered after its cycle).
    """
    p = params or BehaviourParams()
    players = field.players_per_team if players is None else players
    t = percept.server_time_s
    # A slow sinusoidal head scan keeps landmarks and the ball coming into view.
    pan = p.scan_amplitude * math.sin(2 * math.pi * t / p.scan_period_s)
    head = (pan, -0.3)
    if percept.play_mode in BEAM_MODES:
        spot = kickoff_position(field, agent.unum, players)
        away = pose is None or math.hypot(pose.x - spot[0], pose.y - spot[1]) > p.beam_tolerance
        if away and not beamed:
            return Action(agent, percept.cycle, beam=spot, walk=(0.0, 0.0, 0.0), head=head)
        return Action(agent, percept.cycle, walk=(0.0, 0.0, 0.0), head=head)
    if is_fallen(percept, p, pose):
        return Action(agent, percept.cycle, get_up=True, walk=(0.0, 0.0, 0.0), head=(0.0, 0.0))
    if pose is None:
        return Action(agent, percept.cycle, walk=(0.0, 0.0, 0.6), head=head)
    ball = world.ball if world is not None else None
    if ball is None or ball.age_s > p.ball_memory_s:
        # Search: turn on the spot while the head scans.
        return Action(agent, percept.cycle, walk=(0.0, 0.0, 0.8), head=head)
    # Our own kick-off or PlayOn: the nearest (by our own estimate) goes to the ball.
    bx, by = ball.x, ball.y
    my_dist = math.hypot(bx - pose.x, by - pose.y)
    mates = [pl for pl in (world.players if world else []) if pl.teammate and not pl.lost and pl.unum != agent.unum]
    nearest = all(math.hypot(bx - m.x, by - m.y) >= my_dist for m in mates)
    opp_set_piece = _opponent_set_piece(percept.play_mode, agent.side)
    goal_x = field.half_length
    aim = math.atan2(0.0 - by, goal_x - bx)
    if nearest and not opp_set_piece:
        # Stand behind the ball on the line from the goal through it, then kick.
        sx = bx - p.approach_behind * math.cos(aim)
        sy = by - p.approach_behind * math.sin(aim)
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        rel_x = c * (bx - pose.x) + s * (by - pose.y)
        rel_y = -s * (bx - pose.x) + c * (by - pose.y)
        aligned = abs(wrap_angle(aim - pose.theta)) < p.kick_align
        if 0.05 < rel_x < p.kick_reach and abs(rel_y) < 0.12 and aligned:
            return Action(
                agent,
                percept.cycle,
                kick=(p.kick_speed, wrap_angle(aim - pose.theta)),
                walk=(0.0, 0.0, 0.0),
                head=(math.atan2(rel_y, rel_x), -0.6),
            )
        walk = _walk_to(pose, sx, sy, aim, p)
        look = wrap_angle(math.atan2(by - pose.y, bx - pose.x) - pose.theta)
        return Action(agent, percept.cycle, walk=walk, head=(max(-1.5, min(1.5, look)), -0.4))
    # Otherwise hold a spot of the kick-off formation shifted with the ball, facing it.
    hx, hy, _ = kickoff_position(field, agent.unum, players)
    tx = hx + (0.0 if agent.unum == GOALIE_UNUM else 0.5 * bx)
    ty = hy + (0.3 * by if agent.unum != GOALIE_UNUM else max(-field.goal_half_width, min(field.goal_half_width, by)))
    tx, ty = field.clamp(tx, ty, margin=0.3)
    face = math.atan2(by - ty, bx - tx)
    walk = _walk_to(pose, tx, ty, face, p)
    if math.hypot(tx - pose.x, ty - pose.y) < 0.15:
        walk = (0.0, 0.0, walk[2])
    return Action(agent, percept.cycle, walk=walk, head=head)


def _opponent_set_piece(play_mode: str, side: str) -> bool:
    """True in a set piece of the other team (KickOff_Right for the left team, ...)."""
    mode = play_mode.lower()
    if mode == "playon" or "_" not in mode:
        return False
    owner = mode.rsplit("_", 1)[1]
    return owner in ("left", "right") and owner != side
