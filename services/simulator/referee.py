"""The embedded server's referee: play modes, game clock, score and ball placement.

Pure core. The server calls :meth:`Referee.step` once per cycle, right after
:meth:`World.step`, with that step's events. The rules follow rcssserver3d's
``SoccerRuleAspect`` (0.7.x), simplified where noted; play-mode names are the
server's, exactly.

Global frame (the left team's), metres, seconds.

Clock
  The game clock runs in every mode except ``BeforeKickOff``, ``Goal_Left``,
  ``Goal_Right`` (the server pauses it there) and ``GameOver``. At
  ``half_time_s`` the first half ends: ``BeforeKickOff`` again, ball at the
  centre, and the team that did not kick off the first half kicks off the
  second (teams keep their sides). At ``2 * half_time_s``: ``GameOver``.

Kick-off (``KickOff_X``)
  Ball at the centre. Every step, players standing in the opponents' half are
  moved back into their own (mirrored over the halfway line) and the
  defending team's players are moved out of the centre circle. The first
  touch gives ``PlayOn``; after ``drop_ball_time_s`` without one, the ball is
  dropped.

Goal (``Goal_X``)
  In ``PlayOn``, a ball entirely beyond a goal line (``|x| > half_length +
  r``), between the posts (``|y| < goal_width / 2``) and under the bar scores
  for the attacking team. ``goal_pause_s`` later the ball goes to the centre,
  every agent that did not beam during the pause goes back to the pose it
  last beamed to (its kick-off position; without one it is only moved into
  its own half) and the team that conceded kicks off.

Ball out
  Entirely over a touch line (``|y| > half_width + r``): ``KickIn`` for the
  team that did not touch it last, the ball on the touch line
  (``|y| = half_width - r``) where it left. Entirely over a goal line outside
  the goal: last touched by the defenders -> ``corner_kick`` for the
  attackers, ball at ``(+-(half_length - r), +-((width + goal_width)/4 - r))``
  on the side it went out (the real server's value since RoboCup 2012);
  otherwise ``goal_kick`` for the defenders, ball at ``goal_kick_distance_m``
  in front of the goal's centre. If nobody touched the ball yet, the touch-
  line case goes to the team defending that half and the goal-line case is a
  goal kick.

Set pieces (``KickIn``, corner, goal kick)
  The ball is held at its spot until taken. Touches during the first
  ``set_piece_pause_s`` do not count. The kicking team's opponents are kept
  ``free_kick_distance_m`` from the ball (out of the penalty area for a goal
  kick). The first touch after the pause gives ``PlayOn`` -- for a goal kick
  only once the ball has also left the penalty area. After
  ``drop_ball_time_s`` untaken, the ball is dropped.

Drop ball
  Ball where it is (moved out of a penalty area to the area's front corner,
  and inside the touch lines), both teams' players kept
  ``free_kick_distance_m`` away, ``PlayOn``.

Beaming is allowed in ``BeforeKickOff`` and ``Goal_X`` only
(:meth:`Referee.beam_allowed`); the server enforces it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Optional

from services.simulator.world import SIDES, AgentState, World, WorldEvent
from shared.field import FieldModel

__all__ = ["PLAY_MODES", "RefereeParams", "Referee"]

BEFORE_KICK_OFF = "BeforeKickOff"
PLAY_ON = "PlayOn"
GAME_OVER = "GameOver"
PLAY_MODES = (
    BEFORE_KICK_OFF,
    "KickOff_Left",
    "KickOff_Right",
    PLAY_ON,
    "KickIn_Left",
    "KickIn_Right",
    "corner_kick_left",
    "corner_kick_right",
    "goal_kick_left",
    "goal_kick_right",
    "Goal_Left",
    "Goal_Right",
    GAME_OVER,
)
_KICK_OFF = {"left": "KickOff_Left", "right": "KickOff_Right"}
_KICK_IN = {"left": "KickIn_Left", "right": "KickIn_Right"}
_CORNER = {"left": "corner_kick_left", "right": "corner_kick_right"}
_GOAL_KICK = {"left": "goal_kick_left", "right": "goal_kick_right"}
_GOAL = {"left": "Goal_Left", "right": "Goal_Right"}
_GOAL_MODES = frozenset(_GOAL.values())
_SET_PIECES = {mode: side for table in (_KICK_IN, _CORNER, _GOAL_KICK) for side, mode in table.items()}
_MODE_SIDE = {mode: side for table in (_KICK_OFF, _KICK_IN, _CORNER, _GOAL_KICK, _GOAL) for side, mode in table.items()}
_CLOCK_STOPPED = {BEFORE_KICK_OFF, "Goal_Left", "Goal_Right", GAME_OVER}
_EPS_S = 1e-9


def _other(side: str) -> str:
    return "right" if side == "left" else "left"


@dataclass(frozen=True)
class RefereeParams:
    """The rules' numbers (seconds, metres); defaults as rcssserver3d's Nao soccer."""

    #: length of one half (s, game clock)
    half_time_s: float = 300.0
    #: pause after a goal before the kick-off (s)
    goal_pause_s: float = 3.0
    #: touches in the first seconds of a set piece do not count (s)
    set_piece_pause_s: float = 1.0
    #: a kick-off or set piece not taken after this long becomes a drop ball (s)
    drop_ball_time_s: float = 15.0
    #: goal kick spot in front of the goal line (m)
    goal_kick_distance_m: float = 1.0
    #: how far the opponents are kept from a set piece's ball (m)
    free_kick_distance_m: float = 2.0
    #: the team kicking off the first half
    first_kick_off: str = "left"
    #: kick off automatically after this long in BeforeKickOff (s); None: wait for kick_off()
    auto_kick_off_s: Optional[float] = None
    #: play one half only
    single_half: bool = False

    def __post_init__(self) -> None:
        for name in ("half_time_s",):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"RefereeParams.{name} must be positive")
        for name in ("goal_pause_s", "set_piece_pause_s", "drop_ball_time_s", "goal_kick_distance_m",
                     "free_kick_distance_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"RefereeParams.{name} must be >= 0, got {value!r}")
        if self.first_kick_off not in SIDES:
            raise ValueError(f"first_kick_off must be 'left' or 'right', not {self.first_kick_off!r}")
        if self.auto_kick_off_s is not None and not self.auto_kick_off_s >= 0.0:
            raise ValueError("auto_kick_off_s must be None or >= 0")


class Referee:
    """Play mode, clock and score for one :class:`World` (see the module docstring)."""

    def __init__(self, field: FieldModel, world: World, params: Optional[RefereeParams] = None) -> None:
        if field.frame != "left":
            raise ValueError("the referee needs the field in the global (left team's) frame")
        self.field = field
        self.world = world
        self.params = params or RefereeParams()
        self.play_mode: str = BEFORE_KICK_OFF
        self.game_time_s: float = 0.0
        self.score: dict[str, int] = {"left": 0, "right": 0}
        #: 1 or 2
        self.half: int = 1
        #: time since the last play-mode change (s, sim time)
        self.mode_time_s: float = 0.0
        #: the side due to kick off next
        self.next_kick_off: str = self.params.first_kick_off
        #: where a set piece's ball is held (global x, y)
        self.free_kick_position: tuple[float, float] = (0.0, 0.0)
        self._set_piece_taken = False
        self._last_valid_ball = (0.0, 0.0)
        self._beams_at_goal: dict[tuple[str, int], int] = {}

    # --- trainer / server commands ---------------------------------------------------
    def kick_off(self, side: Optional[str] = None) -> None:
        """Start a kick-off for ``side`` (None: the side due), ball at the centre."""
        side = self.next_kick_off if side is None else side
        if side not in SIDES:
            raise ValueError(f"kick-off side must be 'left', 'right' or None, not {side!r}")
        self.world.set_ball(0.0, 0.0)
        self.next_kick_off = _other(side)
        self._change_mode(_KICK_OFF[side])

    def set_play_mode(self, mode: str) -> None:
        """Trainer: switch to ``mode`` (a SimSpark play-mode name); a set piece is taken where the ball is."""
        if mode not in PLAY_MODES:
            raise ValueError(f"unknown play mode {mode!r}; known: {', '.join(PLAY_MODES)}")
        if mode in _SET_PIECES:
            b = self.world.ball
            self.free_kick_position = (b.x, b.y)
        if mode in _GOAL_MODES:
            self._remember_beams()
        self._change_mode(mode)

    def drop_ball(self) -> None:
        """Drop the ball where it is (out of the penalty areas, inside the field): PlayOn."""
        f = self.field
        r = f.ball_radius
        x, y = self.world.ball.x, self.world.ball.y
        front = f.half_length - f.penalty_depth
        half_area = f.penalty_width / 2.0
        if abs(x) >= front and abs(y) <= half_area:
            x = math.copysign(front, x)
            y = half_area if y >= 0.0 else -half_area
        y = min(max(y, -(f.half_width - r)), f.half_width - r)
        x = min(max(x, -(f.half_length - r)), f.half_length - r)
        self.world.set_ball(x, y)
        for side in SIDES:
            self._keep_away(side, (x, y), self.params.free_kick_distance_m)
        self._change_mode(PLAY_ON)

    def beam_allowed(self) -> bool:
        """True in the modes where the server accepts ``beam`` (BeforeKickOff, Goal_Left, Goal_Right)."""
        return self.play_mode in (BEFORE_KICK_OFF, "Goal_Left", "Goal_Right")

    @property
    def clock_running(self) -> bool:
        return self.play_mode not in _CLOCK_STOPPED

    # --- the step ----------------------------------------------------------------
    def step(self, dt: float, events: Iterable[WorldEvent]) -> None:
        """Advance the clock by ``dt`` seconds and apply the rules to the world after its step."""
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        touches = [e for e in events if e.kind == "touch"]
        if self.clock_running:
            self.game_time_s += dt
        self.mode_time_s += dt
        if self._check_time():
            return
        mode = self.play_mode
        if mode == BEFORE_KICK_OFF:
            self._before_kick_off()
        elif mode == PLAY_ON:
            self._play_on()
        elif mode in ("KickOff_Left", "KickOff_Right"):
            self._kick_off_mode(_MODE_SIDE[mode], touches)
        elif mode in _SET_PIECES:
            self._set_piece(mode, _SET_PIECES[mode], touches)
        elif mode in _GOAL_MODES:
            self._goal_pause(_MODE_SIDE[mode])

    def _change_mode(self, mode: str) -> None:
        self.play_mode = mode
        self.mode_time_s = 0.0
        self._set_piece_taken = False

    def _check_time(self) -> bool:
        """End a half or the game when the clock says so; True if the mode changed."""
        p = self.params
        if not self.clock_running:
            return False
        if self.half == 1 and self.game_time_s >= p.half_time_s - _EPS_S:
            if p.single_half:
                self._change_mode(GAME_OVER)
            else:
                self.half = 2
                self.next_kick_off = _other(p.first_kick_off)
                self.world.set_ball(0.0, 0.0)
                self._change_mode(BEFORE_KICK_OFF)
            return True
        if self.half == 2 and self.game_time_s >= 2.0 * p.half_time_s - _EPS_S:
            self._change_mode(GAME_OVER)
            return True
        return False

    # --- modes ----------------------------------------------------------------------
    def _before_kick_off(self) -> None:
        if not self.world.agents:
            return
        self.world.set_ball(0.0, 0.0)
        for agent in self.world.agents.values():
            self._into_own_half(agent)
        auto = self.params.auto_kick_off_s
        if auto is not None and self.mode_time_s >= auto - _EPS_S:
            self.kick_off()

    def _kick_off_mode(self, side: str, touches: list) -> None:
        if touches:
            self._change_mode(PLAY_ON)
            return
        if self.mode_time_s > self.params.drop_ball_time_s:
            self.drop_ball()
            return
        for agent in self.world.agents.values():
            self._into_own_half(agent)
        self._keep_away(_other(side), (0.0, 0.0), self.field.centre_circle_radius)

    def _play_on(self) -> None:
        f = self.field
        b = self.world.ball
        r = f.ball_radius
        beyond_goal_line = abs(b.x) > f.half_length + r
        if beyond_goal_line and abs(b.y) < f.goal_half_width and b.z < f.goal_height:
            scorer = "left" if b.x > 0.0 else "right"
            self.score[scorer] += 1
            self.next_kick_off = _other(scorer)
            self._remember_beams()
            self._change_mode(_GOAL[scorer])
            return
        last = self.world.last_touch[0] if self.world.last_touch else None
        if beyond_goal_line:
            # the team defending the goal line the ball crossed
            defender = "right" if b.x > 0.0 else "left"
            attacker = _other(defender)
            if last == defender:
                y = (f.width + f.goal_width) / 4.0 - r
                self.free_kick_position = (math.copysign(f.half_length - r, b.x), math.copysign(y, b.y))
                self._award(_CORNER[attacker])
            else:
                x = math.copysign(f.half_length - self.params.goal_kick_distance_m, b.x)
                self.free_kick_position = (x, 0.0)
                self._award(_GOAL_KICK[defender])
            return
        if abs(b.y) > f.half_width + r:
            if last is None:
                kicker = "left" if self._last_valid_ball[0] < 0.0 else "right"
            else:
                kicker = _other(last)
            x = min(max(self._last_valid_ball[0], -f.half_length), f.half_length)
            self.free_kick_position = (x, math.copysign(f.half_width - r, b.y))
            self._award(_KICK_IN[kicker])
            return
        self._last_valid_ball = (b.x, b.y)

    def _award(self, mode: str) -> None:
        self._change_mode(mode)
        self.world.set_ball(*self.free_kick_position)

    def _set_piece(self, mode: str, side: str, touches: list) -> None:
        p = self.params
        is_goal_kick = mode in _GOAL_KICK.values()
        if self.mode_time_s > p.drop_ball_time_s:
            if not self._set_piece_taken:
                self.world.set_ball(*self.free_kick_position)
            self.drop_ball()
            return
        if not self._set_piece_taken:
            if touches and self.mode_time_s >= p.set_piece_pause_s - _EPS_S:
                self._set_piece_taken = True
                if not is_goal_kick:
                    self._change_mode(PLAY_ON)
                    return
            else:
                # not taken yet: hold the ball on its spot
                self.world.set_ball(*self.free_kick_position)
        if is_goal_kick:
            self._keep_out_of_penalty_area(_other(side), side)
            if self._set_piece_taken and not self._in_penalty_area(side, self.world.ball.x, self.world.ball.y):
                self._change_mode(PLAY_ON)
        else:
            self._keep_away(_other(side), self.free_kick_position, p.free_kick_distance_m)

    def _goal_pause(self, scorer: str) -> None:
        if self.mode_time_s < self.params.goal_pause_s - _EPS_S:
            return
        self.world.set_ball(0.0, 0.0)
        for agent in self.world.agents.values():
            beamed_in_pause = agent.beam_count != self._beams_at_goal.get(agent.key, agent.beam_count)
            if beamed_in_pause:
                continue
            if agent.beam_pose is not None:
                x, y, theta = agent.beam_pose
                if agent.side == "right":
                    x, y, theta = -x, -y, theta + math.pi
                self.world.move_agent(agent.side, agent.unum, x, y, theta)
            else:
                self._into_own_half(agent)
        self.kick_off(_other(scorer))

    def _remember_beams(self) -> None:
        self._beams_at_goal = {key: a.beam_count for key, a in self.world.agents.items()}

    # --- keeping players in place ----------------------------------------------------------
    def _into_own_half(self, agent: AgentState) -> None:
        """An agent standing in the opponents' half goes to the mirror point in its own half."""
        tx, ty, tth = agent.team_pose()
        if tx > 0.0:
            gx = -tx if agent.side == "left" else tx
            self.world.move_agent(agent.side, agent.unum, gx, agent.y, agent.theta)

    def _keep_away(self, side: str, centre: tuple[float, float], radius: float) -> None:
        """Players of ``side`` nearer than ``radius`` to ``centre`` go radially out to it."""
        if radius <= 0.0:
            return
        cx, cy = centre
        for agent in self.world.agents.values():
            if agent.side != side:
                continue
            dx, dy = agent.x - cx, agent.y - cy
            d = math.hypot(dx, dy)
            if d >= radius:
                continue
            if d < 1e-9:
                # on the spot: back towards the player's own goal
                dx, dy, d = (-1.0 if side == "left" else 1.0), 0.0, 1.0
            self.world.move_agent(side, agent.unum, cx + dx * radius / d, cy + dy * radius / d, agent.theta)

    def _in_penalty_area(self, side: str, x: float, y: float) -> bool:
        """Inside the penalty area ``side`` defends (global frame)."""
        f = self.field
        if side == "right":
            x, y = -x, -y
        return f.in_own_penalty_area(x, y) and x >= -f.half_length

    def _keep_out_of_penalty_area(self, side: str, area_side: str) -> None:
        """Players of ``side`` inside ``area_side``'s penalty area go out in front of it."""
        f = self.field
        front = f.half_length - f.penalty_depth - 0.3
        for agent in self.world.agents.values():
            if agent.side == side and self._in_penalty_area(area_side, agent.x, agent.y):
                x = -front if area_side == "left" else front
                self.world.move_agent(side, agent.unum, x, agent.y, agent.theta)
