"""The coordinator service: one agent's decisions on Zenoh.

It also speaks for the agent on the team channel: in its own slot of the
turn schedule it composes the 20-byte message (its pose, the ball, its
flags) and says it on ``channel/say/<unum>``; every message heard on
``channel/hear/<unum>`` is decoded and the teammates' reports are published
on the agent's ``reports`` key for the tracker.

For each percept of cycle k it waits for the pose and the world model of the
same cycle (at most ``estimate_timeout_s``, then it decides on the latest it
has), decides, and publishes the action for cycle k on the agent's ``action``
key. Waiting for the estimates of the same cycle makes the decision depend on
the data, not on message timing, so a seeded fast game replays the
real-time one.

When the localizer or the tracker is down (killed, restarting) it keeps
acting: a stream that has been silent for ``stale_after_cycles`` is not
waited for, and the last pose is used marked stale (its confidence lowered
with its age, counted in ``stale_estimate_cycles``). It also answers queries
on the agent's ``pose_last`` key with the last pose it received, so a
restarted localizer starts from there.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, replace

from shared import keys
from shared.cycle_sync import ByCycle
from shared.schemas import Hear, Percept, Pose, Say, WorldModel
from shared.service import Service
from shared.platform import platform_by_name
from shared.team_message import Role, team_signature
from shared.turn_taking import TurnSchedule

from services.coordinator.skeleton_behaviour import BEAM_MODES, BehaviourParams, decide, is_fallen
from services.coordinator.tactics import Profile, TacticsParams, Tactician
from services.coordinator.team_channel import TeamChannelAgent

#: "skeleton": the walking skeleton's behaviour; the others are the tactic layer's profiles
PROFILES = ("voting", "nearest", "no-comm", "skeleton")


#: a second beam in one stop of play needs a pose at least this confident (0..1)
REBEAM_CONFIDENCE = 0.5


@dataclass
class CoordinatorSettings:
    team: str = "Apollo3D"
    unum: int = 1
    #: the simulator (:mod:`shared.platform`): its field and its team-channel codec
    platform: str = "simspark"
    #: the field model; empty: the platform's
    field: str = ""
    estimate_timeout_s: float = 0.5
    #: an estimate stream whose newest message is this many cycles behind the percept is taken
    #: as silent (its service died or is restarting): decide at once on the last estimate
    stale_after_cycles: int = 5
    #: a stale pose's confidence falls linearly to 0 over this much game time (s)
    stale_confidence_horizon_s: float = 2.0
    #: "voting" (the paper: weighted Hero vote over the team channel), "nearest" (each agent
    #: is Hero when it believes itself nearest), "no-comm" (no messages at all) or "skeleton"
    profile: str = "voting"
    #: team size the formations are made for (0: the field's)
    players: int = 0
    #: the tactic core's parameters (:class:`~services.coordinator.tactics.TacticsParams`): behaviour,
    #: vote, formation and Hero, each settable, e.g. ``--set tactics.formation.forward_lead_m=3.5``
    tactics: TacticsParams = dataclasses.field(default_factory=TacticsParams)

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ValueError(f"profile must be one of {', '.join(PROFILES)}, not {self.profile!r}")


def tactics_for_profile(tactics: TacticsParams, robot: str) -> TacticsParams:
    """``tactics`` planned for ``robot``'s measured motion profile (shared.motion_profile): the walk no
    faster than it measured, the Hero's kick window at its kick's ball spot; no profile: unchanged."""
    if not robot:
        return tactics
    from shared.motion_profile import behaviour_limits, hero_kick, load_profile

    profile = load_profile(robot)
    if profile is None:
        return tactics
    b = tactics.behaviour
    limits = behaviour_limits(profile)
    behaviour = dataclasses.replace(b, **{k: min(getattr(b, k), v) for k, v in limits.items()})
    hero = dataclasses.replace(tactics.hero, **hero_kick(profile, tactics.hero.kick_speed_mps))
    return dataclasses.replace(tactics, behaviour=behaviour, hero=hero)


class CoordinatorService(Service):
    name = "coordinator"

    def __init__(self, settings: CoordinatorSettings) -> None:
        super().__init__(settings.team, settings.unum)
        self.settings = settings
        self.platform = platform_by_name(settings.platform)
        self.field = self.platform.field_model(settings.field)
        self.tactics = tactics_for_profile(settings.tactics, self.platform.motion_profile)
        self.params: BehaviourParams = self.tactics.behaviour
        self._poses: ByCycle[Pose] = ByCycle()
        self._worlds: ByCycle[WorldModel] = ByCycle()
        self._last_beam_cycle: int | None = None
        self._channel: TeamChannelAgent | None = None
        self._tactician: Tactician | None = None
        self._last_vote = None
        self._last_proposal = None

    def _on_world(self, world: WorldModel) -> None:
        """Keep ``world``; a ball with a non-finite position or velocity (a garbled estimate) is dropped and counted.

        The vote and the Hero compute with the ball's position and velocity
        (:class:`~services.coordinator.hero_vote.BallView` refuses NaN): the
        agent plays on as if it did not know the ball this cycle.
        """
        b = world.ball
        if b is not None and not all(math.isfinite(v) for v in (b.x, b.y, b.vx, b.vy)):
            self.count("bad_estimates")
            self.errors.warning("world", "dropped a ball estimate that is not finite",
                                ball=[b.x, b.y, b.vx, b.vy])
            world = replace(world, ball=None)
        self._worlds.put(world)

    def _channel_for(self, percept: Percept) -> TeamChannelAgent:
        if self._channel is None or self._channel.agent != percept.agent:
            compact = self.platform.codec == "compact"
            # One slot per player of the team: a team of 3 speaks every 6 cycles, not every 22.
            team_size = self.settings.players or self.field.players_per_team
            self._channel = TeamChannelAgent(
                self.field.in_team_frame(percept.agent.side),
                percept.agent,
                schedule=TurnSchedule(team_size),
                codec=self.platform.codec,
                # rcssservermj names no speaker's team: the signature (CRC seed) must tell teams apart
                **({"signature": team_signature(percept.agent.team)} if compact else {}),
            )
        return self._channel

    def _on_hear(self, hear: Hear) -> None:
        if self._channel is None:
            self.count("hears_before_first_percept")
            return
        report = self._channel.on_hear(hear)
        if report is None:
            return
        self.count("reports_published")
        self.reports_pub.put(report)

    def _wait_s(self, stream: ByCycle, cycle: int) -> float:
        """How long to wait for ``stream``'s message of ``cycle``: not at all while the stream is silent.

        A stream whose newest message is ``stale_after_cycles`` or more behind
        (its localizer or tracker died and is restarting) would cost the full
        timeout every cycle, and the agent would miss its server deadline;
        the agent acts on the last estimate instead, marked stale.
        """
        latest = stream.latest
        if latest is not None and cycle - latest.cycle >= self.settings.stale_after_cycles:
            return 0.0
        return self.settings.estimate_timeout_s

    def _marked_stale(self, pose: Pose | None, cycle: int) -> Pose | None:
        """``pose`` as the estimate of ``cycle``: an older one has its confidence lowered with its age.

        ``confidence * max(0, 1 - age / stale_confidence_horizon_s)`` (age in
        game seconds): the Hero vote weighs the agent's claim by it and the team
        message stops vouching for its position, so an agent that does not know
        where it is no longer leads the team, but it keeps walking and kicking.
        Counted in ``stale_estimate_cycles``.
        """
        if pose is None or pose.cycle >= cycle:
            return pose
        self.count("stale_estimate_cycles")
        age_s = (cycle - pose.cycle) * 0.02
        keep = max(0.0, 1.0 - age_s / self.settings.stale_confidence_horizon_s)
        return dataclasses.replace(pose, confidence=pose.confidence * keep)

    def _tactician_for(self, percept: Percept) -> Tactician:
        if self._tactician is None or self._tactician.agent != percept.agent:
            players = self.settings.players or None
            self._tactician = Tactician(
                percept.agent, self.field.in_team_frame(percept.agent.side), players, Profile(self.settings.profile),
                self.tactics,
            )
        return self._tactician

    def _speak(self, percept: Percept, pose: Pose | None, world: WorldModel | None) -> None:
        channel = self._channel_for(percept)
        if not channel.schedule.may_speak(percept.agent.unum, percept.cycle):
            return
        ball = world.ball if world is not None else None
        if self._last_proposal is not None:
            # A team smaller than the codec's layout leaves the other players' entries UNKNOWN.
            roles = list(self._last_proposal)
            roles += [Role.UNKNOWN] * (channel.schedule.players - len(roles))
        else:
            roles = [Role.GOALIE if u == 1 else Role.UNKNOWN for u in range(1, channel.schedule.players + 1)]
        vote = self._last_vote
        try:
            text = channel.compose(
                percept.cycle,
                (pose.x, pose.y, pose.theta, pose.confidence) if pose is not None else None,
                (ball.x, ball.y) if ball is not None else None,
                bool(ball is not None and ball.seen),
                is_fallen(percept, self.params, pose),
                roles,
                vote.hero if vote is not None else None,
                vote.weight if vote is not None else 0.0,
            )
        except ValueError as exc:
            self.count("compose_errors")
            self.errors.warning("compose", "could not compose the team message", error=str(exc))
            return
        if text is not None:
            self.say_pub.put(Say(percept.agent, percept.cycle, text))
            self.count("says")
            if self._tactician is not None:
                # Our own message counts for us from when the teammates hear it, as they hear it.
                self._tactician.remember_sent(channel.decode_sent(text), percept.cycle)

    async def main(self) -> None:
        s = self.settings
        action_pub = self.publisher(keys.action(s.team, s.unum))
        self.say_pub = self.publisher(keys.say(s.team, s.unum))
        self.reports_pub = self.publisher(keys.reports(s.team, s.unum))
        self.subscribe(keys.hear(s.team, s.unum), Hear, self._on_hear)
        self.subscribe(keys.pose(s.team, s.unum), Pose, self._poses.put)
        self.subscribe(keys.world(s.team, s.unum), WorldModel, self._on_world)
        # A restarted localizer asks for the agent's last pose to start from (warm restart).
        self.answer(keys.pose_last(s.team, s.unum), lambda: self._poses.latest)
        percepts = self.subscribe(keys.percept(s.team, s.unum), Percept, maxsize=64)
        while True:
            percept = await percepts.get()
            # Only the newest percept matters: skip any backlog.
            while len(percepts):
                percept = percepts.get_nowait()
                self.count("percepts_skipped")
            pose, fresh_pose = await self._poses.wait_for(percept.cycle, self._wait_s(self._poses, percept.cycle))
            world, fresh_world = await self._worlds.wait_for(percept.cycle, self._wait_s(self._worlds, percept.cycle))
            if not (fresh_pose and fresh_world):
                self.count("stale_estimates")
            pose = self._marked_stale(pose, percept.cycle)
            field = self.field.in_team_frame(percept.agent.side)
            settled = (
                self._last_beam_cycle is not None
                and percept.cycle - self._last_beam_cycle < self.params.beam_settle_cycles
            )
            if s.profile == "skeleton":
                action = decide(percept.agent, field, percept, pose, world, self.params, beamed=settled)
            else:
                reports = self._channel_for(percept).latest().values() if s.profile != "no-comm" else ()
                tactician = self._tactician_for(percept)
                decision = tactician.step(percept, pose, world, reports, beamed=settled)
                action = decision.action
                # How often the role plan's inputs (the heard messages) were unchanged since the last cycle.
                self.gauges["plans_reused_fraction"] = tactician.plans_reused / max(
                    tactician.plans_reused + tactician.plans_computed, 1)
                # Cycles it held still as the understudy (TacticsParams.understudy_hold_s; 0 when off).
                self.gauges["understudy_cycles"] = float(tactician.understudy_cycles)
                self._last_vote = decision.vote
                self._last_proposal = decision.proposal
                self.gauges["hero"] = float(decision.hero or 0)
            if percept.play_mode not in BEAM_MODES:
                self._last_beam_cycle = None
            elif action.beam is not None:
                if self._last_beam_cycle is not None and (pose is None or pose.confidence < REBEAM_CONFIDENCE):
                    # Beamed already in this stop and now lost: most likely the beam itself (the
                    # robot sways, the server applies it a cycle or two late). Another beam would
                    # only start the localizer over again; wait until it is sure we are elsewhere.
                    action = replace(action, beam=None)
                    self.count("rebeams_withheld")
                else:
                    self._last_beam_cycle = percept.cycle
            action_pub.put(action)
            self.count("actions_published")
            if s.profile != "no-comm":
                self._speak(percept, pose, world)
