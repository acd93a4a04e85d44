"""Benchmark: the localizer on seeded scenarios of the embedded server, against two baselines.

``apollo3d bench localization [--seed S] [--json] [--quick] [--particles N]``
(or ``python -m bench.localization``) prints ONE JSON object (issue 4)
(``--server rcssservermj``: the live rcssservermj benchmark of
:mod:`bench.localization_mujoco` instead)::

    {"scenarios": {"standing"|"walking"|"turning"|"sideline"|"crowded"|"kidnap"|"fall"|"walking_real":
                       {"rmse_m", "p95_m", "heading_rmse_deg", "recovery_s", ...}},
     "update_ms", "mean_particles",
     "baselines": {"paper_algorithm1": {"scenarios": {...}}, "flat_likelihood": {"scenarios": {...}}},
     "kld": {"scenarios": {...}}, "targets": {...}, "seed", "particles", "quick", ...}

How the data is made
--------------------
Each scenario runs IN-PROCESS on the embedded server's pure core, without
sockets or Zenoh: a :class:`~services.simulator.world.World` and a
:class:`~services.simulator.vision.VisionSensor` seeded from ``(seed,
scenario)``, the per-cycle perception text the server would send
(:mod:`services.simulator.perception`), parsed back with
:func:`~services.agent_io.simspark_percept.parse_perception` into the
:class:`~shared.schemas.Percept` a localizer gets. The agent under test is
the left team's #1 (its team frame is the global frame). It is beamed at the
start (:meth:`World.beam`, with the server's beam noise; the localizer is told
the commanded beam pose, as an agent knows it) and then commanded like an
agent: walk commands through :meth:`World.command_walk`, the skeleton
behaviour's head scan through :meth:`World.command_head`, the trainer's move
through :meth:`World.move_agent`, falls through :meth:`World.knock_down` and
:meth:`World.command_get_up`. The order per cycle is the server's: send the
perception of the world as it is, apply the commands, step 0.02 s.

Each scenario is recorded ONCE; the filter and both baselines (and the
KLD-sampling run) then localize exactly the same percepts (same seed, same
noise, same motion), each filter seeded alike.

Scenarios (durations full / ``--quick``):

* ``standing`` (20 s / 3 s): still, the head scanning.
* ``walking`` (20 s / 4 s): a path of walk commands (forward, an arc, sideways,
  backwards, a fast curve), the head scanning; the localizer uses the
  ``ODO`` odometry of the perceptions (the walk engine's belief, without the
  world's slip).
* ``turning`` (15 s / 3 s): turning on the spot at 1.2 rad/s, clockwise in the
  middle third, the head scanning, as the skeleton's search does.
* ``sideline`` (15 s / 3 s): facing the left touch line 3 m away near a corner,
  the head still: one corner flag (F1L) and two lines in view, never more; it
  stands, side-steps along the line at 0.2 m/s for the middle third, stands.
* ``crowded`` (20 s / 3 s): standing and scanning amid six players (teammates
  and opponents) circling it 0.6 and 1.0 m away; from 1 s on, every 3 s the
  next teammate walks into it (for 2 s) and pushes it aside: motion that no
  odometry shows.
* ``kidnap`` (15 s / 4 s): standing and scanning; at 40 % of the run, right
  after a vision frame (the worst phase), the trainer moves it (no noise, no
  notice in the percepts: same play mode, odometry unchanged) 10.5 m away,
  turned by 155 degrees.
* ``fall`` (15 s / 5 s): walking at 0.4 m/s with the head scanning; at 30 %
  knocked down, it sends get-up 0.2 s later (the get-up takes 2 s) and walks on.
* ``walking_real`` (20 s / 5 s): the ``walking`` path as a real walk moves the
  torso (:meth:`WorldParams.real_walk`: sway, lean and accelerometer noise
  measured on the real server's walking recording) and without odometry, as
  the real servers send none; the head pitched down 35 deg and scanning; at
  40 % knocked down, up again as in ``fall``.

Metrics
-------
The error of a cycle is that of the cycle's estimate (the filter predicts
between vision frames) against the body's true ground pose in the team frame:
``e_xy = |(x, y) - (x, y)_true|`` and ``e_theta = wrap(theta - theta_true)``
(body heading, not the head's). Errors count from the 10th vision frame of
the run on (0.6 s: the initial convergence from the beam); for the kidnap,
the cycles within ``RECOVERY_TARGET_S`` (1.0 s) after the move are left out
too (a filter that recovers in time is judged on its tracking, one that does
not pays for it). ``rmse_m = sqrt(mean(e_xy^2))``, ``p95_m`` the 95th
percentile of ``e_xy``, ``heading_rmse_deg = sqrt(mean(e_theta^2))`` in
degrees.

``recovery_s``: kidnap: the time from the first perception after the move
until the first cycle from which on the position error stays below
``RECOVERED_M`` (0.1 m) to the end of the run (0.0 when it never exceeded
it). Fall and walking_real: the same, counted from the first perception after the get-up
has finished (the robot stands again; the localizer ignores vision while
lying, resumes it during the get-up once the torso tilts less than 45
degrees, and suspects a move when the robot is up). Errors while lying and
rising are in ``rmse_m``, ``p95_m`` and ``max_m``, not in ``recovery_s``.
None (null) elsewhere, and when the error is still above 0.1 m at the end
(``"recovered": false`` then says so).

``update_ms``: :func:`services.localizer.particle_filter.bench_update_ms`
-- the wall time (1000 calls, 60 with ``--quick``) of the observation
update (compile the frame's likelihood, weight all particles, normalize,
ESS) at ``--particles``: the lowest median of ten blocks of calls, so that
other processes on a shared core do not count (``update_ms_all_median``
is the median over all calls, with them);
``vision_update_ms`` is all a vision frame costs the localizer there, and
``in_run_update_ms`` the median wall time of :meth:`Localizer.update` on the
vision cycles of the runs (parsing excluded). Timings are the only
non-deterministic values: the same seed gives the same JSON otherwise.

``mean_particles``: the mean particle count over all cycles of all scenarios
of a run with KLD-sampling on (``LocalizerParams(kld=KldSettings())``); its
errors are under ``"kld"``.

``targets``: issue 4's embedded-server targets, each ``{"value", "target",
"met"}``: RMSE <= 0.01 m standing and <= 0.03 m walking, the worst scenario's
heading RMSE <= 0.3 deg, the kidnap's ``recovery_s`` <= 1.0 s, ``update_ms``
<= 0.5; and ``beats_both_baselines``: per scenario whether ``rmse_m``,
``p95_m`` and ``heading_rmse_deg`` are below both baselines' (``met`` is
judged on ``rmse_m``, ``met_on_every_metric`` on all three).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from services.agent_io.simspark_percept import parse_perception
from services.coordinator.skeleton_behaviour import BehaviourParams
from services.localizer.particle_filter import Localizer, LocalizerParams, bench_update_ms
from services.localizer.resampling import KldSettings
from services.simulator.perception import GameStateInfo, perception_text
from services.simulator.vision import VisionParams, VisionSensor
from services.simulator.world import World, WorldParams
from shared.field import SIMSPARK_FIELD, wrap_angle
from shared.schemas import AgentId, Percept

__all__ = [
    "SCENARIOS",
    "Recording",
    "record_scenario",
    "localize",
    "scenario_metrics",
    "run",
]

CYCLE_S = 0.02
#: the play mode throughout (the game runs; a change of play mode would tell the localizer of a move)
PLAY_MODE = "PlayOn"
#: the agent under test: the left team's #1 (its team frame is the global frame)
TEAM = "Apollo3D"
OPPONENT = "Opponent"
ME = ("left", 1)
TEAM_NAMES = {"left": TEAM, "right": OPPONENT}
#: errors count from this vision frame on (the initial convergence)
CONVERGENCE_FRAMES = 10
#: the error below which a kidnapped / fallen agent counts as recovered (m)
RECOVERED_M = 0.1
#: issue 4's recovery target (s); also the grace window after a kidnap
RECOVERY_TARGET_S = 1.0
#: a cycle with a position error above this counts as lost (m)
LOST_M = 0.5

#: what a scenario's script may do to the agent (see Scenario)
MOVED = "moved"
KNOCKED_DOWN = "knocked_down"
#: the world's event when a get-up has finished
GOT_UP = "got_up"

#: the skeleton behaviour's head scan (amplitude rad, period s, tilt rad), as our agents scan
_BEHAVIOUR = BehaviourParams()
SCAN_TILT = -0.3


# --- the agents' commands ----------------------------------------------------------------------


def _cycle(t: float) -> int:
    """The cycle at time ``t`` (s)."""
    return int(round(t / CYCLE_S))


def _scan_head(world: World, key: tuple[str, int], t: float) -> None:
    """The skeleton behaviour's sinusoidal head scan."""
    pan = _BEHAVIOUR.scan_amplitude * math.sin(2.0 * math.pi * t / _BEHAVIOUR.scan_period_s)
    world.command_head(key[0], key[1], pan, SCAN_TILT)


def _segments(t: float, duration: float, segments: list[tuple[float, tuple[float, float, float]]]):
    """The walk command of a path of (relative length, (vx, vy, omega)) segments stretched to ``duration``."""
    total = sum(length for length, _ in segments)
    at = t / duration * total
    for length, command in segments:
        if at < length:
            return command
        at -= length
    return segments[-1][1]


def _standing(world: World, t: float, duration: float) -> Optional[str]:
    _scan_head(world, ME, t)
    return None


_WALK_PATH = [
    (3.0, (0.6, 0.0, 0.0)),  # forward
    (3.0, (0.5, 0.0, 0.5)),  # an arc to the left
    (2.0, (0.0, 0.3, 0.0)),  # sideways to the left
    (2.0, (-0.3, 0.0, 0.0)),  # backwards
    (3.0, (0.6, 0.1, -0.6)),  # a fast curve to the right
]


def _walking(world: World, t: float, duration: float) -> Optional[str]:
    world.command_walk(*ME, *_segments(t, duration, _WALK_PATH))
    _scan_head(world, ME, t)
    return None


def _turning(world: World, t: float, duration: float) -> Optional[str]:
    # 1.2 rad/s, counter-clockwise in the first and last third, clockwise in the middle one
    sign = -1.0 if duration / 3.0 <= t < 2.0 * duration / 3.0 else 1.0
    world.command_walk(*ME, 0.0, 0.0, sign * 1.2)
    _scan_head(world, ME, t)
    return None


def _sideline(world: World, t: float, duration: float) -> Optional[str]:
    # facing +y (the left touch line): body "left" is -x; side-step to the right (+x) in the middle third
    third = duration / 3.0
    vy = -0.2 if third <= t < 2.0 * third else 0.0
    world.command_walk(*ME, 0.0, vy, 0.0)
    world.command_head(*ME, 0.0, SCAN_TILT)
    return None


#: the crowd around the agent, two rings that do not touch (players are 0.3 m wide): three teammates
#: circling counter-clockwise 0.6 m away, three opponents clockwise 1.0 m away.
#: (side, unum, radius m, start angle rad, tangential speed m/s, + counter-clockwise)
_CROWD = [
    ("left", 2, 0.6, 0.0, 0.25),
    ("left", 3, 0.6, 2.1, 0.25),
    ("left", 4, 0.6, 4.2, 0.25),
    ("right", 1, 1.0, 1.0, -0.3),
    ("right", 2, 1.0, 3.1, -0.3),
    ("right", 3, 1.0, 5.2, -0.3),
]
_CROWD_CENTRE = (-2.0, 0.5)
#: from this time on (s), every _PUSH_EVERY_S the next teammate of the inner ring walks into the agent ...
_PUSH_FROM_S = 1.0
_PUSH_EVERY_S = 3.0
#: ... for this long (s: about 1 s to get there, the rest pushing) ...
_PUSH_S = 2.0
#: ... at this speed (m/s; below the world's 0.4 m/s fall threshold), then goes back to circling
_PUSH_SPEED = 0.3


def _crowd_setup(world: World) -> None:
    cx, cy = _CROWD_CENTRE
    for side, unum, radius, angle, speed in _CROWD:
        world.add_agent(side, unum)
        heading = angle + math.copysign(0.5 * math.pi, speed)  # tangent to its circle
        world.move_agent(side, unum, cx + radius * math.cos(angle), cy + radius * math.sin(angle), heading)


def _crowded(world: World, t: float, duration: float) -> Optional[str]:
    _scan_head(world, ME, t)
    me = world.agents[ME]
    turn = int((t - _PUSH_FROM_S) // _PUSH_EVERY_S)
    pushing = t >= _PUSH_FROM_S and t - _PUSH_FROM_S - turn * _PUSH_EVERY_S < _PUSH_S
    pusher = _CROWD[turn % 3][:2] if pushing else None
    for side, unum, radius, _, speed in _CROWD:
        other = world.agents[(side, unum)]
        _scan_head(world, (side, unum), t + unum)
        if (side, unum) == pusher:
            # walk straight at the agent, turning towards it
            bearing = wrap_angle(math.atan2(me.y - other.y, me.x - other.x) - other.theta)
            world.command_walk(side, unum, _PUSH_SPEED * max(0.0, math.cos(bearing)), 0.0, 2.0 * bearing)
            continue
        # circle the agent: along the tangent, turning at v / r, side-stepping back to the radius
        direction = math.copysign(1.0, speed)
        dx, dy = other.x - me.x, other.y - me.y
        too_far = math.hypot(dx, dy) - radius
        bearing = wrap_angle(math.atan2(dy, dx) + direction * 0.5 * math.pi - other.theta)
        # body "left" points at the centre when circling counter-clockwise, away from it clockwise
        vy = 0.5 * too_far * direction
        world.command_walk(side, unum, abs(speed), vy, direction * abs(speed) / radius + 2.0 * bearing)
    return None


#: where the trainer moves the kidnapped agent (global frame = the agent's team frame)
_KIDNAP_TO = (4.0, -2.5, -2.2)
_KIDNAP_AT = 0.4


def _kidnap(world: World, t: float, duration: float) -> Optional[str]:
    _scan_head(world, ME, t)
    # right after a vision frame, the worst phase: the next frame is a whole vision period away
    period = VisionParams().period_cycles
    if _cycle(t) == _cycle(_KIDNAP_AT * duration) // period * period:
        world.move_agent(*ME, *_KIDNAP_TO)
        return MOVED
    return None


_FALL_AT = 0.3
#: the agent notices the fall (ACC) and sends get-up this much later (s)
_GET_UP_DELAY_S = 0.2


def _knock_down_and_get_up(world: World, t: float, fall_s: float) -> Optional[str]:
    """Knock the agent down at ``fall_s`` and send get-up ``_GET_UP_DELAY_S`` later; the event caused."""
    fall_cycle = _cycle(fall_s)
    if _cycle(t) == fall_cycle:
        world.knock_down(*ME)
        return KNOCKED_DOWN
    if _cycle(t) == fall_cycle + _cycle(_GET_UP_DELAY_S):
        world.command_get_up(*ME)
    return None


def _fall(world: World, t: float, duration: float) -> Optional[str]:
    world.command_walk(*ME, 0.4, 0.0, 0.0)
    _scan_head(world, ME, t)
    return _knock_down_and_get_up(world, t, _FALL_AT * duration)


#: the head pitched down as the walking recording's agent holds it (rad, positive up)
_REAL_WALK_TILT = math.radians(-35.0)


def _walking_real(world: World, t: float, duration: float) -> Optional[str]:
    """The walking path with a real walk's torso, the head pitched down 35 deg and scanning, and a fall."""
    world.command_walk(*ME, *_segments(t, duration, _WALK_PATH))
    pan = _BEHAVIOUR.scan_amplitude * math.sin(2.0 * math.pi * t / _BEHAVIOUR.scan_period_s)
    world.command_head(*ME, pan, _REAL_WALK_TILT)
    return _knock_down_and_get_up(world, t, 0.4 * duration)


def _no_setup(world: World) -> None:
    return None


@dataclass(frozen=True)
class Scenario:
    """One seeded scenario: where the agent is beamed (team frame) and what it is commanded each cycle.

    ``script(world, t, duration)`` issues the cycle's commands (``t``: the
    time of the perception just sent, s) and returns the event it caused
    (:data:`MOVED`, :data:`KNOCKED_DOWN`), else None.
    """

    name: str
    duration_s: float
    quick_duration_s: float
    beam: tuple[float, float, float]
    script: Callable[[World, float, float], Optional[str]]
    setup: Callable[[World], None] = _no_setup
    #: the world's parameters (a walking torso as on the real server: WorldParams.real_walk)
    world: Callable[[], WorldParams] = WorldParams


SCENARIOS: tuple[Scenario, ...] = (
    Scenario("standing", 20.0, 3.0, (-6.0, 2.0, 0.3), _standing),
    Scenario("walking", 20.0, 4.0, (-8.0, -3.0, 0.0), _walking),
    Scenario("turning", 15.0, 3.0, (-3.0, 1.0, 0.0), _turning),
    Scenario("sideline", 15.0, 3.0, (-11.5, 7.0, 0.5 * math.pi), _sideline),
    Scenario("crowded", 20.0, 3.0, (_CROWD_CENTRE[0], _CROWD_CENTRE[1], 0.0), _crowded, _crowd_setup),
    Scenario("kidnap", 15.0, 4.0, (-5.0, 3.0, 0.5), _kidnap),
    Scenario("fall", 15.0, 5.0, (-7.0, -1.0, 0.2), _fall),
    Scenario("walking_real", 20.0, 5.0, (-8.0, -3.0, 0.0), _walking_real, world=WorldParams.real_walk),
)
SCENARIO_NAMES = tuple(s.name for s in SCENARIOS)


# --- recording ---------------------------------------------------------------------------------


@dataclass
class Recording:
    """One scenario's percepts and truth, cycle by cycle.

    ``truth`` (T, 3): the body's ground pose (x m, y m, theta rad) in the
    agent's team frame at each perception; ``time_s`` (T,); ``has_vision``
    (T,) bool. ``moved_s`` / ``fell_s`` / ``up_s``: time of the first
    perception after the trainer's move / the knock-down / the end of the
    get-up (None when none). ``n_landmarks`` (T,): flags and posts in view
    (0 on cycles without vision).
    """

    name: str
    beam: tuple[float, float, float]
    percepts: list[Percept]
    truth: np.ndarray
    time_s: np.ndarray
    has_vision: np.ndarray
    moved_s: Optional[float] = None
    fell_s: Optional[float] = None
    up_s: Optional[float] = None
    n_landmarks: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))


def record_scenario(scenario: Scenario, seed: int, quick: bool = False) -> Recording:
    """Run ``scenario`` on the embedded server's core and record what the agent perceives (see the module doc)."""
    index = SCENARIO_NAMES.index(scenario.name)
    world_seed, vision_seed = np.random.SeedSequence([seed, index]).spawn(2)
    world = World(SIMSPARK_FIELD, scenario.world(), np.random.default_rng(world_seed))
    vision = VisionSensor(SIMSPARK_FIELD, VisionParams(), np.random.default_rng(vision_seed), TEAM_NAMES)
    world.add_agent(*ME)
    scenario.setup(world)
    world.beam(*ME, *scenario.beam)
    agent_id = AgentId(TEAM, ME[1], ME[0])
    duration = scenario.quick_duration_s if quick else scenario.duration_s
    n_cycles = int(round(duration / CYCLE_S))
    percepts, truth, times, has_vision, landmarks = [], [], [], [], []
    event_s: dict[str, float] = {}
    pending: Optional[str] = None
    for cycle in range(n_cycles):
        t = cycle * CYCLE_S
        game = GameStateInfo(play_mode=PLAY_MODE, game_time_s=t)
        text = perception_text(
            world, vision, *ME, cycle, game, TEAM_NAMES, announce_identity=cycle == 0, cycle_s=CYCLE_S
        )
        percept = parse_perception(text.encode("ascii"), agent_id).percept
        percepts.append(percept)
        truth.append(world.agents[ME].team_pose())
        times.append(t)
        has_vision.append(percept.vision is not None)
        landmarks.append(len(percept.vision.landmarks) if percept.vision is not None else 0)
        if pending is not None:
            event_s.setdefault(pending, t)
        pending = scenario.script(world, t, duration)
        if any(e.kind == "got_up" and (e.side, e.unum) == ME for e in world.step(CYCLE_S)):
            pending = GOT_UP
    return Recording(
        name=scenario.name,
        beam=scenario.beam,
        percepts=percepts,
        truth=np.array(truth, dtype=float),
        time_s=np.array(times),
        has_vision=np.array(has_vision, dtype=bool),
        moved_s=event_s.get(MOVED),
        fell_s=event_s.get(KNOCKED_DOWN),
        up_s=event_s.get(GOT_UP),
        n_landmarks=np.array(landmarks, dtype=int),
    )


# --- localizing and scoring -------------------------------------------------------------------


@dataclass
class Track:
    """A filter's estimates over a recording: (T, 3) poses, (T,) confidence, particle count, and update times (s)."""

    poses: np.ndarray
    confidence: np.ndarray
    n_particles: np.ndarray
    vision_update_s: list[float]


def localize(recording: Recording, params: LocalizerParams, seed: int) -> Track:
    """Run one localizer over a recording's percepts, starting from the commanded beam pose."""
    localizer = Localizer(SIMSPARK_FIELD, ME[0], params=params, seed=seed)
    localizer.beam(*recording.beam)
    poses = np.empty((len(recording.percepts), 3))
    confidence = np.empty(len(recording.percepts))
    n_particles = np.empty(len(recording.percepts), dtype=int)
    timings = []
    clock = time.perf_counter
    for i, percept in enumerate(recording.percepts):
        t0 = clock()
        estimate = localizer.update(percept)
        if percept.vision is not None:
            timings.append(clock() - t0)
        poses[i] = (estimate.x, estimate.y, estimate.theta)
        confidence[i] = estimate.confidence
        n_particles[i] = estimate.n_particles
    return Track(poses, confidence, n_particles, timings)


def _recovery_s(
    time_s: np.ndarray, error_xy: np.ndarray, since_s: Optional[float]
) -> tuple[Optional[float], Optional[bool]]:
    """(Time from ``since_s`` until the error stays below RECOVERED_M to the end, True).

    (0.0, True) when it never exceeded it, (None, False) when it is above at
    the end, (None, None) without an event (``since_s`` None).
    """
    if since_s is None:
        return None, None
    after = time_s >= since_s - 1e-9
    err = error_xy[after]
    if err[-1] >= RECOVERED_M:
        return None, False
    above = np.flatnonzero(err >= RECOVERED_M)
    if len(above) == 0:
        return 0.0, True
    first_good = above[-1] + 1
    return float(time_s[after][first_good] - since_s), True


def scenario_metrics(recording: Recording, track: Track) -> dict:
    """Errors of a track against the recording's truth (see the module doc for the definitions)."""
    error = track.poses - recording.truth
    error_xy = np.hypot(error[:, 0], error[:, 1])
    error_theta = np.degrees(np.abs((error[:, 2] + math.pi) % (2.0 * math.pi) - math.pi))
    vision_index = np.flatnonzero(recording.has_vision)
    start = recording.time_s[vision_index[CONVERGENCE_FRAMES - 1]] if len(vision_index) >= CONVERGENCE_FRAMES else 0.0
    counted = recording.time_s >= start - 1e-9
    if recording.moved_s is not None:
        grace = (recording.time_s >= recording.moved_s - 1e-9) & (
            recording.time_s < recording.moved_s + RECOVERY_TARGET_S - 1e-9
        )
        counted &= ~grace
    exy, eth = error_xy[counted], error_theta[counted]
    out = {
        "rmse_m": _round(math.sqrt(float(np.mean(exy**2))), 5),
        "p95_m": _round(float(np.percentile(exy, 95)), 5),
        "heading_rmse_deg": _round(math.sqrt(float(np.mean(eth**2))), 4),
        "recovery_s": None,
        "max_m": _round(float(np.max(exy)), 4),
        "lost_fraction": _round(float(np.mean(exy > LOST_M)), 4),
        "mean_confidence": _round(float(np.mean(track.confidence[counted])), 3),
        "cycles": int(np.sum(counted)),
    }
    if recording.fell_s is not None and recording.up_s is not None:
        down = (recording.time_s >= recording.fell_s - 1e-9) & (recording.time_s < recording.up_s - 1e-9)
        out["down_max_m"] = _round(float(np.max(error_xy[down])), 4)  # lying and rising
    since = recording.moved_s if recording.moved_s is not None else recording.up_s
    if since is not None:
        recovery, recovered = _recovery_s(recording.time_s, error_xy, since)
        out["recovery_s"] = None if recovery is None else _round(recovery, 3)
        out["recovered"] = recovered
    return out


def _round(value: float, digits: int) -> float:
    return float(round(value, digits))


# --- the benchmark -------------------------------------------------------------------------------


def _variants(particles: int) -> dict[str, LocalizerParams]:
    return {
        "filter": LocalizerParams(n_particles=particles),
        "paper_algorithm1": LocalizerParams.paper_algorithm1(n_particles=particles),
        "flat_likelihood": LocalizerParams.flat_likelihood(n_particles=particles),
        "kld": LocalizerParams(n_particles=particles, kld=KldSettings()),
    }


def _targets(result: dict) -> dict:
    """Issue 4's embedded-server targets, each with its value and whether it is met."""
    ours = result["scenarios"]
    base = result["baselines"]

    def target(value, limit) -> dict:
        return {"value": value, "target": limit, "met": value is not None and value <= limit}

    compared = ("rmse_m", "p95_m", "heading_rmse_deg")
    beats = {
        name: {m: all(ours[name][m] < base[b]["scenarios"][name][m] for b in base) for m in compared}
        for name in ours
    }
    return {
        "standing_rmse_m": target(ours["standing"]["rmse_m"], 0.01),
        "walking_rmse_m": target(ours["walking"]["rmse_m"], 0.03),
        "heading_rmse_deg_max": target(max(s["heading_rmse_deg"] for s in ours.values()), 0.3),
        "kidnap_recovery_s": target(ours["kidnap"]["recovery_s"], RECOVERY_TARGET_S),
        "update_ms": target(result["update_ms"], 0.5),
        # "better" is a lower position RMSE; the other metrics are shown beside it
        "beats_both_baselines": {
            "per_scenario": beats,
            "met": all(b["rmse_m"] for b in beats.values()),
            "met_on_every_metric": all(all(b.values()) for b in beats.values()),
        },
    }


def run(argv: list[str] | None = None) -> dict:
    """Parse ``argv``, run the benchmark, print the JSON object (one line with ``--json``) and return it."""
    parser = argparse.ArgumentParser(prog="apollo3d bench localization", description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="seed of every scenario and filter (default 0)")
    parser.add_argument("--json", action="store_true", help="print the result on one line")
    parser.add_argument("--quick", action="store_true", help="short scenarios (for tests)")
    parser.add_argument("--particles", type=int, default=1000, help="particles of every filter (default 1000)")
    parser.add_argument("--server", choices=["embedded", "rcssservermj"], default="embedded",
                        help="embedded: the seeded scenarios (default); rcssservermj: a live rcssservermj "
                             "against its own truth (bench/localization_mujoco.py)")
    parser.add_argument("--seconds", type=float, default=30.0, help="rcssservermj: simulated seconds (default 30)")
    parser.add_argument("--players", type=int, default=3, help="rcssservermj: our standing agents (default 3)")
    args = parser.parse_args(argv)
    if args.particles < 10:
        parser.error(f"--particles must be at least 10, got {args.particles}")
    if args.server == "rcssservermj":
        from bench.localization_mujoco import run_rcssservermj

        if not 1 <= args.players <= 7:
            parser.error(f"--players must be 1..7 on rcssservermj's 7-v-7 field, got {args.players}")
        result = run_rcssservermj(args.seed, seconds=args.seconds, players=args.players)
    else:
        result = run_benchmark(args.seed, quick=args.quick, particles=args.particles)
    print(json.dumps(result) if args.json else json.dumps(result, indent=2))
    return result


def run_benchmark(seed: int = 0, quick: bool = False, particles: int = 1000) -> dict:
    """The benchmark's result (see the module doc) without printing it."""
    t_start = time.perf_counter()
    variants = _variants(particles)
    per_variant: dict[str, dict] = {name: {} for name in variants}
    particle_counts = []
    in_run_updates: list[float] = []
    for index, scenario in enumerate(SCENARIOS):
        recording = record_scenario(scenario, seed, quick)
        filter_seed = int(np.random.SeedSequence([seed, index, 1]).generate_state(1)[0])
        for name, params in variants.items():
            track = localize(recording, params, filter_seed)
            per_variant[name][scenario.name] = scenario_metrics(recording, track)
            if name == "kld":
                particle_counts.append(track.n_particles)
            if name == "filter":
                in_run_updates.extend(track.vision_update_s)
    timing = bench_update_ms(n_particles=particles, repeats=60 if quick else 1000, seed=seed)
    result = {
        "scenarios": per_variant["filter"],
        "update_ms": _round(timing["update_ms"], 4),
        "mean_particles": _round(float(np.mean(np.concatenate(particle_counts))), 1),
        "baselines": {
            "paper_algorithm1": {"scenarios": per_variant["paper_algorithm1"]},
            "flat_likelihood": {"scenarios": per_variant["flat_likelihood"]},
        },
        "kld": {"scenarios": per_variant["kld"]},
        "vision_update_ms": _round(timing["vision_update_ms"], 4),
        "update_ms_all_median": _round(timing["update_ms_all_median"], 4),
        "in_run_update_ms": _round(1e3 * float(np.median(in_run_updates)), 4),
        "benchmark": "localization",
        "seed": seed,
        "quick": quick,
        "particles": particles,
        "convergence_frames": CONVERGENCE_FRAMES,
        "recovered_m": RECOVERED_M,
    }
    result["targets"] = _targets(result)
    result["wall_s"] = _round(time.perf_counter() - t_start, 2)
    result["python"] = platform.python_version()
    return result


if __name__ == "__main__":
    run(sys.argv[1:])
