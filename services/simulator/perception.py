"""One agent's perception text for one cycle, as the embedded server sends it on the agent port.

Pure: the text depends only on the world, the vision sensor (whose noise
draws advance its generator) and the game state passed in, so the server and
the in-process benchmarks (``bench/tracking.py``) build byte-identical
perceptions from the same state.

The perceptors, in the order the server writes them (rcssserver3d's, plus
the embedded server's walk odometry; numbers with 2 decimals unless noted):

* ``(time (now t))``: ``t = cycle * cycle_s`` (s);
* ``(GS (unum n) (team side) (sl ..) (sr ..) (t ..) (pm ..))``: the game
  state; ``unum`` and ``team`` only in the agent's first perception, as the
  real server sends them;
* ``(GYR (n torso) (rt x y z))``: the torso's angular rate (deg/s) and
* ``(ACC (n torso) (a x y z))``: gravity (m/s^2), both in SimSpark's torso
  axes (x right, y forward, z up: the Nao faces +y in its body frame);
* ``(HJ (n hj1) (ax pan))``, ``(HJ (n hj2) (ax tilt))``: the neck joints
  (degrees; hj2 with the robot's tilt sign);
* ``(See ...)``: only on the cycles the sensor is due (every third);
* ``(ODO (p x y theta))``: the walk engine's integrated pose (m, 4 decimals;
  degrees, 3 decimals), only with ``WorldParams.send_odometry`` (off: the real
  servers send none).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from shared.robots import NAO

from services.simulator.vision import VisionSensor
from services.simulator.world import UnknownAgentError, World

__all__ = ["GameStateInfo", "perception_text", "two_decimals"]


def two_decimals(x: float) -> str:
    """A number as the server prints most values: fixed point, 2 decimals."""
    return f"{x:.2f}"


_f = two_decimals


@dataclass(frozen=True)
class GameStateInfo:
    """What the ``GS`` perceptor reports: play mode (the server's name), game clock (s), score."""

    play_mode: str
    game_time_s: float
    score_left: int = 0
    score_right: int = 0


def perception_text(
    world: World,
    vision: VisionSensor,
    side: str,
    unum: int,
    cycle: int,
    game: GameStateInfo,
    team_names: dict[str, str],
    *,
    announce_identity: bool,
    cycle_s: float = 0.02,
) -> str:
    """The perception of agent ``(side, unum)`` at ``cycle`` (see the module docstring).

    ``team_names`` maps sides to team names (the ``P (team ...)`` of robots
    in view). ``announce_identity``: put ``unum`` and ``team`` into ``GS``
    (the agent's first perception). Raises
    :class:`~services.simulator.world.UnknownAgentError` for an agent that is
    not in the world.
    """
    agent = world.agents.get((side, unum))
    if agent is None:
        raise UnknownAgentError(side, unum)
    gs_common = (
        f"(sl {game.score_left}) (sr {game.score_right}) (t {_f(game.game_time_s)}) (pm {game.play_mode})"
    )
    parts = [f"(time (now {_f(cycle * cycle_s)}))"]
    if announce_identity:
        parts.append(f"(GS (unum {unum}) (team {side}) {gs_common})")
    else:
        parts.append(f"(GS {gs_common})")
    # the world's torso axes are (forward, left, up); SimSpark's are (right, forward, up)
    fa, la, az = agent.acc_body()
    fg, lg, gz = agent.gyro_body_dps()
    ax, ay, gx, gy = -la, fa, -lg, fg
    parts.append(f"(GYR (n torso) (rt {_f(gx)} {_f(gy)} {_f(gz)}))")
    parts.append(f"(ACC (n torso) (a {_f(ax)} {_f(ay)} {_f(az)}))")
    parts.append(f"(HJ (n hj1) (ax {_f(math.degrees(agent.head_pan))}))")
    parts.append(f"(HJ (n hj2) (ax {_f(math.degrees(agent.head_tilt) / NAO.tilt_joint_sign)}))")
    if vision.is_due(cycle):
        parts.append(vision.observe(world, side, unum, team_names))
    if world.params.send_odometry:
        ox, oy, oth = agent.odometry
        parts.append(f"(ODO (p {ox:.4f} {oy:.4f} {math.degrees(oth):.3f}))")
    return "".join(parts)
