"""The localizer service: the particle filter of :mod:`services.localizer.particle_filter` on Zenoh.

Subscribes to the agent's percepts (never to ground truth) and to its own
actions (a commanded beam initializes the filter near the beam position);
publishes a :class:`~shared.schemas.Pose` for every percept (between vision
frames the estimate is the motion-updated one) on the agent's ``pose`` key.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

import numpy as np

from shared import keys
from shared.field import field_by_name
from shared.schemas import Action, Percept, Pose
from shared.estimate_log import EstimateBatcher
from shared.service import Service

from services.localizer.observation import field_geometry
from services.localizer.particle_filter import Localizer, LocalizerParams


@dataclass
class LocalizerSettings:
    team: str = "Apollo3D"
    unum: int = 1
    field: str = "simspark"
    particles: int = 1000
    seed: int = 0


class LocalizerService(Service):
    name = "localizer"

    def __init__(self, settings: LocalizerSettings) -> None:
        super().__init__(settings.team, settings.unum)
        self.settings = settings
        self.field = field_by_name(settings.field)
        self._filter: Localizer | None = None
        self._side: str | None = None

    def _filter_for(self, side: str) -> Localizer:
        if self._filter is None or self._side != side:
            # Each agent's filter gets its own stream, derived from the game seed and its number.
            rng = np.random.default_rng([self.settings.seed, self.settings.unum, 0 if side == "left" else 1])
            params = LocalizerParams(n_particles=self.settings.particles)
            self._filter = Localizer(self.field, side, params=params, rng=rng)
            self._side = side
        return self._filter

    async def main(self) -> None:
        s = self.settings
        self.pose_pub = self.publisher(keys.pose(s.team, s.unum))
        eval_pub = self.publisher(keys.eval_log(s.team, s.unum, "pose"))
        batch = EstimateBatcher("pose")
        self.subscribe(keys.action(s.team, s.unum), Action, self._on_action)
        percepts = self.subscribe(keys.percept(s.team, s.unum), Percept, maxsize=64)
        # Build the line distance map (0.5-2.5 s here) before the first percept, in a thread,
        # so the first cycles are not answered late.
        await asyncio.to_thread(field_geometry, self.field)
        while True:
            percept = await percepts.get()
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
                )
            )

    def _on_action(self, action: Action) -> None:
        if action.beam is not None and self._filter is not None:
            self._filter.beam(*action.beam)
            self.count("beams")
