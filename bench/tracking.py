"""The tracker against the truth: seeded scenarios on the embedded server's pure core.

    apollo3d bench tracking --json [--seed S] [--quick]
    python -m bench.tracking --json

Every run is one embedded server in-process (no sockets, no Zenoh): a
:class:`~services.simulator.world.World` and its
:class:`~services.simulator.vision.VisionSensor` (the real server's noise),
things placed with the world's trainer calls (``move_agent``, ``set_ball``:
what the monitor port's trainer commands call), stepped at 0.02 s. Each
cycle the observing agent (``Apollo3D`` #1, left team, so its team frame is
the global frame) gets the perception text the server would send
(:func:`services.simulator.perception.perception_text`), parsed by
:func:`~services.agent_io.simspark_percept.parse_perception`; its
:class:`~services.localizer.particle_filter.Localizer` gives the pose (told
the start pose, as a beamed agent knows it) and two
:class:`~services.tracker.world_tracker.WorldTracker` run on the same percepts
and poses: the Kalman tracker and the finite-difference baseline
(:class:`~services.tracker.ball.FiniteDifferenceBall`; for players the same
baseline per robot). The first ``WARMUP_CYCLES`` (0.5 s) of a run are never
scored.

Scenarios (team frame, metres; ``k`` the world's ball drag, 1.05 /s):

``still``
    the ball at rest 1.5-13 m away, within 46 deg of the observer's heading.
``rolling``
    the ball set rolling (trainer) at 1, 2 and 4 m/s (4 runs each), along
    paths that stay in view, until it is nearly still.
``kick``
    a teammate kicks a ball at rest (2, 4, 6 m/s, 3 runs each; the world adds
    8 % speed and 4 deg direction noise), and the trainer deflects a rolling
    ball (4 runs: a new velocity 60-120 deg off, 1.5-3 m/s).
``shot``
    the ball rolled at our goal from 5, 8 and 12 m (4 runs each), fast
    enough to reach the line at 1-2.5 m/s (``v0 = v_line + k d``), aimed
    0.35-0.85 m off the centre, past the goalkeeper-observer standing 0.7 m
    in front of the goal's centre.
``unseen``
    a ball rolling (1.5-2 m/s at the start, set during the warm-up, so that
    the scored part is losing and finding a tracked ball) while the observer
    turns its head away (pan 110 deg) for 1.2 s, and back.
``heard``
    the same rolling ball while the observer looks away for 2 s, and a
    teammate who sees it says where it was: a report every
    ``HEARD_EVERY_CYCLES`` (6: on the 11-player channel one message is heard
    every two cycles, and about a third of the team sees the ball), the ball
    one cycle before (``age_s`` 0.02, delivered the next
    cycle) with the teammate's own error (sd ``HEARD_SD_M``, 3 cm per axis),
    fused by :meth:`WorldTracker.on_report` at the service's default report
    sd. ``HEARD_DEFLECT_AFTER`` (10) cycles after it looked away the
    trainer deflects the ball (60-120 deg, 3-6 m/s): the kick the agent
    did not see, which only the reports tell it. What an agent turned away
    from the ball has of it from the team channel (the baseline only starts
    a track from a report).
``opponents``
    6 opponents walking for 15 s to random waypoints in view (one lane each,
    so that they do not collide), 0.2-0.6 m/s, turning on the way.

``--quick`` runs one short run per scenario (the tests' smoke run).

Figures per scenario (both filters, on the same data; vision frames only,
``|.|`` the ground-plane norm):

``rmse_m``
    RMS of ``|estimated - true ball position|`` over the frames that show the
    ball (``opponents``: of the player tracks seen in the frame, ground point
    under the torso).
``velocity_rmse_mps``
    RMS of the velocity error over the same frames, from the ``KICK_FRAME``
    (3rd) frame showing the ball after the last velocity change on (before it
    no filter can know the new velocity: the ball may have moved for any part
    of the 3 cycles before the first frame); for ``kick`` the error at exactly
    that frame after each kick or deflection (``velocity_rmse_from_kick_frame_mps``:
    from it on). ``velocity_rmse_every_frame_mps`` counts every frame showing
    the ball, the first ones after a change too.
``stop_point_error_m``
    RMS of ``|predicted - true stopping point|`` over the frames showing the
    ball from the 3rd frame after the last velocity change on (``still``: all
    frames, the truth is where the ball lies). The true stopping point is the
    world's own roll-out of the ball from the change, without agents.
``goal_crossing_error_m``
    (``shot``) RMS over shots of ``|predicted - true y|`` at the goal line,
    predicted at the last frame showing the ball ``CROSSING_LEAD_S`` (0.5 s)
    or more before the ball's centre crosses the line. A "stops short"
    prediction counts as an error of a goal width.
``goal_crossing_lead_s``
    (``shot``) the smallest over shots of the lead time: how long before the
    ball crosses the prediction is within ``CROSSING_TOLERANCE_M`` (0.2 m) and
    stays so in every later frame showing the ball.

A figure that does not apply is null. ``unseen`` and ``heard`` add
``rmse_unseen_m`` and ``velocity_rmse_unseen_mps`` (the frames without the
ball: what the prediction alone gives, or the prediction and the reports);
every scenario
adds ``frames`` and the localizer's ``pose_rmse_m``. ``update_ms`` is the
median CPU time (of the thread, so other processes on the machine do not
inflate it) of one tracker cycle (``on_percept`` and ``world``) over every
cycle of every run, ``update_ms_vision`` over the cycles with vision;
``update_ms_22_players`` the same for an observer seeing 21 robots and the
ball. The baseline's timings are those of its whole tracker (the
finite-difference ball, the same Kalman player tracks). ``targets`` compares
the Kalman figures with issue 5's targets.
Everything but the timings is a function of ``--seed``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

import numpy as np

from shared.field import SIMSPARK_FIELD, wrap_angle
from shared.geometry import camera_from_joints
from shared.robots import NAO
from shared.schemas import AgentId, Percept
from services.agent_io.simspark_percept import parse_perception
from services.localizer.particle_filter import Localizer, PoseEstimate
from services.simulator.perception import GameStateInfo, perception_text
from services.simulator.vision import VisionParams, VisionSensor
from services.simulator.world import World, WorldParams
from services.tracker.ball import FiniteDifferenceBall
from services.tracker.players import PlayerTrackerParams, player_ground_position
from services.tracker.world_tracker import WorldTracker, pose_arrays, project_polar
from shared.vision_model import VisionNoiseModel

__all__ = ["run", "Run", "VelocityChange", "roll_out", "FiniteDifferencePlayers", "SCENARIOS", "FIGURES"]

TEAM = "Apollo3D"
OPPONENT = "Opp"
TEAM_NAMES = {"left": TEAM, "right": OPPONENT}
CYCLE_S = 0.02
#: cycles at the start of every run that are not scored (the localizer and the tracks settle)
WARMUP_CYCLES = 25
FILTERS = ("kalman", "finite_difference")
SCENARIOS = ("still", "rolling", "kick", "shot", "unseen", "heard", "opponents")
FIGURES = ("rmse_m", "velocity_rmse_mps", "stop_point_error_m", "goal_crossing_error_m", "goal_crossing_lead_s")
#: velocities and stopping points are scored from this frame showing the ball after a velocity change on
KICK_FRAME = 3
#: the goal-line crossing is judged this long before the ball arrives (s) ...
CROSSING_LEAD_S = 0.5
#: ... and must be within this distance of the truth (m)
CROSSING_TOLERANCE_M = 0.2
#: heard: a teammate's ball report every this many cycles, with this sd per axis (m)
HEARD_EVERY_CYCLES = 6
HEARD_SD_M = 0.03
#: heard: the trainer deflects the ball this many cycles after the observer looked away
HEARD_DEFLECT_AFTER = 10
#: a rolling run ends when the true ball speed falls below this (m/s)
NEARLY_STILL_MPS = 0.05
# Issue 5's targets: ball error while visible (m), velocity error 3 frames after a kick (m/s),
# stopping point (m); a 22-robot view in a tenth of the 20 ms cycle ("fits easily", ms of CPU).
TARGET_BALL_RMSE_M = 0.03
TARGET_KICK_VELOCITY_MPS = 0.15
TARGET_STOP_POINT_M = 0.3
TARGET_UPDATE_22_MS = 2.0

FIELD = SIMSPARK_FIELD
PARAMS = WorldParams()
Pose3 = tuple[float, float, float]


# --- the truth of a velocity change -------------------------------------------------------


def roll_out(world: World, max_s: float = 20.0) -> np.ndarray:
    """The ball's ground track (n, 2) from its current state until it rests, one row per cycle.

    Stepped in a copy of the world with the ball alone (same field, same
    physics; the ball's physics draws no random numbers), so it is the true
    future of a ball that no agent touches. Row 0 is the current position.
    """
    ghost = World(world.field, world.params, np.random.default_rng(0))
    b = world.ball
    ghost.set_ball(b.x, b.y, b.z, b.vx, b.vy, b.vz)
    g = ghost.ball
    resting_z = world.field.ball_radius + 1e-9
    track = [(g.x, g.y)]
    for _ in range(int(round(max_s / CYCLE_S))):
        if g.speed == 0.0 and g.vz == 0.0 and g.z <= resting_z:
            break
        ghost.step(CYCLE_S)
        track.append((g.x, g.y))
    return np.array(track)


@dataclass(frozen=True)
class VelocityChange:
    """A change of the ball's velocity: a trainer ``set_ball`` or a kick.

    ``cycle``: the last perception before the ball moves with the new
    velocity (frames of later cycles show the change); ``kind``: ``"roll"``,
    ``"kick"``, ``"deflect"`` or ``"shot"``. ``path``: the ball's true ground
    track (n, 2) from cycle ``path_cycle`` on (:func:`roll_out`).
    """

    cycle: int
    kind: str
    path_cycle: int
    path: np.ndarray

    @property
    def stop(self) -> np.ndarray:
        """Where the ball comes to rest (m)."""
        return self.path[-1]

    def goal_crossing(self, goal_x: float) -> Optional[tuple[float, float]]:
        """(time s, y m) at which the ball's centre first reaches ``x = goal_x`` from the +x side; None if never.

        Linear interpolation between the two cycles around the crossing.
        """
        x = self.path[:, 0]
        beyond = np.flatnonzero(x <= goal_x)
        if len(beyond) == 0 or beyond[0] == 0:
            return None
        j = int(beyond[0])
        (x0, y0), (x1, y1) = self.path[j - 1], self.path[j]
        f = (x0 - goal_x) / (x0 - x1)
        return (self.path_cycle + j - 1 + f) * CYCLE_S, float(y0 + f * (y1 - y0))


# --- the players' baseline -----------------------------------------------------------------------


def player_measurements(
    percept: Percept, pose: tuple, own: tuple[str, int], params: PlayerTrackerParams, noise: VisionNoiseModel
) -> dict[tuple[str, int], tuple[np.ndarray, np.ndarray]]:
    """Ground point (x, y) and 2x2 covariance of every robot in the percept's vision, but ``own``.

    The same projection and body-part choice as the tracker
    (:func:`~services.tracker.world_tracker.project_polar`,
    :func:`~services.tracker.players.player_ground_position`).
    """
    vision = percept.vision
    if vision is None or not vision.players:
        return {}
    polars, owners = [], []
    for seen in vision.players:
        if (seen.team, seen.unum) == own:
            continue
        for part, polar in seen.parts.items():
            polars.append(polar)
            owners.append(((seen.team, seen.unum), part))
    if not polars:
        return {}
    mean, cov = pose_arrays(pose)
    cam_pos, cam_rot = camera_from_joints(NAO, percept.joints_rad, percept.acc_mps2)
    points, covs = project_polar(np.array(polars), cam_pos, cam_rot, mean, cov, noise)
    parts: dict[tuple[str, int], dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    for (key, part), point, c in zip(owners, points, covs):
        parts.setdefault(key, {})[part] = (point[:2], c)
    out = {}
    for key, seen_parts in parts.items():
        measured = player_ground_position(seen_parts, params)
        if measured is not None:
            out[key] = measured
    return out


class FiniteDifferencePlayers:
    """Baseline player tracks: per robot a :class:`FiniteDifferenceBall` (last seen ground point, velocity
    by finite differences over the last frames), fed with the tracker's own measurements."""

    def __init__(self, agent: AgentId) -> None:
        self.own = (agent.team, agent.unum)
        self.params = PlayerTrackerParams()
        self.noise = VisionNoiseModel()
        self.tracks: dict[tuple[str, int], FiniteDifferenceBall] = {}
        self._cycle: Optional[int] = None

    def on_percept(self, percept: Percept, pose: tuple) -> list[tuple[str, int]]:
        """Advance to the percept's cycle and fuse its robots; the keys updated in this frame."""
        steps = 0 if self._cycle is None else percept.cycle - self._cycle
        self._cycle = percept.cycle
        for track in self.tracks.values():
            track.predict(steps)
        seen = player_measurements(percept, pose, self.own, self.params, self.noise)
        for key, (z, r) in seen.items():
            self.tracks.setdefault(key, FiniteDifferenceBall(cycle_s=CYCLE_S)).update_vision(z, r)
        return list(seen)


# --- one run -------------------------------------------------------------------------------------


@dataclass
class Frame:
    """One vision frame of a run: the truth and both filters' estimates (team frame, m, m/s).

    ``ball``/``prediction`` per filter: (x, y, vx, vy) (None before the
    first sighting) and (stop x, stop y, crossing y or NaN), the latter only
    on scored frames that show the ball. ``players``: per filter, the tracks
    of the robots seen in this frame, (x, y, vx, vy); ``players_truth`` the
    same for every robot but the observer.
    """

    cycle: int
    scored: bool
    ball_seen: bool
    ball_truth: np.ndarray
    ball: dict[str, Optional[np.ndarray]]
    prediction: dict[str, Optional[tuple[float, float, float]]]
    players_truth: dict[tuple[str, int], np.ndarray]
    players: dict[str, dict[tuple[str, int], np.ndarray]]
    pose_error_m: float


class Run:
    """One seeded in-process embedded server with an observing agent and both filters (module docstring).

    ``observer``: its pose (x, y, theta), global = team frame; ``others``:
    (side, unum, pose) of the other robots (global frame); ``ball``: where the
    ball rests at the start. Scenario scripts call :meth:`advance` and, between
    cycles, the world's commands and :meth:`trainer_ball`.
    """

    def __init__(
        self,
        seed: np.random.SeedSequence,
        observer: Pose3,
        others: Sequence[tuple[str, int, Pose3]] = (),
        ball: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        world_seed, vision_seed, localizer_seed = seed.spawn(3)
        self.world = World(FIELD, PARAMS, np.random.default_rng(world_seed))
        self.vision = VisionSensor(FIELD, VisionParams(), np.random.default_rng(vision_seed))
        self.agent = AgentId(TEAM, 1, "left")
        self.world.add_agent("left", 1)
        self.world.move_agent("left", 1, *observer)
        for side, unum, pose in others:
            self.world.add_agent(side, unum)
            self.world.move_agent(side, unum, *pose)
        self.world.set_ball(*ball)
        self.localizer = Localizer(FIELD, "left", seed=int(localizer_seed.generate_state(1)[0]))
        self.localizer.beam(*observer)
        self.trackers = {
            "kalman": WorldTracker(FIELD, self.agent),
            "finite_difference": WorldTracker(FIELD, self.agent, ball_filter=FiniteDifferenceBall(cycle_s=CYCLE_S)),
        }
        self.fd_players = FiniteDifferencePlayers(self.agent)
        #: what the scenario script varied (``speed_mps``, ``distance_m``), for per-group figures
        self.tags: dict[str, float] = {}
        self.cycle = 0
        self.score_from = WARMUP_CYCLES
        self.frames: list[Frame] = []
        self.changes: list[VelocityChange] = []
        #: per filter, the CPU time (ms) of each cycle's on_percept + world; and whether the cycle had vision
        self.update_ms: dict[str, list[float]] = {name: [] for name in FILTERS}
        self.vision_cycles: list[bool] = []

    # -- commands ------------------------------------------------------------------------------
    def trainer_ball(self, x: float, y: float, vx: float = 0.0, vy: float = 0.0, kind: str = "roll") -> None:
        """The trainer puts the ball at (x, y) on the ground with velocity (vx, vy), before the next perception."""
        self.world.set_ball(x, y, None, vx, vy, 0.0)
        self.changes.append(VelocityChange(self.cycle, kind, self.cycle, roll_out(self.world)))

    # -- the loop ----------------------------------------------------------------------------------
    def advance(
        self,
        cycles: int,
        control: Optional[Callable[["Run"], None]] = None,
        until: Optional[Callable[["Run"], bool]] = None,
    ) -> None:
        """Run ``cycles`` cycles (fewer if ``until(run)`` turns true after one); ``control(run)`` before each step."""
        for _ in range(cycles):
            self._cycle(control)
            if until is not None and until(self):
                return

    def _cycle(self, control: Optional[Callable[["Run"], None]]) -> None:
        c = self.cycle
        game = GameStateInfo("PlayOn", c * CYCLE_S)
        text = perception_text(
            self.world, self.vision, "left", 1, c, game, TEAM_NAMES, announce_identity=c == 0, cycle_s=CYCLE_S
        )
        percept = parse_perception(text, self.agent, cycle_s=CYCLE_S).percept
        estimate = self.localizer.update(percept)
        pose = (estimate.x, estimate.y, estimate.theta, estimate.cov)
        worlds = {}
        for name, tracker in self.trackers.items():
            t0 = time.thread_time()
            tracker.on_percept(percept, pose)
            worlds[name] = tracker.world(percept.cycle)
            self.update_ms[name].append((time.thread_time() - t0) * 1e3)
        self.vision_cycles.append(percept.vision is not None)
        fd_seen = self.fd_players.on_percept(percept, pose)
        if percept.vision is not None:
            self._record(percept, estimate, worlds, fd_seen)
        if control is not None:
            control(self)
        events = self.world.step(CYCLE_S)
        self.cycle += 1
        for event in events:
            if event.kind == "kick":
                self.changes.append(VelocityChange(c, "kick", self.cycle, roll_out(self.world)))

    def _record(self, percept: Percept, estimate: PoseEstimate, worlds: dict, fd_seen: list) -> None:
        c = percept.cycle
        scored = c >= self.score_from
        ball_seen = percept.vision.ball is not None
        b = self.world.ball
        ball, prediction = {}, {}
        for name, wm in worlds.items():
            ball[name] = None if wm.ball is None else np.array([wm.ball.x, wm.ball.y, wm.ball.vx, wm.ball.vy])
            prediction[name] = None
            if scored and ball_seen:
                p = self.trackers[name].prediction()
                prediction[name] = (p.stop_x, p.stop_y, p.cross_y if p.crosses_goal_line else math.nan)
        truth_players = {}
        for (side, unum), a in self.world.agents.items():
            if (side, unum) != ("left", 1):
                truth_players[(TEAM_NAMES[side], unum)] = np.array([a.x, a.y, a.vx, a.vy])
        kalman_players = {
            (p.team, p.unum): np.array([p.x, p.y, p.vx, p.vy]) for p in worlds["kalman"].players if p.age_s == 0.0
        }
        fd_players = {key: self.fd_players.tracks[key].state for key in fd_seen}
        me = self.world.agents[("left", 1)]
        self.frames.append(
            Frame(
                cycle=c,
                scored=scored,
                ball_seen=ball_seen,
                ball_truth=np.array([b.x, b.y, b.vx, b.vy]),
                ball=ball,
                prediction=prediction,
                players_truth=truth_players,
                players={"kalman": kalman_players, "finite_difference": fd_players},
                pose_error_m=math.hypot(estimate.x - me.x, estimate.y - me.y),
            )
        )


# --- scenario scripts ------------------------------------------------------------------------------

_OBSERVER: Pose3 = (-8.0, 0.0, 0.0)


def _in_view(observer: Pose3, points: np.ndarray, max_bearing: float, min_m: float, max_m: float) -> bool:
    """All points (n, 2) within ``max_bearing`` rad of the observer's heading and min_m..max_m away."""
    d = points - np.array(observer[:2])
    distance = np.hypot(d[:, 0], d[:, 1])
    bearing = np.abs((np.arctan2(d[:, 1], d[:, 0]) - observer[2] + np.pi) % (2.0 * np.pi) - np.pi)  # wrapped
    return bool(np.all(bearing <= max_bearing) and np.all(distance >= min_m) and np.all(distance <= max_m))


def _pick_roll(
    rng: np.random.Generator, speed: float, observer: Pose3 = _OBSERVER, max_bearing: float = math.radians(45.0)
) -> tuple[np.ndarray, float]:
    """A start point and heading (rad) whose straight roll at ``speed`` stays in view (retries with ``rng``)."""
    length = speed / PARAMS.ball_drag_per_s  # the roll's length without the friction, an upper bound
    along = np.linspace(0.0, 1.0, 12)[:, None]
    for _ in range(1000):
        bearing = observer[2] + rng.uniform(-0.6, 0.6)
        distance = rng.uniform(2.5, 5.0)
        start = np.array(observer[:2]) + distance * np.array([math.cos(bearing), math.sin(bearing)])
        heading = rng.uniform(-math.pi, math.pi)
        path = start + along * length * np.array([math.cos(heading), math.sin(heading)])
        if _in_view(observer, path, max_bearing, 1.5, 10.0):
            return start, heading
    raise RuntimeError(f"no roll at {speed} m/s stays in view")  # pragma: no cover - 1000 tries


def _until_nearly_still(run: Run) -> bool:
    return run.world.ball.speed < NEARLY_STILL_MPS


def still_runs(seed: np.random.SeedSequence, quick: bool) -> list[Run]:
    distances = (4.0,) if quick else (1.5, 3.0, 5.0, 8.0, 11.0, 13.0)
    rng = np.random.default_rng(seed.spawn(1)[0])
    runs = []
    for distance, run_seed in zip(distances, seed.spawn(len(distances))):
        bearing = rng.uniform(-0.8, 0.8)
        ball = (_OBSERVER[0] + distance * math.cos(bearing), _OBSERVER[1] + distance * math.sin(bearing))
        run = Run(run_seed, _OBSERVER, ball=ball)
        run.advance(WARMUP_CYCLES + (45 if quick else 75))
        runs.append(run)
    return runs


def rolling_runs(seed: np.random.SeedSequence, quick: bool) -> list[Run]:
    speeds = (2.0,) if quick else (1.0, 2.0, 4.0) * 4
    rng = np.random.default_rng(seed.spawn(1)[0])
    runs = []
    for speed, run_seed in zip(speeds, seed.spawn(len(speeds))):
        start, heading = _pick_roll(rng, speed)
        run = Run(run_seed, _OBSERVER, ball=tuple(start))
        run.tags["speed_mps"] = speed
        run.advance(WARMUP_CYCLES)
        run.trainer_ball(*start, speed * math.cos(heading), speed * math.sin(heading), kind="roll")
        run.advance(100 if quick else 250, until=_until_nearly_still)
        runs.append(run)
    return runs


def kick_runs(seed: np.random.SeedSequence, quick: bool) -> list[Run]:
    """Teammate #2's kicks of a ball at rest, then the trainer's deflections of a rolling ball."""
    kick_speeds = (4.0,) if quick else (2.0, 4.0, 6.0) * 3
    deflections = () if quick else ((2.5, 2.0), (3.0, 1.5), (2.0, 3.0), (3.5, 2.5))  # (before, after), m/s
    rng = np.random.default_rng(seed.spawn(1)[0])
    run_seeds = seed.spawn(len(kick_speeds) + len(deflections))
    runs = []
    for speed, run_seed in zip(kick_speeds, run_seeds):
        ball, heading = _pick_roll(rng, speed)
        kicker = (ball[0] - 0.2 * math.cos(heading), ball[1] - 0.2 * math.sin(heading), heading)
        run = Run(run_seed, _OBSERVER, others=[("left", 2, kicker)], ball=tuple(ball))
        run.advance(WARMUP_CYCLES)
        if not run.world.command_kick("left", 2, speed, 0.0):
            raise RuntimeError("the kicker cannot reach the ball")  # pragma: no cover - placed in reach
        run.advance(60 if quick else 150, until=lambda r: bool(r.changes) and _until_nearly_still(r))
        runs.append(run)
    for (before, after), run_seed in zip(deflections, run_seeds[len(kick_speeds):]):
        start, heading = _pick_roll(rng, before)
        run = Run(run_seed, _OBSERVER, ball=tuple(start))
        run.advance(WARMUP_CYCLES)
        run.trainer_ball(*start, before * math.cos(heading), before * math.sin(heading), kind="roll")
        run.advance(40)
        turn = rng.choice([-1.0, 1.0]) * rng.uniform(math.radians(60.0), math.radians(120.0))
        b = run.world.ball
        new_heading = math.atan2(b.vy, b.vx) + turn
        run.trainer_ball(b.x, b.y, after * math.cos(new_heading), after * math.sin(new_heading), kind="deflect")
        run.advance(150, until=_until_nearly_still)
        runs.append(run)
    return runs


def shot_runs(seed: np.random.SeedSequence, quick: bool) -> list[Run]:
    """Shots at our goal past the goalkeeper (the observer, 0.7 m in front of the goal's centre)."""
    distances = (8.0,) if quick else (5.0, 8.0, 12.0) * 4
    goal_x = FIELD.own_goal_x
    goalie: Pose3 = (goal_x + 0.7, 0.0, 0.0)
    rng = np.random.default_rng(seed.spawn(1)[0])
    runs = []
    for distance, run_seed in zip(distances, seed.spawn(len(distances))):
        # Aim 0.35-0.85 m off the centre (the goalie's feet are not in the way), coming from that side.
        side = rng.choice([-1.0, 1.0])
        target_y = side * rng.uniform(0.35, 0.85)
        approach = side * rng.uniform(math.radians(5.0), math.radians(30.0))
        start = (goal_x + distance * math.cos(approach), target_y + distance * math.sin(approach))
        speed = rng.uniform(1.0, 2.5) + PARAMS.ball_drag_per_s * distance
        run = Run(run_seed, goalie, ball=start)
        run.tags["distance_m"] = distance
        run.advance(WARMUP_CYCLES)
        run.trainer_ball(*start, -speed * math.cos(approach), -speed * math.sin(approach), kind="shot")
        run.advance(200, until=lambda r: r.world.ball.x < goal_x - 0.1)
        runs.append(run)
    return runs


def _look_away_runs(
    seed: np.random.SeedSequence, quick: bool, away_cycles: int,
    reports: Optional[Callable[[np.random.Generator], Callable[[Run], None]]] = None,
) -> list[Run]:
    """A rolling ball while the observer looks away (neck pan 110 deg) for ``away_cycles``, and back.

    ``reports``: makes the controller that runs while it looks away (given the scenario's generator).
    """
    count = 1 if quick else 4
    rng = np.random.default_rng(seed.spawn(1)[0])
    away = math.radians(110.0)
    runs = []
    for run_seed in seed.spawn(count):
        speed = rng.uniform(1.5, 2.0)
        start, heading = _pick_roll(rng, speed, max_bearing=math.radians(40.0))
        run = Run(run_seed, _OBSERVER, ball=tuple(start))
        # Rolling from the first cycle: the warm-up covers the start, the scored part is losing and finding it.
        run.trainer_ball(*start, speed * math.cos(heading), speed * math.sin(heading), kind="roll")
        run.advance(WARMUP_CYCLES + 10)
        run.world.command_head("left", 1, away, 0.0)
        run.advance(away_cycles, control=reports(rng) if reports is not None else None)
        run.world.command_head("left", 1, 0.0, 0.0)
        run.advance(60 if quick else 120, until=_until_nearly_still)
        runs.append(run)
    return runs


def unseen_runs(seed: np.random.SeedSequence, quick: bool) -> list[Run]:
    """A rolling ball while the observer looks away for 1.2 s."""
    return _look_away_runs(seed, quick, 60)


def _teammate_reports(rng: np.random.Generator) -> Callable[[Run], None]:
    """A controller: every HEARD_EVERY_CYCLES a teammate reports the ball of the cycle before; the trainer
    deflects the ball HEARD_DEFLECT_AFTER cycles in (module docstring)."""
    last: list[np.ndarray] = []
    calls = [0]

    def control(run: Run) -> None:
        calls[0] += 1
        if calls[0] == HEARD_DEFLECT_AFTER:
            b = run.world.ball
            turn = rng.choice([-1.0, 1.0]) * rng.uniform(math.radians(60.0), math.radians(120.0))
            heading, speed = math.atan2(b.vy, b.vx) + turn, rng.uniform(3.0, 6.0)
            run.trainer_ball(b.x, b.y, speed * math.cos(heading), speed * math.sin(heading), kind="deflect")
        if last and run.cycle % HEARD_EVERY_CYCLES == 0:
            x, y = last[-1] + rng.normal(0.0, HEARD_SD_M, 2)
            for tracker in run.trackers.values():
                tracker.on_report(2, CYCLE_S, ball_xy=(float(x), float(y)))
        last[:] = [np.array([run.world.ball.x, run.world.ball.y])]

    return control


def heard_runs(seed: np.random.SeedSequence, quick: bool) -> list[Run]:
    """A rolling ball while the observer looks away for 2 s, and a teammate reports it (module docstring)."""
    return _look_away_runs(seed, quick, 100, _teammate_reports)


def _walk_to_waypoints(rng: np.random.Generator, lanes: dict[int, tuple[float, float]]) -> Callable[[Run], None]:
    """A controller: each opponent walks to random waypoints of its lane (x -2.5..5, y in its lane)."""
    waypoints: dict[int, np.ndarray] = {}
    speeds: dict[int, float] = {}

    def new_waypoint(unum: int) -> None:
        low, high = lanes[unum]
        waypoints[unum] = np.array([rng.uniform(-2.5, 5.0), rng.uniform(low, high)])
        speeds[unum] = rng.uniform(0.2, 0.6)

    def control(run: Run) -> None:
        for unum in lanes:
            a = run.world.agents[("right", unum)]
            if unum not in waypoints or math.hypot(*(waypoints[unum] - (a.x, a.y))) < 0.3:
                new_waypoint(unum)
            dx, dy = waypoints[unum] - (a.x, a.y)
            error = wrap_angle(math.atan2(dy, dx) - a.theta)
            forward = speeds[unum] if abs(error) < 0.6 else 0.1
            run.world.command_walk("right", unum, forward, 0.0, max(-1.5, min(1.5, 2.0 * error)))

    return control


def opponents_runs(seed: np.random.SeedSequence, quick: bool) -> list[Run]:
    count = 2 if quick else 6
    rng = np.random.default_rng(seed.spawn(1)[0])
    lane_edges = np.linspace(-3.5, 3.5, count + 1)
    lanes = {u + 1: (lane_edges[u] + 0.25, lane_edges[u + 1] - 0.25) for u in range(count)}
    others = [
        ("right", u, (rng.uniform(-2.0, 4.0), float(np.mean(lane)), rng.uniform(-math.pi, math.pi)))
        for u, lane in lanes.items()
    ]
    run = Run(seed.spawn(1)[0], (-6.0, 0.0, 0.0), others=others, ball=(-10.0, 6.0))
    run.advance(WARMUP_CYCLES + (100 if quick else 750), control=_walk_to_waypoints(rng, lanes))
    return [run]


SCRIPTS: dict[str, Callable[[np.random.SeedSequence, bool], list[Run]]] = {
    "still": still_runs,
    "rolling": rolling_runs,
    "kick": kick_runs,
    "shot": shot_runs,
    "unseen": unseen_runs,
    "heard": heard_runs,
    "opponents": opponents_runs,
}


# --- figures ---------------------------------------------------------------------------------------


def _rms(values: Sequence[float]) -> Optional[float]:
    return float(np.sqrt(np.mean(np.square(values)))) if len(values) else None


def _round(value: Optional[float], digits: int = 4) -> Optional[float]:
    return None if value is None else round(float(value), digits)


def _latest_change(run: Run, cycle: int) -> Optional[VelocityChange]:
    before = [c for c in run.changes if c.cycle < cycle]
    return before[-1] if before else None


@dataclass
class _BallSamples:
    """Error samples of one filter over runs (m, m/s)."""

    position: list[float] = field(default_factory=list)
    velocity: list[float] = field(default_factory=list)
    velocity_every_frame: list[float] = field(default_factory=list)  # the first frames after a change too
    stop: list[float] = field(default_factory=list)
    unseen: list[float] = field(default_factory=list)
    unseen_velocity: list[float] = field(default_factory=list)
    after_change: list[tuple[str, float]] = field(default_factory=list)  # (kind, velocity error) at the KICK_FRAME
    crossing: list[float] = field(default_factory=list)
    leads: list[float] = field(default_factory=list)

    def add_run(self, run: Run, name: str, change_kinds: tuple[str, ...] = ("kick", "deflect")) -> None:
        seen = [f for f in run.frames if f.scored and f.ball_seen]
        every_seen = [f for f in run.frames if f.ball_seen]
        for f in seen:
            est = f.ball[name]
            self.position.append(float(np.hypot(*(est[:2] - f.ball_truth[:2]))))
            self.velocity_every_frame.append(float(np.hypot(*(est[2:] - f.ball_truth[2:]))))
            change = _latest_change(run, f.cycle)
            if change is None:
                stop_truth = f.ball_truth[:2]  # no change yet: the ball lies where it is
            else:
                shown = sum(1 for g in every_seen if change.cycle < g.cycle <= f.cycle)
                if shown < KICK_FRAME:
                    continue  # no filter can know the new velocity yet
                stop_truth = change.stop
            self.velocity.append(float(np.hypot(*(est[2:] - f.ball_truth[2:]))))
            self.stop.append(float(np.hypot(*(np.array(f.prediction[name][:2]) - stop_truth))))
        for f in run.frames:
            if f.scored and not f.ball_seen and f.ball[name] is not None:
                self.unseen.append(float(np.hypot(*(f.ball[name][:2] - f.ball_truth[:2]))))
                self.unseen_velocity.append(float(np.hypot(*(f.ball[name][2:] - f.ball_truth[2:]))))
        for change in run.changes:
            if change.kind not in change_kinds:
                continue
            following = [f for f in every_seen if f.cycle > change.cycle]
            if len(following) >= KICK_FRAME:
                f = following[KICK_FRAME - 1]
                if f.scored and _latest_change(run, f.cycle) is change:
                    error = float(np.hypot(*(f.ball[name][2:] - f.ball_truth[2:])))
                    self.after_change.append((change.kind, error))

    def add_shot(self, run: Run, name: str) -> None:
        """The crossing error at the frame CROSSING_LEAD_S before arrival, and the lead of a lasting good prediction."""
        self.add_run(run, name)
        change = next(c for c in run.changes if c.kind == "shot")
        arrival = change.goal_crossing(FIELD.own_goal_x)
        if arrival is None:
            raise RuntimeError("a shot that does not reach the goal line")  # pragma: no cover - speed set to reach
        t_arrival, y_true = arrival
        frames = [f for f in run.frames if f.ball_seen and f.cycle > change.cycle and f.cycle * CYCLE_S < t_arrival]
        errors = []
        for f in frames:
            cross_y = f.prediction[name][2]
            errors.append(FIELD.goal_width if math.isnan(cross_y) else abs(cross_y - y_true))
        lead_frames = [e for f, e in zip(frames, errors) if t_arrival - f.cycle * CYCLE_S >= CROSSING_LEAD_S]
        self.crossing.append(lead_frames[-1] if lead_frames else FIELD.goal_width)
        lead = 0.0
        for f, e in reversed(list(zip(frames, errors))):
            if e > CROSSING_TOLERANCE_M:
                break
            lead = t_arrival - f.cycle * CYCLE_S
        self.leads.append(lead)


def _player_errors(runs: list[Run], name: str) -> tuple[list[float], list[float]]:
    position, velocity = [], []
    for run in runs:
        for f in run.frames:
            if not f.scored:
                continue
            for key, est in f.players[name].items():
                truth = f.players_truth[key]
                position.append(float(np.hypot(*(est[:2] - truth[:2]))))
                velocity.append(float(np.hypot(*(est[2:] - truth[2:]))))
    return position, velocity


def scenario_figures(scenario: str, runs: list[Run], name: str) -> dict:
    """The figures (module docstring) of one scenario's runs for filter ``name``."""
    out: dict = dict.fromkeys(FIGURES)
    if scenario == "opponents":
        position, velocity = _player_errors(runs, name)
        out.update(rmse_m=_round(_rms(position)), velocity_rmse_mps=_round(_rms(velocity)), frames=len(position))
        return out
    samples = _BallSamples()
    for run in runs:
        if scenario == "shot":
            samples.add_shot(run, name)
        else:
            samples.add_run(run, name)
    out["rmse_m"] = _round(_rms(samples.position))
    out["velocity_rmse_mps"] = _round(_rms(samples.velocity))
    out["velocity_rmse_every_frame_mps"] = _round(_rms(samples.velocity_every_frame))
    out["frames"] = len(samples.position)
    if scenario == "kick":
        out["velocity_rmse_mps"] = _round(_rms([e for _, e in samples.after_change]))
        out["velocity_rmse_from_kick_frame_mps"] = _round(_rms(samples.velocity))
        out["kicks"] = len(samples.after_change)
        out["velocity_rmse_by_kind_mps"] = {
            kind: _round(_rms([e for k, e in samples.after_change if k == kind])) for kind in ("kick", "deflect")
        }
    if scenario != "shot":
        out["stop_point_error_m"] = _round(_rms(samples.stop))
    else:
        out["goal_crossing_error_m"] = _round(_rms(samples.crossing))
        out["goal_crossing_lead_s"] = _round(min(samples.leads), 3)
    if scenario in ("unseen", "heard"):
        out["rmse_unseen_m"] = _round(_rms(samples.unseen))
        out["velocity_rmse_unseen_mps"] = _round(_rms(samples.unseen_velocity))
        out["frames_unseen"] = len(samples.unseen)
    return out


def _details(scenario: str, runs: list[Run], name: str) -> Optional[dict]:
    """Per-speed (rolling) and per-distance (shot) figures."""
    key = {"rolling": "speed_mps", "shot": "distance_m"}.get(scenario)
    if key is None:
        return None
    groups: dict[str, list[Run]] = {}
    for run in runs:
        groups.setdefault(f"{run.tags[key]:g}", []).append(run)
    return {f"by_{key}": {k: scenario_figures(scenario, v, name) for k, v in groups.items()}}


def _median(values: Sequence[float]) -> Optional[float]:
    return float(np.median(values)) if len(values) else None


def _timing(runs: list[Run], name: str) -> dict:
    times = np.concatenate([r.update_ms[name] for r in runs])
    vision = np.concatenate([np.array(r.vision_cycles, dtype=bool) for r in runs])
    return {"all": _round(_median(times)), "vision": _round(_median(times[vision]))}


def _timing_run(seed: np.random.SeedSequence, quick: bool) -> Run:
    """An observer at the back with 10 teammates and 11 opponents in view, standing, and the ball."""
    xs = np.linspace(-8.0, 6.0, 7)
    others = []
    for i in range(21):
        x = float(xs[i % 7])
        y = ((i // 7) - 1) * 0.5 * (x + 12.0) * math.tan(math.radians(35.0))
        side, unum = ("left", i + 2) if i < 10 else ("right", i - 9)
        others.append((side, unum, (x, y, math.pi if side == "right" else 0.0)))
    run = Run(seed, (-12.0, 0.0, 0.0), others=others, ball=(-6.0, 0.5))
    run.advance(WARMUP_CYCLES + (30 if quick else 150))
    return run


def _targets(scenarios: dict, baseline: dict, update_22: dict) -> dict:
    """Issue 5's targets against the Kalman figures (``worst``: over the ball scenarios)."""
    ball_scenarios = ("still", "rolling", "kick", "shot", "unseen", "heard")
    rmse = max(scenarios[s]["rmse_m"] for s in ball_scenarios)
    stop = max(scenarios[s]["stop_point_error_m"] for s in ball_scenarios if s != "shot")
    kick = scenarios["kick"]["velocity_rmse_mps"]
    crossing = scenarios["shot"]["goal_crossing_error_m"]
    lead = scenarios["shot"]["goal_crossing_lead_s"]
    better = {s: scenarios[s]["velocity_rmse_mps"] < baseline[s]["velocity_rmse_mps"] for s in SCENARIOS}
    return {
        "ball_rmse_m": {"target": TARGET_BALL_RMSE_M, "worst": rmse, "met": rmse <= TARGET_BALL_RMSE_M},
        "kick_velocity_error_mps": {"target": TARGET_KICK_VELOCITY_MPS, "value": kick,
                                    "met": kick <= TARGET_KICK_VELOCITY_MPS},
        "stop_point_error_m": {"target": TARGET_STOP_POINT_M, "worst": stop, "met": stop <= TARGET_STOP_POINT_M},
        "goal_crossing": {
            "target_error_m": CROSSING_TOLERANCE_M, "target_lead_s": CROSSING_LEAD_S,
            "error_m": crossing, "lead_s": lead,
            "met": crossing <= CROSSING_TOLERANCE_M and lead >= CROSSING_LEAD_S,
        },
        "velocity_better_than_baseline": {"scenarios": better, "met": all(better.values())},
        "update_ms_22_players": {"target_ms": TARGET_UPDATE_22_MS, "vision_ms": update_22["vision"],
                                 "met": update_22["vision"] <= TARGET_UPDATE_22_MS},
    }


def run(argv: Sequence[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="apollo3d bench tracking", description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object (the default)")
    parser.add_argument("--seed", type=int, default=2013)
    parser.add_argument("--quick", action="store_true", help="one short run per scenario (for tests)")
    args = parser.parse_args(argv)

    seeds = dict(zip(SCENARIOS + ("timing",), np.random.SeedSequence(args.seed).spawn(len(SCENARIOS) + 1)))
    started = time.perf_counter()
    runs = {scenario: SCRIPTS[scenario](seeds[scenario], args.quick) for scenario in SCENARIOS}
    timing_run = _timing_run(seeds["timing"], args.quick)

    figures = {name: {} for name in FILTERS}
    for scenario in SCENARIOS:
        for name in FILTERS:
            entry = scenario_figures(scenario, runs[scenario], name)
            details = _details(scenario, runs[scenario], name)
            if details:
                entry.update(details)
            figures[name][scenario] = entry
        poses = [f.pose_error_m for r in runs[scenario] for f in r.frames if f.scored]
        figures["kalman"][scenario]["pose_rmse_m"] = _round(_rms(poses))
        figures["kalman"][scenario]["runs"] = len(runs[scenario])
    all_runs = [r for scenario in SCENARIOS for r in runs[scenario]]
    timings = {name: _timing(all_runs, name) for name in FILTERS}
    timing_22 = _timing([timing_run], "kalman")
    result = {
        "seed": args.seed,
        "quick": args.quick,
        "scenarios": figures["kalman"],
        "update_ms": timings["kalman"]["all"],
        "update_ms_vision": timings["kalman"]["vision"],
        "update_ms_22_players": timing_22,
        "baselines": {
            "finite_difference": {
                "scenarios": figures["finite_difference"],
                "update_ms": timings["finite_difference"]["all"],
                "update_ms_vision": timings["finite_difference"]["vision"],
            }
        },
        "targets": _targets(figures["kalman"], figures["finite_difference"], timing_22),
        "elapsed_s": round(time.perf_counter() - started, 2),
    }
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    run()
