"""A few refined pose hypotheses and the evidence for each: which mode of the posterior is the truth.

The particle filter represents a multi-modal posterior, but the mass of a
mode in a particle set under a likelihood only centimetres wide measures
where its particles happen to lie more than how likely the mode is. A view
of lines alone is often exactly ambiguous: the field is point-symmetric
(``(x, y, theta)`` and ``(-x, -y, theta + pi)`` see the same lines), and
the T where the halfway line meets a touch line looks like the one where a
penalty-area line meets a goal line. So each mode worth keeping becomes a
:class:`~services.localizer.refine.PoseTrack` (refined by Gauss-Newton every
frame) with an *evidence*: the sum over frames of the frame's log-likelihood
at the refined pose, including what is expected in view but missing. With
equal priors the probability of hypothesis ``j`` is the softmax of the
evidences, ``P_j = exp(E_j) / sum_k exp(E_k)``: 1/k for k hypotheses no view
has told apart, near 1 once a flag or goal post has been seen.

Hypotheses are born from a frame's sensor-reset poses (clustered), or from
a particle-filter mode no hypothesis covers; they die when their evidence
falls ``prune_gap`` nats below the best, or when they explain less than half
of the view for ``bad_frames`` frames in a row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from services.localizer.observation import FrameLikelihood
from services.localizer.refine import PoseTrack, RefineResult, RefineSettings

__all__ = ["HypothesisSettings", "Hypothesis", "HypothesisSet", "cluster_poses"]


def _wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True)
class HypothesisSettings:
    """Limits of the hypothesis set (nats, metres, radians, frames)."""

    max_hypotheses: int = 8
    prune_gap: float = 12.0
    merge_xy: float = 0.15
    merge_theta: float = math.radians(3.0)
    cluster_xy: float = 0.4
    cluster_theta: float = math.radians(8.0)
    birth_penalty: float = 2.0
    birth_sd_xy: float = 0.1
    birth_sd_theta: float = math.radians(2.0)
    min_explained: float = 0.5
    bad_frames: int = 2


@dataclass
class Hypothesis:
    """One refined pose hypothesis: its track, accumulated evidence (nats) and last-frame fit."""

    track: PoseTrack
    evidence: float
    explained: float = 1.0
    frames: int = 0
    bad_frames: int = 0
    result: Optional[RefineResult] = field(default=None, repr=False)

    @property
    def pose(self) -> np.ndarray:
        return self.track.mean[:3]


def cluster_poses(poses: np.ndarray, radius_xy: float, radius_theta: float, limit: int) -> np.ndarray:
    """Indexes of cluster representatives among poses (M, 3) sorted best first: greedy, at most ``limit``."""
    chosen: list[int] = []
    for i in range(len(poses)):
        if chosen:
            c = poses[chosen]
            d_xy = np.hypot(c[:, 0] - poses[i, 0], c[:, 1] - poses[i, 1])
            d_th = np.abs(_wrap(c[:, 2] - poses[i, 2]))
            if np.any((d_xy < radius_xy) & (d_th < radius_theta)):
                continue
        chosen.append(i)
        if len(chosen) >= limit:
            break
    return np.asarray(chosen, dtype=np.intp)


class HypothesisSet:
    """The live hypotheses, best first after every :meth:`update`."""

    def __init__(self, settings: HypothesisSettings = HypothesisSettings()) -> None:
        self.settings = settings
        self.items: list[Hypothesis] = []

    def __len__(self) -> int:
        return len(self.items)

    def clear(self) -> None:
        self.items = []

    @property
    def best(self) -> Optional[Hypothesis]:
        return self.items[0] if self.items else None

    def probability_of_best(self) -> float:
        """Softmax probability of the best hypothesis (0 without hypotheses)."""
        if not self.items:
            return 0.0
        e = np.array([h.evidence for h in self.items])
        return float(1.0 / np.sum(np.exp(e - e[0])))

    # --- motion ------------------------------------------------------------------------
    def predict(self, delta: tuple[float, float, float], body_cov: np.ndarray, dz_var: float) -> None:
        for h in self.items:
            h.track.predict(delta, body_cov, dz_var)

    def diffuse(self, field_cov: np.ndarray, dz_var: float) -> None:
        for h in self.items:
            h.track.diffuse(field_cov, dz_var)

    # --- births -----------------------------------------------------------------------------
    def covers(self, pose: np.ndarray) -> bool:
        """Whether a hypothesis lies within the merge distance of ``pose`` (3,)."""
        return any(self._close(h.pose, pose, self.settings.cluster_xy, self.settings.cluster_theta) for h in self.items)

    @staticmethod
    def _close(a: np.ndarray, b: np.ndarray, r_xy: float, r_theta: float) -> bool:
        return math.hypot(a[0] - b[0], a[1] - b[1]) < r_xy and abs(_wrap(a[2] - b[2])) < r_theta

    def add(
        self,
        pose: np.ndarray,
        dz: float,
        dz_var: float,
        evidence: float,
        cov: np.ndarray | None = None,
        calibration: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> bool:
        """A new hypothesis at ``pose`` (3,) unless one already covers it; returns whether it was added.

        ``calibration`` is the agent's calibration offset estimate, mean (2,)
        and covariance (2, 2) (m, team frame); with it the track estimates
        the offset too (:class:`~services.localizer.refine.PoseTrack`).
        """
        s = self.settings
        if self.covers(pose):
            return False
        if cov is None:
            cov = np.diag([s.birth_sd_xy**2, s.birth_sd_xy**2, s.birth_sd_theta**2])
        n = 4 if calibration is None else 6
        full = np.zeros((n, n))
        full[:3, :3] = cov
        full[3, 3] = dz_var
        mean = np.append(pose, dz)
        if calibration is not None:
            mean = np.append(mean, calibration[0])
            full[4:6, 4:6] = calibration[1]
        self.items.append(Hypothesis(PoseTrack(mean, full), evidence))
        return True

    def add_from_poses(
        self,
        poses: np.ndarray,
        dz: float,
        dz_var: float,
        evidence: float,
        calibration: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> int:
        """Hypotheses from sensor-reset poses (M, 3), best first, clustered; returns how many were added."""
        s = self.settings
        idx = cluster_poses(poses, s.cluster_xy, s.cluster_theta, s.max_hypotheses)
        return sum(self.add(poses[i], dz, dz_var, evidence, calibration=calibration) for i in idx)

    def reseed(self, hypothesis: Hypothesis, poses: np.ndarray) -> bool:
        """Move ``hypothesis`` to the nearest of ``poses`` (M, 3) within the cluster radius; whether it moved.

        For a hypothesis that failed to explain a view a nearby sensor-reset
        pose explains: the pose gets the birth covariance (its correlations
        with the camera height and calibration dropped, their variances
        kept), the evidence and the frame count stay.
        """
        s = self.settings
        if len(poses) == 0:
            return False
        d_xy = np.hypot(poses[:, 0] - hypothesis.pose[0], poses[:, 1] - hypothesis.pose[1])
        d_th = np.abs(_wrap(poses[:, 2] - hypothesis.pose[2]))
        near = np.flatnonzero((d_xy < s.cluster_xy) & (d_th < s.cluster_theta))
        if len(near) == 0:
            return False
        chosen = poses[near[np.argmin(d_xy[near])]]
        track = hypothesis.track
        track.mean[:3] = chosen
        cov = np.diag(np.diag(track.cov))
        cov[:3, :3] = np.diag([s.birth_sd_xy**2, s.birth_sd_xy**2, s.birth_sd_theta**2])
        track.cov = cov
        return True

    # --- update -------------------------------------------------------------------------------
    def update(self, likelihood: FrameLikelihood, refine: RefineSettings) -> None:
        """Refine every hypothesis with the frame, add the frame's evidence, then merge, prune, sort.

        The evidence is ``likelihood`` (negative evidence included) at the
        refined poses, all scored with the same camera height offset so that
        they compare fairly.
        """
        s = self.settings
        if not self.items:
            return
        for h in self.items:
            h.result = h.track.update(likelihood.frame, likelihood.geometry.field, refine)
        score = likelihood(np.array([h.pose for h in self.items]), negative_lines=True)
        for h, ll, explained in zip(self.items, score.log_likelihood, score.explained):
            h.evidence += float(ll)
            h.explained = float(explained)
            h.frames += 1
            h.bad_frames = h.bad_frames + 1 if h.explained < s.min_explained else 0
        self.items.sort(key=lambda h: -h.evidence)
        kept: list[Hypothesis] = []
        for h in self.items:
            if kept and h.evidence < kept[0].evidence - s.prune_gap:
                continue
            if kept and h.bad_frames >= s.bad_frames:
                continue
            if any(self._close(k.pose, h.pose, s.merge_xy, s.merge_theta) for k in kept):
                continue
            kept.append(h)
            if len(kept) >= s.max_hypotheses:
                break
        self.items = kept
