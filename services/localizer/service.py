"""The localizer service: the particle filter of :mod:`services.localizer.particle_filter` on Zenoh.

Subscribes to the agent's percepts (never to ground truth) and to its own
actions (a commanded beam initializes the filter near the beam position);
publishes a :class:`~shared.schemas.Pose` for every percept (between vision
frames the estimate is the motion-updated one) on the agent's ``pose`` key.

Warm restart: at start it queries the agent's ``pose_last`` key once (the
coordinator answers with the last pose it received). A localizer restarted
alone thus starts around where the agent was (:meth:`Localizer.start_near`,
counted in ``warm_starts``); when nobody answers (the first start, or the
whole agent restarted) it localizes from the view as usual.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

import numpy as np

from shared import keys
from shared.platform import platform_by_name
from shared.schemas import Action, Percept, Pose
from shared.estimate_log import EstimateBatcher
from shared.service import Service

from services.localizer import kernels
from services.localizer.observation import field_geometry
from services.localizer.particle_filter import Localizer, LocalizerParams


@dataclass
class LocalizerSettings:
    team: str = "Apollo3D"
    unum: int = 1
    #: the simulator's robot and vision noise (:mod:`shared.platform`): simspark or rcssservermj
    platform: str = "simspark"
    #: the field model; empty: the platform's
    field: str = ""
    particles: int = 1000
    seed: int = 0
    #: warm restart: how long to wait for the agent's last pose (``keys.pose_last``) at start (wall s; 0: off)
    warm_start_timeout_s: float = 0.3
    #: an older last pose is no start (game s): re-localize from the view instead
    warm_start_max_age_s: float = 10.0
    #: how far the agent may have gone while no localizer ran, per game second (m/s, rad/s)
    warm_start_drift_mps: float = 0.7
    warm_start_turn_rps: float = 1.5


class LocalizerService(Service):
    name = "localizer"

    def __init__(self, settings: LocalizerSettings) -> None:
        super().__init__(settings.team, settings.unum)
        self.settings = settings
        self.platform = platform_by_name(settings.platform)
        self.field = self.platform.field_model(settings.field)
        self._filter: Localizer | None = None
        self._side: str | None = None
        #: the agent's last pose as published before this localizer started (a restart), if any
        self._warm_pose: Pose | None = None

    def _filter_for(self, side: str) -> Localizer:
        if self._filter is None or self._side != side:
            # Each agent's filter gets its own stream, derived from the game seed and its number.
            rng = np.random.default_rng([self.settings.seed, self.settings.unum, 0 if side == "left" else 1])
            params = LocalizerParams.for_platform(self.platform, n_particles=self.settings.particles)
            self._filter = Localizer(self.field, side, robot=self.platform.robot, params=params, rng=rng)
            self._side = side
        return self._filter

    def _warm_start(self, percept: Percept) -> None:
        """Start the new filter around the last pose published before a restart (once).

        The box's half ranges grow with the game time ``dt`` since that pose:
        ``0.1 m + drift * dt`` and ``0.2 rad + turn * dt``, because the agent
        kept walking while no localizer ran. A pose older than
        ``warm_start_max_age_s``, of the other side, or from the future (a new
        game) is not used: the filter re-localizes from the view.
        """
        last, self._warm_pose = self._warm_pose, None
        s = self.settings
        if last is None or last.agent.side != percept.agent.side:
            return
        dt = (percept.cycle - last.cycle) * 0.02
        if not 0.0 <= dt <= s.warm_start_max_age_s:
            self.count("warm_start_refused")
            return
        self._filter_for(percept.agent.side).start_near(
            last.x, last.y, last.theta, 0.1 + s.warm_start_drift_mps * dt, 0.2 + s.warm_start_turn_rps * dt
        )
        self.count("warm_starts")
        self.log.info("warm start from the last pose", extra={"fields": {"age_s": round(dt, 3)}})

    async def main(self) -> None:
        s = self.settings
        self.pose_pub = self.publisher(keys.pose(s.team, s.unum))
        eval_pub = self.publisher(keys.eval_log(s.team, s.unum, "pose"))
        batch = EstimateBatcher("pose")
        self.subscribe(keys.action(s.team, s.unum), Action, self._on_action)
        percepts = self.subscribe(keys.percept(s.team, s.unum), Percept, maxsize=64)
        # Build the line distance map (0.5-2.5 s here) and load the compiled refinement before the
        # first percept, in threads, so the first cycles are not answered late. Meanwhile ask for the agent's last pose:
        # after a restart of this localizer alone, the coordinator still has it.
        ask = (
            self.ask(keys.pose_last(s.team, s.unum), Pose, s.warm_start_timeout_s)
            if s.warm_start_timeout_s > 0
            else asyncio.sleep(0, None)
        )
        self._warm_pose, _, _ = await asyncio.gather(
            ask, asyncio.to_thread(field_geometry, self.field), asyncio.to_thread(kernels.warm_up)
        )
        while True:
            percept = await percepts.get()
            if self._warm_pose is not None:
                self._warm_start(percept)
            est = self._filter_for(percept.agent.side).update(percept)
            self.count("poses_published")
            log = batch.add(percept.agent, percept.cycle, (est.x, est.y, est.theta, est.confidence))
            if log is not None:
                eval_pub.put(log)
            self.gauges["confidence"] = float(est.confidence)
            self.pose_pub.put(
                Pose(
                    agent=percept.agent,
                    cycle=percept.cycle,
                    x=float(est.x),
                    y=float(est.y),
                    theta=float(est.theta),
                    cov=tuple(float(v) for v in np.asarray(est.cov).ravel()),
                    confidence=float(est.confidence),
                    tilt=est.tilt,
                )
            )

    def _on_action(self, action: Action) -> None:
        if action.beam is not None and self._filter is not None:
            self._filter.beam(*action.beam)
            self.count("beams")
