"""Every other player: one constant-velocity Kalman track per (team, unum).

Frame and units: the agent's team frame, metres, m/s, cycles of
``cycle_s`` (0.02 s). State ``(x, y, vx, vy)`` of the robot's ground point
(below its torso centre).

The server names every robot it shows (``P (team ..)(id ..)``), so there is
no data association: the track is the key. All tracks live in stacked arrays
and are predicted together (one ``einsum`` per cycle for 22 players).

Model: constant velocity with a white acceleration of sd
``accel_noise_sd_mps2`` held over each cycle::

    p' = p + dt v',  v' = v + w,  w ~ N(0, (sd dt)^2)   per axis

Measurements:

* vision: a ground position with its 2x2 covariance, made from the seen
  body parts by :func:`player_ground_position`;
* heard self-reports of teammates: the position ``age_s`` seconds ago,
  fused through the model run backwards, ``p(t - tau) = p(t) - tau v(t)``,
  with the process noise of that interval added to the report's variance.

A vision measurement outside the chi-square gate (2 dof) re-initializes the
track (the robot was beamed, fell or was pushed). A report outside the gate
is dropped and counted while our own vision of that robot is recent
(``own_vision_trust_s``), otherwise it re-initializes the track; a report
older than ``max_report_age_s`` is dropped and counted.

Tracks not updated grow their covariance; after ``lost_timeout_s`` (3 s: a
robot walking at 0.6-0.7 m/s may be 2 m away by then, and the CV model's
position sd has grown to about 3 m) a track is *lost*: still reported, with ``lost=True``,
holding its last position (velocity set to zero: extrapolating a walk for
seconds is worse than holding), until a measurement revives it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from shared.schemas import PlayerEstimate
from services.tracker.ball import TrackerInputError

__all__ = ["PlayerTrackerParams", "PlayerTracks", "player_ground_position", "PART_NAMES"]

#: The body parts the SimSpark vision perceptor reports for a robot.
PART_NAMES = ("head", "rlowerarm", "llowerarm", "rfoot", "lfoot")


@dataclass(frozen=True)
class PlayerTrackerParams:
    """Parameters of the player tracks (units in the names).

    ``*_offset_sd_m``: how far the chosen body part(s) may lie from the
    robot's ground point, added as isotropic variance to the measurement:
    the mean of both feet (``feet``), the head's ground projection
    (``head``: it sways over the torso when walking and is far off when
    fallen), one foot, the mean of the lower arms.
    """

    cycle_s: float = 0.02
    accel_noise_sd_mps2: float = 1.0
    init_velocity_sd_mps: float = 0.5
    lost_timeout_s: float = 3.0
    gate_probability: float = 0.9999
    max_report_age_s: float = 1.0
    own_vision_trust_s: float = 1.0
    feet_offset_sd_m: float = 0.05
    head_offset_sd_m: float = 0.08
    foot_offset_sd_m: float = 0.10
    arm_offset_sd_m: float = 0.15

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if name != "gate_probability" and not value > 0.0:
                raise ValueError(f"{name} must be > 0, got {value}")
        if not 0.0 < self.gate_probability < 1.0:
            raise ValueError(f"gate_probability must be in (0, 1), got {self.gate_probability}")


def player_ground_position(
    parts: dict[str, tuple[np.ndarray, np.ndarray]], params: PlayerTrackerParams
) -> tuple[np.ndarray, np.ndarray] | None:
    """A robot's ground point (x, y) and its 2x2 covariance from its seen body parts.

    ``parts`` maps part names to (field xy (2,), 2x2 covariance). In order of
    preference: the mean of both feet (the support centre, under the torso
    of a standing or walking robot), the head, one foot, the mean of the
    lower arms. The covariance is that of the mean (the parts' covariances
    summed over n^2: their vision noise is independent) plus the chosen
    part's offset variance. None when no known part is seen.
    """
    def mean_of(names: tuple[str, ...], offset_sd: float) -> tuple[np.ndarray, np.ndarray]:
        n = len(names)
        xy = sum(parts[name][0] for name in names) / n
        cov = sum(parts[name][1] for name in names) / (n * n)
        cov[0, 0] += offset_sd**2
        cov[1, 1] += offset_sd**2
        return xy, cov

    if "lfoot" in parts and "rfoot" in parts:
        return mean_of(("lfoot", "rfoot"), params.feet_offset_sd_m)
    if "head" in parts:
        return mean_of(("head",), params.head_offset_sd_m)
    for foot in ("lfoot", "rfoot"):
        if foot in parts:
            return mean_of((foot,), params.foot_offset_sd_m)
    arms = tuple(n for n in ("llowerarm", "rlowerarm") if n in parts)
    if arms:
        return mean_of(arms, params.arm_offset_sd_m)
    return None


class PlayerTracks:
    """All player tracks of one agent, keyed by (team name, unum).

    Call :meth:`predict` once per cycle, :meth:`update_vision` with the
    players of a vision frame, :meth:`update_from_report` with heard
    teammate self-reports. ``counters`` counts what happened.
    """

    def __init__(self, params: PlayerTrackerParams | None = None) -> None:
        self.params = params or PlayerTrackerParams()
        dt = self.params.cycle_s
        self._f = np.array([[1.0, 0, dt, 0], [0, 1.0, 0, dt], [0, 0, 1.0, 0], [0, 0, 0, 1.0]])
        var = (self.params.accel_noise_sd_mps2 * dt) ** 2
        g = np.array([[dt, 0], [0, dt], [1.0, 0], [0, 1.0]])  # how a velocity increment enters the state
        self._q = g @ g.T * var
        self._gate = float(chi2.ppf(self.params.gate_probability, 2))
        self._timeout_cycles = int(round(self.params.lost_timeout_s / dt))
        self._keys: list[tuple[str, int]] = []
        self._index: dict[tuple[str, int], int] = {}
        self._x = np.zeros((0, 4))
        self._p = np.zeros((0, 4, 4))
        self._last_update = np.zeros(0, dtype=np.int64)
        self._last_vision = np.zeros(0, dtype=np.int64)
        self._cycles = 0
        self.counters = {
            "vision_updates": 0,
            "gate_events": 0,
            "tracks_created": 0,
            "reports_fused": 0,
            "reports_stale": 0,
            "reports_gated": 0,
            "reports_reinit": 0,
        }

    # -- read-out ------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._keys)

    def __contains__(self, key: tuple[str, int]) -> bool:
        return key in self._index

    @property
    def keys(self) -> list[tuple[str, int]]:
        return list(self._keys)

    def state(self, team: str, unum: int) -> tuple[np.ndarray, np.ndarray]:
        """The (x, y, vx, vy) and 4x4 covariance of one track (copies); KeyError if untracked."""
        i = self._index[(team, unum)]
        return self._x[i].copy(), self._p[i].copy()

    def age_s(self, team: str, unum: int) -> float:
        return (self._cycles - self._last_update[self._index[(team, unum)]]) * self.params.cycle_s

    def is_lost(self, team: str, unum: int) -> bool:
        return self._cycles - self._last_update[self._index[(team, unum)]] > self._timeout_cycles

    def estimates(self, own_team: str, cycles_ahead: int = 0) -> list[PlayerEstimate]:
        """Every track as a :class:`PlayerEstimate` (``teammate`` when its team is ``own_team``).

        ``cycles_ahead`` extrapolates without changing the tracks.
        """
        x, p = self._x, self._p
        for _ in range(max(int(cycles_ahead), 0)):
            x, p = self._propagate(x, p)
        ages = self._cycles + max(int(cycles_ahead), 0) - self._last_update
        # one conversion to Python floats per array, not one per element
        states = x.tolist()
        covs = p.reshape(len(p), 16).tolist()
        lost = (ages > self._timeout_cycles).tolist()
        age_s = (ages * self.params.cycle_s).tolist()
        return [
            PlayerEstimate(team, unum, team == own_team, sx, sy, svx, svy, tuple(c), a, l)
            for (team, unum), (sx, sy, svx, svy), c, a, l in zip(self._keys, states, covs, age_s, lost)
        ]

    # -- time update ---------------------------------------------------------------
    def _propagate(self, x: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        f = self._f
        return x @ f.T, f @ p @ f.T + self._q

    def predict(self, cycles: int = 1) -> None:
        """Advance every track by ``cycles`` server cycles (>= 0)."""
        if cycles < 0:
            raise TrackerInputError(f"cannot predict a negative number of cycles ({cycles})")
        for _ in range(cycles):
            self._cycles += 1
            if not self._keys:
                continue
            self._x, self._p = self._propagate(self._x, self._p)
            lost = self._cycles - self._last_update > self._timeout_cycles
            self._x[lost, 2:] = 0.0

    # -- measurement updates ---------------------------------------------------------
    def _add(self, key: tuple[str, int]) -> int:
        self._index[key] = len(self._keys)
        self._keys.append(key)
        self._x = np.vstack((self._x, np.zeros((1, 4))))
        self._p = np.concatenate((self._p, np.eye(4)[None]), axis=0)
        self._last_update = np.append(self._last_update, self._cycles)
        self._last_vision = np.append(self._last_vision, -(10**9))
        self.counters["tracks_created"] += 1
        return self._index[key]

    def _start(self, rows: np.ndarray, z: np.ndarray, r: np.ndarray) -> None:
        self._x[rows, :2] = z
        self._x[rows, 2:] = 0.0
        p = np.zeros((len(rows), 4, 4))
        p[:, :2, :2] = r
        p[:, 2, 2] = p[:, 3, 3] = self.params.init_velocity_sd_mps**2
        self._p[rows] = p

    def _nis(self, rows: np.ndarray, z: np.ndarray, h: np.ndarray, r: np.ndarray) -> np.ndarray:
        y = z - np.einsum("ij,nj->ni", h, self._x[rows])
        s = np.einsum("ij,njk,lk->nil", h, self._p[rows], h) + r
        return np.einsum("ni,ni->n", y, np.linalg.solve(s, y[..., None])[..., 0])

    def _update(self, rows: np.ndarray, z: np.ndarray, h: np.ndarray, r: np.ndarray) -> None:
        """Batched Kalman update of ``rows`` with measurements z (M, 2) = h x + noise(r)."""
        x, p = self._x[rows], self._p[rows]
        y = z - np.einsum("ij,nj->ni", h, x)
        pht = np.einsum("nij,kj->nik", p, h)
        s = np.einsum("ij,njk->nik", h, pht) + r
        k = np.linalg.solve(s, pht.transpose(0, 2, 1)).transpose(0, 2, 1)  # P H^T S^-1 (S symmetric)
        self._x[rows] = x + np.einsum("nij,nj->ni", k, y)
        p_new = p - np.einsum("nij,njk,nlk->nil", k, s, k)
        self._p[rows] = 0.5 * (p_new + p_new.transpose(0, 2, 1))

    def update_vision(self, keys: list[tuple[str, int]], z: np.ndarray, r: np.ndarray) -> None:
        """Fuse the ground positions of robots seen in this cycle's vision frame.

        ``keys``: (team, unum) of each; ``z``: (M, 2) positions (m);
        ``r``: (M, 2, 2) covariances (m^2). Unknown keys start new tracks.
        """
        if not keys:
            return
        z = np.asarray(z, dtype=float).reshape(len(keys), 2)
        r = np.asarray(r, dtype=float).reshape(len(keys), 2, 2)
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(r))):
            raise TrackerInputError("player measurements must be finite")
        if len(set(keys)) != len(keys):
            raise TrackerInputError(f"a player appears twice in one vision frame: {keys}")
        new = np.array([key not in self._index for key in keys])
        rows = np.array([self._index[key] if key in self._index else self._add(key) for key in keys])
        h = np.hstack((np.eye(2), np.zeros((2, 2))))
        gated = np.zeros(len(keys), dtype=bool)
        old = ~new
        if old.any():
            gated[old] = self._nis(rows[old], z[old], h, r[old]) > self._gate
            self.counters["gate_events"] += int(gated.sum())
        fuse = old & ~gated
        if fuse.any():
            self._update(rows[fuse], z[fuse], h, r[fuse])
        restart = new | gated
        if restart.any():
            self._start(rows[restart], z[restart], r[restart])
        self._last_update[rows] = self._cycles
        self._last_vision[rows] = self._cycles
        self.counters["vision_updates"] += len(keys)

    def update_from_report(self, team: str, unum: int, x: float, y: float, age_s: float, sd_m: float) -> bool:
        """Fuse a teammate's heard self-report; True if it was used.

        ``(x, y)``: where the teammate said it was (our team frame, m),
        ``age_s`` seconds ago, with isotropic sd ``sd_m`` (m).
        """
        for name, value in (("x", x), ("y", y), ("age_s", age_s), ("sd_m", sd_m)):
            if not math.isfinite(value):
                raise TrackerInputError(f"report {name} must be finite, got {value}")
        if age_s < 0.0:
            raise TrackerInputError(f"report age must be >= 0 s, got {age_s}")
        if sd_m <= 0.0:
            raise TrackerInputError(f"report sd must be > 0 m, got {sd_m}")
        if age_s > self.params.max_report_age_s:
            self.counters["reports_stale"] += 1
            return False
        key = (team, unum)
        z = np.array([[x, y]])
        tau = round(age_s / self.params.cycle_s) * self.params.cycle_s
        r = np.eye(2)[None] * (sd_m**2 + self.params.accel_noise_sd_mps2**2 * tau**3 / 3.0)
        h = np.array([[1.0, 0, -tau, 0], [0, 1.0, 0, -tau]])
        if key not in self._index:
            row = np.array([self._add(key)])
            self._start(row, z, r)
        else:
            row = np.array([self._index[key]])
            lost = self._cycles - self._last_update[row[0]] > self._timeout_cycles
            vision_age_s = (self._cycles - self._last_vision[row[0]]) * self.params.cycle_s
            vision_recent = vision_age_s <= self.params.own_vision_trust_s
            if lost:
                self._start(row, z, r)
            elif self._nis(row, z, h, r)[0] <= self._gate:
                self._update(row, z, h, r)
            elif vision_recent:
                self.counters["reports_gated"] += 1
                return False
            else:
                self.counters["reports_reinit"] += 1
                self._start(row, z, r)
        self._last_update[row] = self._cycles
        self.counters["reports_fused"] += 1
        return True
