"""The tracker service: Kalman tracks of the ball and the players on Zenoh.

Subscribes to the agent's percepts and its pose; publishes the world model on
the agent's ``world`` key for every percept, once the pose of the same cycle
has arrived (or ``pose_timeout_s`` passed, then with the latest pose), so the
result does not depend on message timing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from shared import keys
from shared.cycle_sync import ByCycle
from shared.platform import platform_by_name
from shared.schemas import Percept, Pose, TeamReport
from shared.estimate_log import EstimateBatcher
from shared.service import Service

from services.tracker.ball import TrackerInputError
from services.tracker.world_tracker import TrackerParams, WorldTracker
from shared.vision_model import VisionNoiseModel


@dataclass
class TrackerSettings:
    team: str = "Apollo3D"
    unum: int = 1
    #: the simulator's robot and vision noise (:mod:`shared.platform`): simspark or rcssservermj
    platform: str = "simspark"
    #: the field model; empty: the platform's
    field: str = ""
    pose_timeout_s: float = 0.5
    #: a pose stream this many cycles behind the percept is taken as silent (the localizer is
    #: restarting): track with the last pose at once instead of waiting every cycle
    stale_after_cycles: int = 5
    #: fuse a teammate's ball report only when our own sighting is older than this (s): more
    #: than a vision frame (3 cycles) missed. While we see the ball a report adds only the
    #: teammate's errors; once we do not, it is all we have of a kick we did not see. (It was
    #: 0.5 s while reports were fused wrongly, before 37b72b2, which put the velocity's p95 at
    #: 36 m/s with reports always fused; then a kick the agent turned from went unheard for 0.5 s.)
    ball_reports_after_s: float = 0.1

    def __post_init__(self) -> None:
        for name in ("pose_timeout_s", "ball_reports_after_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number of seconds >= 0, got {value}")
        if self.stale_after_cycles < 1:
            raise ValueError(f"stale_after_cycles must be >= 1, got {self.stale_after_cycles}")


class TrackerService(Service):
    name = "tracker"

    def __init__(self, settings: TrackerSettings) -> None:
        super().__init__(settings.team, settings.unum)
        self.settings = settings
        self.platform = platform_by_name(settings.platform)
        self.field = self.platform.field_model(settings.field)
        self._params = TrackerParams(vision=VisionNoiseModel.of(self.platform.measurement_model))
        self._tracker: WorldTracker | None = None
        self._poses: ByCycle[Pose] = ByCycle()
        self._reports: list[TeamReport] = []

    async def _pose_for(self, cycle: int) -> Pose | None:
        latest = self._poses.latest
        silent = latest is not None and cycle - latest.cycle >= self.settings.stale_after_cycles
        pose, fresh = await self._poses.wait_for(cycle, 0.0 if silent else self.settings.pose_timeout_s)
        if not fresh:
            self.count("stale_pose_cycles" if silent else "pose_timeouts")
        return pose

    def _on_report(self, report: TeamReport) -> None:
        self._reports.append(report)

    def _fuse_reports(self, cycle: int) -> None:
        """Teammates' heard reports (their own position, their ball) into the tracks, aged to ``cycle``."""
        if not self._reports or self._tracker is None:
            return
        reports, self._reports = self._reports, []
        own_sighting_age = getattr(self._tracker.ball, "vision_age_s", float("inf"))
        want_ball = own_sighting_age > self.settings.ball_reports_after_s
        for r in reports:
            age = r.age_s + max(0, cycle - r.cycle) * 0.02
            used = self._tracker.on_report(
                r.sender,
                age,
                self_xy=r.position,
                self_sd_m=0.05 if r.position_confident else 0.5,
                ball_xy=r.ball if (r.sees_ball and want_ball) else None,
            )
            self.count("reports_used" if any(used.values()) else "reports_dropped")

    async def main(self) -> None:
        s = self.settings
        self.world_pub = self.publisher(keys.world(s.team, s.unum))
        eval_pub = self.publisher(keys.eval_log(s.team, s.unum, "ball"))
        batch = EstimateBatcher("ball")
        self.subscribe(keys.pose(s.team, s.unum), Pose, self._poses.put)
        self.subscribe(keys.reports(s.team, s.unum), TeamReport, self._on_report)
        percepts = self.subscribe(keys.percept(s.team, s.unum), Percept, maxsize=64)
        while True:
            percept = await percepts.get()
            pose = await self._pose_for(percept.cycle)
            if pose is None:
                continue
            if self._tracker is None or self._tracker.agent.side != percept.agent.side:
                self._tracker = WorldTracker(
                    self.field, percept.agent, robot=self.platform.robot, params=self._params
                )
            try:
                self._tracker.on_percept(percept, pose)
            except TrackerInputError as exc:
                self.count("rejected_percepts")
                self.errors.warning("tracker_input", "percept refused by the tracker", error=str(exc))
                continue
            self._fuse_reports(percept.cycle)
            world = self._tracker.world(percept.cycle)
            self.world_pub.put(world)
            self.count("worlds_published")
            if world.ball is not None:
                b = world.ball
                log = batch.add(percept.agent, percept.cycle, (b.x, b.y, b.vx, b.vy, 1.0 if b.seen else 0.0))
                if log is not None:
                    eval_pub.put(log)
