"""Offline replay: the localizer and the tracker over recorded perceptions (``apollo3d replay tracking``).

Input: the localizer replay's format (:mod:`services.localizer.replay`, the
recordings of ``tests/fixtures/simspark/``): JSON Lines, one perception of
one agent per line, read by :func:`~services.localizer.replay.read_records`,
so the same keys are read and nothing else: ``agent`` (``{"team", "unum",
"side"}``), ``raw`` (the perception as the server sent it) and, as there, the
optional ``beam`` (the agent's own command, which its localizer needs);
``truth``, ``setup`` and every other key are ignored, so the evaluation
cannot leak into the estimate.

Each agent ``(team, unum)`` gets its own
:class:`~services.localizer.particle_filter.Localizer`, seeded from its
identity by :func:`~services.localizer.replay.agent_seed` as in the localizer
replay (both replays see the same poses), and its own
:class:`~services.tracker.world_tracker.WorldTracker`, which takes every pose
with its covariance, as the tracker service does. Output, one object per
input record, in order::

    {"i": line index (0-based),
     "ball": {"x": m, "y": m, "vx": m/s, "vy": m/s} or null (not seen yet),
     "stop": {"x": m, "y": m} or null}

in the agent's own team frame (its own goal at negative x): the ball after
this perception, and where it will stop
(:func:`~services.tracker.prediction.predict_ball`).
"""

from __future__ import annotations

import sys
from typing import Iterator, Optional, Sequence

from shared.platform import platform_of_server
from services.localizer.particle_filter import Localizer
from services.localizer.replay import (
    ReplayError,
    agent_seed,
    default_params,
    print_replay,
    read_records,
    replay_arguments,
    server_setup,
)
from services.tracker.ball import TrackerInputError
from services.tracker.world_tracker import TrackerParams, WorldTracker
from shared.vision_model import VisionNoiseModel

__all__ = ["ReplayError", "replay_tracking", "main"]


def replay_tracking(path: str, server: str = "simspark") -> Iterator[dict]:
    """Localize and track every record of the JSONL file ``path``; yields one result per record, in order.

    Records are read by :func:`services.localizer.replay.read_records` (blank
    lines skipped, ``i`` counts file lines). Raises
    :class:`~services.localizer.replay.ReplayError` naming the line for a
    record that is not JSON, lacks ``agent`` or ``raw``, whose perception does
    not parse, or that the tracker refuses (time running backwards).
    """
    field, parse = server_setup(server)
    platform = platform_of_server(server)
    params = default_params(server)
    tracker_params = TrackerParams(vision=VisionNoiseModel.of(platform.measurement_model))
    agents: dict[tuple[str, int], tuple[Localizer, WorldTracker]] = {}
    for record in read_records(path):
        agent = record.agent
        try:
            key = (agent.team, agent.unum)
            if key not in agents:
                agents[key] = (
                    Localizer(field, agent.side, robot=platform.robot, params=params, seed=agent_seed(agent)),
                    WorldTracker(field, agent, robot=platform.robot, params=tracker_params),
                )
            localizer, tracker = agents[key]
            if record.beam is not None:
                localizer.beam(*record.beam)
            percept = parse(record.raw.encode(), agent)
            pose = localizer.update(percept)
            tracker.on_percept(percept, (pose.x, pose.y, pose.theta, pose.cov, pose.tilt))
        except TrackerInputError as exc:
            raise ReplayError(f"{path}:{record.i + 1}: refused by the tracker: {exc}") from None
        except ReplayError as exc:
            raise ReplayError(f"{path}:{record.i + 1}: {exc}") from None
        yield _result(record.i, tracker)


def _result(i: int, tracker: WorldTracker) -> dict:
    ball = tracker.ball_estimate()
    if ball is None:
        return {"i": i, "ball": None, "stop": None}
    stop = tracker.prediction()
    return {
        "i": i,
        "ball": {"x": round(ball.x, 4), "y": round(ball.y, 4), "vx": round(ball.vx, 4), "vy": round(ball.vy, 4)},
        "stop": {"x": round(stop.stop_x, 4), "y": round(stop.stop_y, 4)},
    }


def _row(result: dict) -> str:
    if result["ball"] is None:
        return f"{result['i']:>6} {'-':>9} {'-':>9} {'-':>8} {'-':>8} {'-':>9} {'-':>9}"
    b, s = result["ball"], result["stop"]
    return (
        f"{result['i']:>6} {b['x']:>9.4f} {b['y']:>9.4f} {b['vx']:>8.4f} {b['vy']:>8.4f} "
        f"{s['x']:>9.4f} {s['y']:>9.4f}"
    )


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``replay tracking FILE [--server simspark|mujoco] [--json]``: print one line per record."""
    args = replay_arguments(
        "tracking",
        "Run the localizer and the tracker offline over recorded perceptions (JSON Lines with 'agent' and 'raw').",
        argv,
    )
    return print_replay(
        replay_tracking(args.file, args.server),
        args.json,
        f"{'i':>6} {'x':>9} {'y':>9} {'vx':>8} {'vy':>8} {'stop_x':>9} {'stop_y':>9}",
        _row,
    )


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
