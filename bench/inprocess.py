"""The in-process benches' common parts: an agent's perfect view of the embedded world, its action applied.

The in-process benches (``bench shootout``, ``bench scenarios``) drive the
embedded server's kinematic world (:class:`services.simulator.world.World`)
with the coordinator's own decisions every 0.02 s cycle, without processes
or Zenoh, so a seed replays a trial exactly. Perception is perfect: each
agent gets its true pose, the true ball and every other robot where it is,
in its own team frame (the right team's frame is the global one mirrored).
What the localizer and tracker make of noisy vision is their benches'
business.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from deploy.cli import tactic_overrides
from services.coordinator.tactics import TacticsParams
from services.simulator.world import AgentState, World
from shared.config import load
from shared.field import mirror_point
from shared.schemas import (
    Action, AgentId, BallEstimate, GroundTruth, Percept, PlayerEstimate, Pose, WorldModel,
)

#: the server's cycle (s)
CYCLE_S = 0.02
#: the tracker's covariance of a ball seen well (x, y, vx, vy), as the world model carries it
BALL_COV = tuple(np.diag([0.01**2, 0.01**2, 0.05**2, 0.05**2]).ravel())
#: team names by side (the right is the opponent)
TEAM_NAMES = {"left": "Left", "right": "Right"}


def in_frame(side: str, x: float, y: float) -> tuple[float, float]:
    """A global point or vector (x, y) in ``side``'s team frame (the right's is the global one mirrored)."""
    return (x, y) if side == "left" else mirror_point(x, y)


def agent_id(side: str, unum: int) -> AgentId:
    """The id of ``side``'s player ``unum`` (its team named by :data:`TEAM_NAMES`)."""
    return AgentId(TEAM_NAMES[side], unum, side)


def perfect_view(world: World, a: AgentState, cycle: int, play_mode: str = "PlayOn"
                 ) -> tuple[Percept, Pose, WorldModel]:
    """What agent ``a`` would know in ``cycle`` with perfect perception: its percept, pose and world model.

    Team frame, metres, m/s, radians. The pose's confidence is 1; the ball is
    seen, age 0, with :data:`BALL_COV`; every other robot is a fresh
    :class:`~shared.schemas.PlayerEstimate` at its true position and velocity.
    """
    me = agent_id(a.side, a.unum)
    t = cycle * CYCLE_S
    percept = Percept(me, cycle, t, t, play_mode, acc_mps2=a.acc_body())
    x, y, theta = a.team_pose()
    pose = Pose(me, cycle, x, y, theta, confidence=1.0)
    (bx, by) = in_frame(a.side, world.ball.x, world.ball.y)
    (bvx, bvy) = in_frame(a.side, world.ball.vx, world.ball.vy)
    others = []
    for o in world.agents.values():
        if o is a:
            continue
        (ox, oy), (vx, vy) = in_frame(a.side, o.x, o.y), in_frame(a.side, o.vx, o.vy)
        others.append(PlayerEstimate(TEAM_NAMES[o.side], o.unum, o.side == a.side, ox, oy, vx, vy))
    model = WorldModel(me, cycle, ball=BallEstimate(bx, by, bvx, bvy, cov=BALL_COV, age_s=0.0, seen=True),
                       players=others)
    return percept, pose, model


def apply_action(world: World, a: AgentState, action: Action) -> None:
    """Hand ``action``'s get-up, kick or walk to the world (a kick takes the place of the walk)."""
    if action.get_up:
        world.command_get_up(a.side, a.unum)
    if action.kick is not None:
        world.command_kick(a.side, a.unum, *action.kick)
    elif action.walk is not None:
        world.command_walk(a.side, a.unum, *action.walk)


def ground_truth(world: World, cycle: int, play_mode: str = "PlayOn") -> GroundTruth:
    """The world as the embedded server publishes it for ``cycle`` (:meth:`World.ground_truth`)."""
    t = cycle * CYCLE_S
    return world.ground_truth(cycle, t, t, play_mode, TEAM_NAMES)


def tactics_params(overrides: Sequence[str], what: str) -> TacticsParams:
    """:class:`TacticsParams` from ``KEY=VALUE`` overrides (``--tactic``); a bad key or value is a
    :class:`~shared.config.ConfigError` naming it and ``what`` (the option)."""
    values = tactic_overrides(list(overrides), what)
    return load(TacticsParams, values.get("tactics", {}), prefix="tactics.")
