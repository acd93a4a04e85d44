"""One agent's CPU per cycle: its cores in process on a seeded 11-v-11 embedded world.

    apollo3d bench agent --json [--seed S] [--cycles N] [--side left|right] [--unum U]
                         [--profile voting] [--particles 1000]
    python -m bench.agent --json

What one agent costs its process each 0.02 s cycle, stage by stage, with the
accuracy of the same run beside it, so that speed is never bought with
accuracy unseen.

The world
---------
The embedded server's pure core in process (no sockets, no Zenoh): a
:class:`~services.simulator.world.World`, its
:class:`~services.simulator.vision.VisionSensor` (SimSpark's restricted
vision and noise) and :class:`~services.simulator.referee.Referee`, seeded
from ``--seed``. Both teams of 11 stand at their formations' slots for the
ball at the centre (each player jittered by 0.3 m), the left team kicks off,
and the game plays on. The 21 other agents play on perfect perception
(:mod:`bench.inprocess`) with the coordinator's own
:class:`~services.coordinator.tactics.Tactician` and the team channel as in
``bench scenarios`` (the server's say/hear rules,
:class:`~services.channel_emulator.rules.ChannelRules`). Their cost is not
measured.

The agent under test
--------------------
(``--side``, ``--unum``; default the left team's #7) runs what its process
runs in a game, in the services' order, each stage timed with
``time.thread_time`` (CPU of this thread, ms):

``messaging``
    the team channel: every ``Hear`` the server delivers decoded from the
    wire (msgpack, as it crosses from the channel to the agent's process),
    :meth:`TeamChannelAgent.on_hear`, and in its turn
    :meth:`TeamChannelAgent.compose`, the ``Say`` encoded for the wire and
    :meth:`Tactician.remember_sent`.
``parse``
    :func:`~services.agent_io.simspark_percept.parse_perception` of the
    server's perception text (bytes).
``localizer_motion`` / ``localizer_vision_frame``
    :meth:`Localizer.update` and the ``Pose`` the service publishes; the
    first over cycles without vision, the second per vision frame (every
    third cycle).
``tracker``
    :meth:`WorldTracker.on_percept`, the teammates' reports fused as the
    tracker service fuses them, and :meth:`WorldTracker.world`.
``coordinator``
    :meth:`Tactician.step` (vote, roles, behaviour).

``cpu_ms_per_cycle`` is the sum of the stages of each cycle: ``mean``,
``p50``, ``p99`` (and ``max``). ``stages.<name>.{mean, p99}`` per cycle (the
vision stage per vision frame). The agent's action is applied to the world
(walk, kick, head, get-up; beams when the referee allows them, and told to
its localizer as the service does), so it plays as it would in a game.

Before the first cycle the compiled kernels are loaded and the objects alive
then are frozen out of the garbage collector's full passes, as the services
do when they start (:func:`shared.service.run_services`).

Accuracy over the cycles from ``WARMUP_CYCLES`` on: ``localization.rmse_m``
(ground position) and ``heading_rmse_deg`` against the body's true pose;
``ball.rmse_m`` the tracked ball against the true ball (team frame), over the
cycles on which the agent has a ball estimate. Everything but the timings is
a function of the arguments: the same seed gives the same accuracy figures.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import platform
import sys
import time
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from bench.inprocess import CYCLE_S, TEAM_NAMES, agent_id, apply_action, in_frame, perfect_view
from services.agent_io.simspark_percept import parse_perception
from services.channel_emulator.rules import ChannelRules, Listener, Utterance
from services.coordinator.formation import FormationSelector, make_formation
from services.coordinator.tactics import Profile, TacticsParams, Tactician, is_fallen
from services.coordinator.team_channel import TeamChannelAgent
from services.localizer import kernels
from services.localizer.particle_filter import Localizer, LocalizerParams
from services.simulator.perception import GameStateInfo, perception_text
from services.simulator.referee import Referee
from services.simulator.vision import VisionParams, VisionSensor
from services.simulator.world import World, WorldParams
from shared.field import SIMSPARK_FIELD, wrap_angle
from shared.schemas import Hear, Pose, Say, decode
from shared.team_message import Role
from shared.turn_taking import TurnSchedule
from services.tracker.world_tracker import WorldTracker

__all__ = ["run", "run_benchmark", "STAGES"]

STAGES = ("parse", "localizer_motion", "localizer_vision_frame", "tracker", "coordinator", "messaging")
PLAYERS = 11
#: sd of the players' start around their formation slots (m)
JITTER_M = 0.3
#: cycles not scored for accuracy at the start (the localizer and the tracks settle)
WARMUP_CYCLES = 50
#: the tracker service's rule for teammates' ball reports: only when its own sighting is older (s)
BALL_REPORTS_AFTER_S = 0.1


@dataclass
class _Other:
    """One of the 21 agents on perfect perception (not measured)."""

    side: str
    unum: int
    tactician: Tactician
    channel: TeamChannelAgent


def _place_team(world: World, side: str, params: TacticsParams, rng: np.random.Generator) -> None:
    """``side``'s players at their formation slots for the ball at the centre, jittered, facing it."""
    field = SIMSPARK_FIELD
    team_field = field.in_team_frame(side)
    kind = FormationSelector(team_field, params.formation).update((0.0, 0.0))
    targets = make_formation(kind, (0.0, 0.0), team_field, PLAYERS, params.formation).targets
    for unum in range(1, PLAYERS + 1):
        tx, ty = targets[unum - 1]
        if unum != 1:
            tx, ty = tx + rng.normal(0.0, JITTER_M), ty + rng.normal(0.0, JITTER_M)
        tx = min(tx, -0.2)  # a kick-off: everyone in its own half
        gx, gy = in_frame(side, tx, ty)
        world.add_agent(side, unum)
        world.move_agent(side, unum, gx, gy, math.atan2(-gy, -gx))


def _percentile(values: Sequence[float], q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q)) if len(values) else 0.0


def _summary(values: Sequence[float]) -> dict[str, float]:
    if not len(values):
        return {"mean": 0.0, "p99": 0.0}
    return {"mean": round(float(np.mean(values)), 4), "p99": round(_percentile(values, 99), 4)}


class _AgentUnderTest:
    """The measured agent: its parser, localizer, tracker, tactician and team channel (module docstring)."""

    def __init__(self, side: str, unum: int, profile: Profile, params: TacticsParams, particles: int,
                 seed: int) -> None:
        self.id = agent_id(side, unum)
        field = SIMSPARK_FIELD
        team_field = field.in_team_frame(side)
        self.localizer = Localizer(field, side, params=LocalizerParams(n_particles=particles), seed=seed)
        self.tracker = WorldTracker(field, self.id)
        self.tactician = Tactician(self.id, team_field, PLAYERS, profile, params)
        self.channel = TeamChannelAgent(team_field, self.id, TurnSchedule(PLAYERS))
        self.reports: list = []
        self.times: dict[str, list[float]] = {name: [] for name in STAGES}
        self.cycle_ms: list[float] = []
        self.said = 0

    def cycle(self, text: bytes, heard_wire: list[bytes]) -> tuple[Any, Pose, Any, Any, str | None]:
        """One cycle of the agent: (percept, pose, world model, decision, the text said or None)."""
        clock = time.thread_time
        t0 = clock()
        for payload in heard_wire:
            report = self.channel.on_hear(decode(payload, Hear))
            if report is not None:
                self.reports.append(report)
        t1 = clock()
        percept = parse_perception(text, self.id, cycle_s=CYCLE_S).percept
        t2 = clock()
        est = self.localizer.update(percept)
        pose = Pose(self.id, percept.cycle, float(est.x), float(est.y), float(est.theta),
                    cov=tuple(float(v) for v in np.asarray(est.cov).ravel()), confidence=float(est.confidence),
                    tilt=est.tilt)
        t3 = clock()
        self.tracker.on_percept(percept, pose)
        self._fuse_reports(percept.cycle)
        model = self.tracker.world(percept.cycle)
        t4 = clock()
        decision = self.tactician.step(percept, pose, model, self.channel.latest().values())
        t5 = clock()
        said = self._speak(percept, pose, model, decision)
        t6 = clock()
        stage_ms = {
            "messaging": (t1 - t0 + t6 - t5) * 1e3,
            "parse": (t2 - t1) * 1e3,
            "localizer_vision_frame" if percept.vision is not None else "localizer_motion": (t3 - t2) * 1e3,
            "tracker": (t4 - t3) * 1e3,
            "coordinator": (t5 - t4) * 1e3,
        }
        for name, ms in stage_ms.items():
            self.times[name].append(ms)
        self.cycle_ms.append((t6 - t0) * 1e3)
        return percept, pose, model, decision, said

    def _fuse_reports(self, cycle: int) -> None:
        """As :meth:`TrackerService._fuse_reports`: positions always, the ball only when ours is old."""
        reports, self.reports = self.reports, []
        want_ball = getattr(self.tracker.ball, "vision_age_s", float("inf")) > BALL_REPORTS_AFTER_S
        for r in reports:
            age = r.age_s + max(0, cycle - r.cycle) * CYCLE_S
            self.tracker.on_report(r.sender, age, self_xy=r.position,
                                   self_sd_m=0.05 if r.position_confident else 0.5,
                                   ball_xy=r.ball if (r.sees_ball and want_ball) else None)

    def _speak(self, percept, pose: Pose, model, decision) -> str | None:
        """As the coordinator service speaks: in its turn, the Say encoded for the wire."""
        channel = self.channel
        if not channel.schedule.may_speak(self.id.unum, percept.cycle):
            return None
        roles = list(decision.proposal) + [Role.UNKNOWN] * (channel.schedule.players - len(decision.proposal))
        vote = decision.vote
        ball = model.ball
        text = channel.compose(percept.cycle, (pose.x, pose.y, pose.theta, pose.confidence),
                               (ball.x, ball.y) if ball is not None else None,
                               bool(ball is not None and ball.seen),
                               is_fallen(percept, self.tactician.params.behaviour, pose), roles,
                               vote.hero if vote is not None else None, vote.weight if vote is not None else 0.0)
        if text is None:
            return None
        Say(self.id, percept.cycle, text).encode()
        self.tactician.remember_sent(channel.decode_sent(text), percept.cycle)
        self.said += 1
        return text


def _other_step(world: World, ag: _Other, cycle: int, play_mode: str, heard: list[Hear],
                utterances: list[Utterance], beam_allowed: bool) -> None:
    """One unmeasured agent's cycle on perfect perception: hear, decide, act, say in its turn."""
    a = world.agents[(ag.side, ag.unum)]
    percept, pose, model = perfect_view(world, a, cycle, play_mode)
    for hear in heard:
        ag.channel.on_hear(hear)
    decision = ag.tactician.step(percept, pose, model, ag.channel.latest().values())
    _act(world, a.side, a.unum, decision.action, beam_allowed)
    roles = list(decision.proposal) + [Role.UNKNOWN] * (ag.channel.schedule.players - len(decision.proposal))
    vote = decision.vote
    ball = model.ball
    text = ag.channel.compose(cycle, (pose.x, pose.y, pose.theta, pose.confidence), (ball.x, ball.y), True,
                              is_fallen(percept, ag.tactician.params.behaviour), roles,
                              vote.hero if vote is not None else None, vote.weight if vote is not None else 0.0)
    if text is not None:
        utterances.append(Utterance(TEAM_NAMES[ag.side], ag.unum, text, (a.x, a.y)))
        ag.tactician.remember_sent(ag.channel.decode_sent(text), cycle)


def _act(world: World, side: str, unum: int, action, beam_allowed: bool) -> bool:
    """Apply ``action`` as the server would; True when a beam was carried out."""
    a = world.agents[(side, unum)]
    apply_action(world, a, action)
    if action.head is not None:
        world.command_head(side, unum, *action.head)
    if action.beam is not None and beam_allowed:
        world.beam(side, unum, *action.beam)
        return True
    return False


def run_benchmark(seed: int = 0, cycles: int = 1500, side: str = "left", unum: int = 7,
                  profile: str = "voting", particles: int = 1000) -> dict[str, Any]:
    """The benchmark's result (module docstring) without printing it."""
    t_start = time.perf_counter()
    kernels.warm_up()  # as the localizer service does before its first percept
    world_seed, vision_seed, place_seed, filter_seed = np.random.SeedSequence(seed).spawn(4)
    field = SIMSPARK_FIELD
    params = TacticsParams()
    world = World(field, WorldParams(), np.random.default_rng(world_seed))
    vision = VisionSensor(field, VisionParams(), np.random.default_rng(vision_seed), TEAM_NAMES)
    referee = Referee(field, world)
    place_rng = np.random.default_rng(place_seed)
    for s in ("left", "right"):
        _place_team(world, s, params, place_rng)
    referee.kick_off("left")
    prof = Profile(profile)
    me = _AgentUnderTest(side, unum, prof, params, particles, int(filter_seed.generate_state(1)[0]))
    me.localizer.beam(*world.agents[(side, unum)].team_pose())
    others = [
        _Other(s, u, Tactician(agent_id(s, u), field.in_team_frame(s), PLAYERS, prof, params),
               TeamChannelAgent(field.in_team_frame(s), agent_id(s, u), TurnSchedule(PLAYERS)))
        for s in ("left", "right") for u in range(1, PLAYERS + 1) if (s, u) != (side, unum)
    ]
    rules = ChannelRules()
    # as the services do once started (shared.service.run_services): what lives for the whole run is
    # kept out of the collector's full passes
    gc.collect()
    gc.freeze()
    listeners = [Listener(TEAM_NAMES[s], u, s) for s in ("left", "right") for u in range(1, PLAYERS + 1)]
    pending: dict[tuple[str, int], list[Hear]] = {}
    pose_err, heading_err, ball_err = [], [], []
    vision_frames = 0
    for cycle in range(cycles):
        game = GameStateInfo(referee.play_mode, referee.game_time_s, referee.score["left"], referee.score["right"])
        beam_allowed = referee.beam_allowed()
        truth = world.agents[(side, unum)].team_pose()
        ball_truth = in_frame(side, world.ball.x, world.ball.y)
        text = perception_text(world, vision, side, unum, cycle, game, TEAM_NAMES,
                               announce_identity=cycle == 0, cycle_s=CYCLE_S)
        heard_wire = [h.encode() for h in pending.pop((TEAM_NAMES[side], unum), [])]
        percept, pose, model, decision, said = me.cycle(text.encode("ascii"), heard_wire)
        vision_frames += percept.vision is not None
        if cycle >= WARMUP_CYCLES:
            pose_err.append(math.hypot(pose.x - truth[0], pose.y - truth[1]))
            heading_err.append(wrap_angle(pose.theta - truth[2]))
            if model.ball is not None:
                ball_err.append(math.hypot(model.ball.x - ball_truth[0], model.ball.y - ball_truth[1]))
        utterances: list[Utterance] = []
        if said is not None:
            a = world.agents[(side, unum)]
            utterances.append(Utterance(TEAM_NAMES[side], unum, said, (a.x, a.y)))
        if _act(world, side, unum, decision.action, beam_allowed):
            me.localizer.beam(*decision.action.beam)
        for ag in others:
            heard = pending.pop((TEAM_NAMES[ag.side], ag.unum), [])
            _other_step(world, ag, cycle, game.play_mode, heard, utterances, beam_allowed)
        positions = [Listener(ls.team, ls.unum, ls.side, (world.agents[(ls.side, ls.unum)].x,
                                                          world.agents[(ls.side, ls.unum)].y)) for ls in listeners]
        outcome = rules.step(cycle, utterances, positions)
        for d in outcome.deliveries:
            team, u = d.listener
            s = "left" if team == TEAM_NAMES["left"] else "right"
            pending.setdefault(d.listener, []).append(
                Hear(agent_id(s, u), outcome.delivery_cycle, d.team, outcome.delivery_cycle * CYCLE_S, d.is_self,
                     d.direction_deg, d.message, d.speaker if not d.is_self else None))
        events = world.step(CYCLE_S)
        referee.step(CYCLE_S, events)

    gc.unfreeze()
    cpu = me.cycle_ms
    result = {
        "cpu_ms_per_cycle": {
            "mean": round(float(np.mean(cpu)), 4),
            "p50": round(_percentile(cpu, 50), 4),
            "p99": round(_percentile(cpu, 99), 4),
            "max": round(float(np.max(cpu)), 4),
        },
        "stages": {name: _summary(me.times[name]) for name in STAGES},
        "localization": {
            "rmse_m": round(math.sqrt(float(np.mean(np.square(pose_err)))), 5) if pose_err else None,
            "heading_rmse_deg": round(math.degrees(math.sqrt(float(np.mean(np.square(heading_err))))), 4)
            if heading_err else None,
            "max_m": round(float(np.max(pose_err)), 4) if pose_err else None,
        },
        "ball": {
            "rmse_m": round(math.sqrt(float(np.mean(np.square(ball_err)))), 4) if ball_err else None,
            "cycles": len(ball_err),
        },
        "benchmark": "agent",
        "seed": seed,
        "cycles": cycles,
        "vision_frames": vision_frames,
        "warmup_cycles": WARMUP_CYCLES,
        "agent": {"side": side, "unum": unum},
        "profile": profile,
        "particles": particles,
        "said": me.said,
        "score": dict(referee.score),
        "play_mode": referee.play_mode,
        "wall_s": round(time.perf_counter() - t_start, 2),
        "python": platform.python_version(),
    }
    return result


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Parse ``argv``, run the benchmark, print the JSON object (one line with ``--json``) and return it."""
    parser = argparse.ArgumentParser(prog="apollo3d bench agent", description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="seed of the world, vision, placement and filter")
    parser.add_argument("--cycles", type=int, default=1500, help="cycles to play (default 1500: 30 s)")
    parser.add_argument("--side", choices=["left", "right"], default="left", help="the measured agent's side")
    parser.add_argument("--unum", type=int, default=7, help="the measured agent's number (default 7)")
    parser.add_argument("--profile", choices=[p.value for p in Profile], default="voting",
                        help="both teams' tactic profile (default voting)")
    parser.add_argument("--particles", type=int, default=1000, help="the localizer's particles (default 1000)")
    parser.add_argument("--json", action="store_true", help="print the result on one line")
    args = parser.parse_args(argv)
    if not 1 <= args.unum <= PLAYERS:
        parser.error(f"--unum must be 1..{PLAYERS}, got {args.unum}")
    if args.cycles < 1:
        parser.error(f"--cycles must be at least 1, got {args.cycles}")
    result = run_benchmark(args.seed, args.cycles, args.side, args.unum, args.profile, args.particles)
    print(json.dumps(result) if args.json else json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    run(sys.argv[1:])
