"""The ball: its rolling model and its Kalman filter.

Frame and units: the agent's own team frame (own goal at negative x), metres,
metres per second; time advances in server cycles of ``BallModel.cycle_s``
(0.02 s on SimSpark). The state is ``s = (x, y, vx, vy)`` of the ball centre
on the ground; a ball in the air is tracked as its ground projection.

Rolling model (:class:`BallModel`), per cycle, semi-implicit Euler as the
server's physics engine (ODE) integrates::

    speed' = max(a * speed - b * dt, 0)       (direction unchanged)
    p'     = p + dt * v'

``a`` (``decay_per_cycle``) is the linear drag and rolling resistance
together; ``b`` (``rolling_friction_mps2``) an optional constant
deceleration. Fitted on the real-server truth of
``tests/fixtures/simspark/rolling_ball.jsonl`` (two runs, 102 truth frames,
least squares on the positions with each run's initial state free):
``a = 0.9790`` (2.1 % of the speed lost per cycle, a time constant of
0.94 s), sd 0.00003; ``b`` fitted jointly is 0.000 +- 0.002 m/s^2, so the
default is 0. The fit's residual, 2.6 mm rms, is the truth's own 0.01 m
rounding. The same fit shows the ball the trainer sets moving at v without
spin keeps only 5/7 of v after 1-2 cycles: a solid sphere's slide-to-roll
loss (``slide_to_roll_ratio``; the tracker does not need it, a simulator
setting a ball's velocity does).

Closed forms (``q = b dt / (1 - a)``, speed ``s0`` now, ``k`` cycles,
extended to real ``k``)::

    s(k) = (s0 + q) a^k - q
    D(k) = dt * sum_{j=1..k} s(j) = dt * ((s0 + q) a (1 - a^k) / (1 - a) - q k)

The ball counts as stopped when its speed falls to ``stop_speed_mps``.

Filter (:class:`BallTracker`, filterpy's ``KalmanFilter``): the transition
is the linear part of the model (the friction enters as a control input
computed from the estimate); the process noise is a white acceleration of
``accel_noise_sd_mps2`` held over each cycle. Vision updates take a
field-frame position with its 2x2 covariance (see
:mod:`services.tracker.world_tracker` for the projection). A vision
measurement whose normalized innovation squared exceeds the chi-square gate
(2 degrees of freedom) is a maneuver (kick, bounce, collision): the filter
jumps to the measurement and re-initializes the velocity from the last two
measurements with an inflated covariance instead of averaging the change
away. The track from before the jump is kept, predicted, for one more
vision frame: if the next measurement fits it and not the re-initialized
track, the jump was an outlier and the old track is restored
(``outliers_rejected``). Heard reports are delayed position measurements, fused through the
model run backwards over their age; one the gate refuses is dropped while the agent's own vision is
recent, unless the next report agrees with it (a kick the agent did not see: ``reports_maneuver``).

:class:`FiniteDifferenceBall` is the baseline with the same interface:
latest position, velocity by finite differences over the last frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy.optimize import brentq
from scipy.stats import chi2

__all__ = [
    "TrackerInputError",
    "BallModel",
    "BallTrackerParams",
    "BallFilter",
    "BallTracker",
    "FiniteDifferenceBall",
    "delayed_position_model",
]


class TrackerInputError(ValueError):
    """An input the tracker cannot use (negative age, non-finite value, time running backwards)."""


def _check_finite(name: str, *values: float) -> None:
    for v in values:
        if not math.isfinite(v):
            raise TrackerInputError(f"{name} must be finite, got {values}")


def _check_cov2(name: str, cov: np.ndarray) -> np.ndarray:
    cov = np.asarray(cov, dtype=float)
    if cov.shape != (2, 2) or not np.all(np.isfinite(cov)):
        raise TrackerInputError(f"{name} must be a finite 2x2 covariance, got shape {cov.shape}")
    if cov[0, 0] <= 0.0 or cov[1, 1] <= 0.0 or np.linalg.det(cov) <= 0.0:
        raise TrackerInputError(f"{name} must be positive definite, got {cov.tolist()}")
    return cov


# --- the rolling model -----------------------------------------------------------


@dataclass(frozen=True)
class BallModel:
    """A rolling ball's deceleration (see the module docstring for the equations).

    ``cycle_s``: one model step (s). ``decay_per_cycle``: the factor ``a`` on
    the speed each step, in (0, 1). ``rolling_friction_mps2``: the constant
    deceleration ``b`` (m/s^2, >= 0). ``stop_speed_mps``: below this speed
    the ball counts as stopped (m/s). ``slide_to_roll_ratio``: the share of
    a spinless ball's speed left once it rolls (5/7 for a solid sphere).
    """

    cycle_s: float = 0.02
    decay_per_cycle: float = 0.9790
    rolling_friction_mps2: float = 0.0
    stop_speed_mps: float = 0.01
    slide_to_roll_ratio: float = 5.0 / 7.0

    def __post_init__(self) -> None:
        if not self.cycle_s > 0.0:
            raise ValueError(f"cycle_s must be > 0, got {self.cycle_s}")
        if not 0.0 < self.decay_per_cycle < 1.0:
            raise ValueError(f"decay_per_cycle must be in (0, 1), got {self.decay_per_cycle}")
        if not self.rolling_friction_mps2 >= 0.0:
            raise ValueError(f"rolling_friction_mps2 must be >= 0, got {self.rolling_friction_mps2}")
        if not self.stop_speed_mps > 0.0:
            raise ValueError(f"stop_speed_mps must be > 0, got {self.stop_speed_mps}")

    # -- per-cycle step --------------------------------------------------------
    @property
    def _q(self) -> float:
        """The friction's speed offset q = b dt / (1 - a) (m/s)."""
        return self.rolling_friction_mps2 * self.cycle_s / (1.0 - self.decay_per_cycle)

    def transition_matrix(self, cycles: int = 1) -> np.ndarray:
        """The 4x4 linear transition over ``cycles`` steps, friction left out.

        One step is ``[[I, dt a I], [0, a I]]``; ``cycles`` steps put
        ``dt (a + ... + a^n)`` on the position-velocity block.
        """
        a, dt = self.decay_per_cycle, self.cycle_s
        n = int(cycles)
        gain = dt * a * (1.0 - a**n) / (1.0 - a)
        f = np.eye(4)
        f[0, 2] = f[1, 3] = gain
        f[2, 2] = f[3, 3] = a**n
        return f

    def end_velocity(self, displacement: np.ndarray, cycles: int) -> np.ndarray:
        """The velocity (m/s) at the end of ``cycles`` steps in which the ball covered ``displacement`` (m).

        Friction left out: over n cycles a speed s at the start covers
        ``dt s (a + ... + a^n)`` and ends as ``s a^n``.
        """
        a, dt = self.decay_per_cycle, self.cycle_s
        rolled = dt * a * (1.0 - a**cycles) / (1.0 - a)
        return np.asarray(displacement, dtype=float) / rolled * a**cycles

    def friction_velocity_change(self, vx: float, vy: float) -> tuple[float, float]:
        """The velocity change (m/s) the constant friction adds to the decayed velocity in one step.

        ``(vx, vy)`` is the velocity before the step. The change is at most
        the decayed speed itself: friction stops the ball, never reverses it.
        """
        b = self.rolling_friction_mps2
        speed = math.hypot(vx, vy)
        if b == 0.0 or speed == 0.0:
            return 0.0, 0.0
        loss = min(b * self.cycle_s, self.decay_per_cycle * speed)
        return -loss * vx / speed, -loss * vy / speed

    def step(self, state: np.ndarray) -> np.ndarray:
        """The state (x, y, vx, vy) one cycle later, friction included."""
        x, y, vx, vy = (float(v) for v in state)
        a, dt = self.decay_per_cycle, self.cycle_s
        dvx, dvy = self.friction_velocity_change(vx, vy)
        vx, vy = a * vx + dvx, a * vy + dvy
        return np.array([x + dt * vx, y + dt * vy, vx, vy])

    # -- closed forms ------------------------------------------------------------
    def speed_after(self, speed0: float, cycles: float) -> float:
        """Speed (m/s) after ``cycles`` steps from ``speed0``, floored at 0."""
        q = self._q
        return max((speed0 + q) * self.decay_per_cycle**cycles - q, 0.0)

    def distance_after(self, speed0: float, cycles: float) -> float:
        """Distance rolled (m) in ``cycles`` steps from ``speed0``, stopping at the stop speed."""
        k = min(float(cycles), self.cycles_to_stop(speed0))
        if k <= 0.0:
            return 0.0
        a, q = self.decay_per_cycle, self._q
        return self.cycle_s * ((speed0 + q) * a * (1.0 - a**k) / (1.0 - a) - q * k)

    def cycles_to_stop(self, speed0: float) -> float:
        """Steps (real-valued) until the speed falls to ``stop_speed_mps``; 0 if already below."""
        if speed0 <= self.stop_speed_mps:
            return 0.0
        q = self._q
        return math.log((self.stop_speed_mps + q) / (speed0 + q)) / math.log(self.decay_per_cycle)

    def stop_distance(self, speed0: float) -> float:
        """Distance (m) the ball still rolls from ``speed0`` until it stops."""
        return self.distance_after(speed0, self.cycles_to_stop(speed0))

    def cycles_to_travel(self, speed0: float, distance: float) -> float | None:
        """Steps (real-valued) to roll ``distance`` metres from ``speed0``; None if it stops short."""
        if distance <= 0.0:
            return 0.0
        k_stop = self.cycles_to_stop(speed0)
        if distance > self.distance_after(speed0, k_stop):
            return None
        a, dt = self.decay_per_cycle, self.cycle_s
        if self.rolling_friction_mps2 == 0.0:
            # D(k) = dt s0 a (1 - a^k) / (1 - a) solved for k.
            return math.log(1.0 - distance * (1.0 - a) / (dt * a * speed0)) / math.log(a)
        return brentq(lambda k: self.distance_after(speed0, k) - distance, 0.0, k_stop, xtol=1e-9)

    def process_noise(self, accel_sd_mps2: float) -> np.ndarray:
        """4x4 process noise of one step for a white acceleration of sd ``accel_sd_mps2``.

        The velocity takes a random increment ``w ~ N(0, (sd dt)^2)`` per axis
        and the position, integrating the new velocity, ``dt w``.
        """
        dt = self.cycle_s
        var = (accel_sd_mps2 * dt) ** 2
        q = np.zeros((4, 4))
        for i in (0, 1):
            q[i, i] = var * dt * dt
            q[i, i + 2] = q[i + 2, i] = var * dt
            q[i + 2, i + 2] = var
        return q


def delayed_position_model(model: BallModel, age_cycles: int, accel_sd_mps2: float) -> tuple[np.ndarray, float]:
    """How a position observed ``age_cycles`` ago relates to the current state.

    Running the model backwards ``n`` steps (friction left out):
    ``p(k - n) = p(k) - g v(k)`` with
    ``g = dt (1 + 1/a + ... + 1/a^(n-1)) = dt (a^-n - 1) / (1/a - 1)``.
    Returns the 2x4 measurement matrix ``[I, -g I]`` and the extra position
    variance (m^2) that the process noise adds over that interval,
    approximated by the continuous white-acceleration value ``sd^2 t^3 / 3``.
    """
    a, dt = model.decay_per_cycle, model.cycle_s
    n = max(int(age_cycles), 0)
    g = dt * (a ** (-n) - 1.0) / (1.0 / a - 1.0)
    h = np.zeros((2, 4))
    h[0, 0] = h[1, 1] = 1.0
    h[0, 2] = h[1, 3] = -g
    t = n * dt
    return h, accel_sd_mps2**2 * t**3 / 3.0


# --- the Kalman filter -----------------------------------------------------------


@dataclass(frozen=True)
class BallTrackerParams:
    """The ball filter's parameters (units in the names).

    ``gate_probability``: the chi-square gate on the normalized innovation
    squared (2 dof); 0.999 puts it at 13.8, 1.0 turns the gate off.
    ``reinit_velocity_sd_mps``: the velocity sd after a maneuver.
    ``reinit_max_gap_s``: a maneuver takes its
    velocity from the previous measurement only if that is this recent.
    ``max_report_age_s``: older heard reports are dropped.
    ``own_vision_trust_s``: a gated report is dropped while the agent's own
    vision saw the ball this recently; after that, a gated report
    re-initializes the track (the ball moved while nobody of us looked).
    Unless the next report is gated too and agrees with it: two gated
    reports whose contents are at most ``reinit_max_gap_s`` apart, the
    second within ``report_agreement_speed_mps`` times that gap (plus 3 sd
    of their difference) of the first, are a kick the own vision did not see
    (it looked away): the track restarts from them, with their velocity.
    """

    model: BallModel = field(default_factory=BallModel)
    accel_noise_sd_mps2: float = 0.5
    init_velocity_sd_mps: float = 2.0
    gate_probability: float = 0.999
    reinit_velocity_sd_mps: float = 2.0
    reinit_max_gap_s: float = 0.25
    max_report_age_s: float = 1.0
    own_vision_trust_s: float = 1.0
    report_agreement_speed_mps: float = 8.0

    def __post_init__(self) -> None:
        if not 0.0 < self.gate_probability <= 1.0:
            raise ValueError(f"gate_probability must be in (0, 1], got {self.gate_probability}")
        for name in ("accel_noise_sd_mps2", "init_velocity_sd_mps", "reinit_velocity_sd_mps",
                     "reinit_max_gap_s", "max_report_age_s", "own_vision_trust_s", "report_agreement_speed_mps"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")

    @property
    def gate_nis(self) -> float:
        """The gate on the normalized innovation squared (chi-square, 2 dof)."""
        return float(chi2.ppf(self.gate_probability, 2))


class BallFilter(Protocol):
    """What :class:`services.tracker.world_tracker.WorldTracker` needs from a ball tracker."""

    counters: dict[str, int]

    @property
    def initialized(self) -> bool: ...

    @property
    def state(self) -> np.ndarray: ...

    @property
    def cov(self) -> np.ndarray: ...

    @property
    def age_s(self) -> float: ...

    def predict(self, cycles: int = 1) -> None: ...

    def extrapolate(self, cycles: int) -> tuple[np.ndarray, np.ndarray]: ...

    def update_vision(self, z: np.ndarray, r: np.ndarray) -> str: ...

    def update_report(self, x: float, y: float, age_s: float, sd_m: float) -> bool: ...


class BallTracker:
    """Kalman filter of the ball, state (x, y, vx, vy) in the team frame.

    Call :meth:`predict` once per server cycle and :meth:`update_vision`
    when a vision frame shows the ball. ``counters`` counts vision updates,
    gate events (maneuvers), maneuvers found to be outliers, and heard
    reports fused, stale, gated and re-initializing the track.
    """

    def __init__(self, params: BallTrackerParams | None = None) -> None:
        self.params = params or BallTrackerParams()
        self.model = self.params.model
        self._gate = self.params.gate_nis
        self._kf = KalmanFilter(dim_x=4, dim_z=2)
        self._kf.F = self.model.transition_matrix(1)
        self._kf.Q = self.model.process_noise(self.params.accel_noise_sd_mps2)
        self._kf.H = np.hstack((np.eye(2), np.zeros((2, 2))))
        self._kf.B = np.array([[self.model.cycle_s, 0.0], [0.0, self.model.cycle_s], [1.0, 0.0], [0.0, 1.0]])
        self._initialized = False
        self._cycles = 0  # cycles predicted since construction
        self._last_update_cycle = 0  # any accepted measurement
        self._last_vision: tuple[int, np.ndarray] | None = None  # (cycle, z) of the last vision position
        # (x, P) of the track as it was before the last maneuver, predicted on until the next frame.
        self._before_maneuver: tuple[np.ndarray, np.ndarray] | None = None
        # (content cycle, z, sd) of the last report the gate refused while the own vision was recent.
        self._gated_report: tuple[int, np.ndarray, float] | None = None
        self.counters = {
            "vision_updates": 0,
            "gate_events": 0,
            "outliers_rejected": 0,
            "reports_fused": 0,
            "reports_stale": 0,
            "reports_gated": 0,
            "reports_reinit": 0,
            "reports_maneuver": 0,
        }

    # -- read-out ------------------------------------------------------------------
    @property
    def initialized(self) -> bool:
        return self._initialized

    @property
    def state(self) -> np.ndarray:
        """(x, y, vx, vy), a copy."""
        return self._kf.x[:, 0].copy()

    @property
    def cov(self) -> np.ndarray:
        """4x4 covariance of the state, a copy."""
        return self._kf.P.copy()

    @property
    def age_s(self) -> float:
        """Seconds since the last accepted measurement (vision or report)."""
        return (self._cycles - self._last_update_cycle) * self.model.cycle_s

    @property
    def vision_age_s(self) -> float:
        """Seconds since the agent's own vision last gave a position (inf if never)."""
        if self._last_vision is None:
            return math.inf
        return (self._cycles - self._last_vision[0]) * self.model.cycle_s

    # -- time update ---------------------------------------------------------------
    def predict(self, cycles: int = 1) -> None:
        """Advance the filter by ``cycles`` server cycles (>= 0)."""
        if cycles < 0:
            raise TrackerInputError(f"cannot predict a negative number of cycles ({cycles})")
        for _ in range(cycles):
            self._cycles += 1
            if not self._initialized:
                continue
            u = np.array(self.model.friction_velocity_change(self._kf.x[2, 0], self._kf.x[3, 0]))
            self._kf.predict(u=u.reshape(2, 1) if u.any() else None)
            if self._before_maneuver is not None:
                x, p = self._before_maneuver
                self._before_maneuver = (self.model.step(x), self._kf.F @ p @ self._kf.F.T + self._kf.Q)

    def extrapolate(self, cycles: int) -> tuple[np.ndarray, np.ndarray]:
        """State and covariance ``cycles`` ahead, without changing the filter."""
        x, p = self.state, self.cov
        f, q = self._kf.F, self._kf.Q
        for _ in range(max(int(cycles), 0)):
            x = self.model.step(x)
            p = f @ p @ f.T + q
        return x, p

    # -- measurement updates ---------------------------------------------------------
    def _start(self, z: np.ndarray, r: np.ndarray, velocity: np.ndarray, velocity_sd: float) -> None:
        self._kf.x = np.array([[z[0]], [z[1]], [velocity[0]], [velocity[1]]])
        p = np.zeros((4, 4))
        p[:2, :2] = r
        p[2, 2] = p[3, 3] = velocity_sd**2
        self._kf.P = p
        self._initialized = True

    def _nis(self, z: np.ndarray, h: np.ndarray, r: np.ndarray,
             x: np.ndarray | None = None, p: np.ndarray | None = None) -> float:
        """Normalized innovation squared of ``z`` against the filter (or the given x, P)."""
        x = self._kf.x[:, 0] if x is None else x
        p = self._kf.P if p is None else p
        y = z - h @ x
        s = h @ p @ h.T + r
        return float(y @ np.linalg.solve(s, y))

    def update_vision(self, z: np.ndarray, r: np.ndarray) -> str:
        """Fuse a ball position seen by the agent, in this cycle.

        ``z``: (x, y) in the team frame (m); ``r``: its 2x2 covariance (m^2).
        Returns ``"init"``, ``"update"``, ``"maneuver"`` (the gate fired and
        the velocity was re-initialized) or ``"outlier"`` (the previous
        maneuver was an outlier: the track from before it is restored and
        updated).
        """
        z = np.asarray(z, dtype=float).reshape(2)
        _check_finite("ball measurement", *z)
        r = _check_cov2("ball measurement covariance", r)
        previous = self._last_vision
        self._last_vision = (self._cycles, z.copy())
        self._gated_report = None  # the own eyes are fresher than any pair of reports
        self._last_update_cycle = self._cycles
        self.counters["vision_updates"] += 1
        if not self._initialized:
            self._start(z, r, np.zeros(2), self.params.init_velocity_sd_mps)
            return "init"
        before, self._before_maneuver = self._before_maneuver, None
        if self._nis(z, self._kf.H, r) <= self._gate:
            self._kf.update(z, R=r)
            return "update"
        if before is not None and self._nis(z, self._kf.H, r, *before) <= self._gate:
            self.counters["outliers_rejected"] += 1
            self._kf.x = before[0].reshape(4, 1).copy()
            self._kf.P = before[1].copy()
            self._kf.update(z, R=r)
            return "outlier"
        # A maneuver: the ball was kicked or bounced since the last frame.
        self.counters["gate_events"] += 1
        self._before_maneuver = (self._kf.x[:, 0].copy(), self._kf.P.copy())
        velocity = self._kf.x[2:, 0].copy()
        if previous is not None:
            gap = self._cycles - previous[0]
            if 0 < gap * self.model.cycle_s <= self.params.reinit_max_gap_s:
                velocity = self.model.end_velocity(z - previous[1], gap)
        self._start(z, r, velocity, self.params.reinit_velocity_sd_mps)
        return "maneuver"

    def update_report(self, x: float, y: float, age_s: float, sd_m: float) -> bool:
        """Fuse a teammate's heard ball position; True if it was used.

        ``(x, y)``: the ball in our team frame (m) ``age_s`` seconds ago,
        isotropic sd ``sd_m`` (m). Dropped and counted when older than
        ``max_report_age_s`` (``reports_stale``) or outside the gate
        (``reports_gated``) while the own vision is recent, unless it agrees
        with the gated report before it (``reports_maneuver``, class
        docstring of :class:`BallTrackerParams`); a gated report
        re-initializes a track the own vision has not confirmed for
        ``own_vision_trust_s`` (``reports_reinit``).
        """
        _check_finite("ball report", x, y, age_s, sd_m)
        if age_s < 0.0:
            raise TrackerInputError(f"report age must be >= 0 s, got {age_s}")
        if sd_m <= 0.0:
            raise TrackerInputError(f"report sd must be > 0 m, got {sd_m}")
        if age_s > self.params.max_report_age_s:
            self.counters["reports_stale"] += 1
            return False
        z = np.array([x, y])
        age_cycles = int(round(age_s / self.model.cycle_s))
        h, extra_var = delayed_position_model(self.model, age_cycles, self.params.accel_noise_sd_mps2)
        r = np.eye(2) * (sd_m**2 + extra_var)
        gated, self._gated_report = self._gated_report, None
        if not self._initialized:
            self._start(z, r, np.zeros(2), self.params.init_velocity_sd_mps)
        elif self._nis(z, h, r) <= self._gate:
            # With H given, filterpy takes z as it comes: a flat z would broadcast against H x (2, 1) into a
            # 2x2 residual, and the y axis would be corrected by x - y.
            self._kf.update(z.reshape(2, 1), R=r, H=h)
        elif self.vision_age_s <= self.params.own_vision_trust_s:
            velocity = self._agreeing_velocity(gated, z, sd_m, age_cycles)
            if velocity is None:
                self._gated_report = (self._cycles - age_cycles, z, sd_m)
                self.counters["reports_gated"] += 1
                return False
            # Two teammates agree on a ball our own eyes last saw elsewhere: it was kicked meanwhile.
            self.counters["reports_maneuver"] += 1
            now = np.concatenate((z, velocity))
            for _ in range(age_cycles):
                now = self.model.step(now)
            self._start(now[:2], r, now[2:], self.params.reinit_velocity_sd_mps)
        else:
            self.counters["reports_reinit"] += 1
            self._start(z, r, np.zeros(2), self.params.init_velocity_sd_mps)
        self._last_update_cycle = self._cycles
        self.counters["reports_fused"] += 1
        return True

    def _agreeing_velocity(self, gated: tuple[int, np.ndarray, float] | None, z: np.ndarray, sd_m: float,
                           age_cycles: int) -> np.ndarray | None:
        """The ball's velocity at ``z``'s time (m/s) from the gated report before it, if the two agree; else None."""
        if gated is None:
            return None
        cycle, z0, sd0 = gated
        gap = self._cycles - age_cycles - cycle
        if not 0 < gap * self.model.cycle_s <= self.params.reinit_max_gap_s:
            return None
        reach = self.params.report_agreement_speed_mps * gap * self.model.cycle_s + 3.0 * math.hypot(sd_m, sd0)
        if math.hypot(*(z - z0)) > reach:
            return None
        return self.model.end_velocity(z - z0, gap)


# --- the finite-difference baseline ---------------------------------------------------


class FiniteDifferenceBall:
    """Baseline: the latest seen position, velocity by finite difference over the last frames.

    Velocity = (z_newest - z_oldest) / (t_newest - t_oldest) over the last
    ``window_frames`` vision positions (2 = the last two frames); between
    frames the position is extrapolated along it, without decay. Heard
    reports only start the track (a baseline has no fusion). Covariances are
    those of the raw differences: R for the position, 2R/T^2 for the velocity.
    """

    def __init__(self, cycle_s: float = 0.02, window_frames: int = 3) -> None:
        if window_frames < 2:
            raise ValueError(f"window_frames must be >= 2, got {window_frames}")
        self.cycle_s = cycle_s
        self.window_frames = window_frames
        self._cycles = 0
        self._frames: list[tuple[int, np.ndarray, np.ndarray]] = []  # (cycle, z, r)
        self._last_update_cycle = 0
        self.counters = {"vision_updates": 0, "gate_events": 0, "outliers_rejected": 0, "reports_fused": 0,
                         "reports_stale": 0, "reports_gated": 0, "reports_reinit": 0}

    @property
    def initialized(self) -> bool:
        return bool(self._frames)

    def _velocity(self) -> tuple[np.ndarray, np.ndarray]:
        if len(self._frames) < 2:
            return np.zeros(2), np.eye(2) * 4.0
        (c0, z0, r0), (c1, z1, r1) = self._frames[0], self._frames[-1]
        span = (c1 - c0) * self.cycle_s
        return (z1 - z0) / span, (r0 + r1) / span**2

    def _at(self, cycles_ahead: int) -> tuple[np.ndarray, np.ndarray]:
        c1, z1, r1 = self._frames[-1]
        v, rv = self._velocity()
        t = (self._cycles + cycles_ahead - c1) * self.cycle_s
        x = np.concatenate((z1 + v * t, v))
        p = np.zeros((4, 4))
        p[:2, :2] = r1 + rv * t * t
        p[2:, 2:] = rv
        p[:2, 2:] = p[2:, :2] = rv * t
        return x, p

    @property
    def state(self) -> np.ndarray:
        return self._at(0)[0]

    @property
    def cov(self) -> np.ndarray:
        return self._at(0)[1]

    @property
    def age_s(self) -> float:
        return (self._cycles - self._last_update_cycle) * self.cycle_s

    def predict(self, cycles: int = 1) -> None:
        if cycles < 0:
            raise TrackerInputError(f"cannot predict a negative number of cycles ({cycles})")
        self._cycles += cycles

    def extrapolate(self, cycles: int) -> tuple[np.ndarray, np.ndarray]:
        return self._at(max(int(cycles), 0))

    def update_vision(self, z: np.ndarray, r: np.ndarray) -> str:
        z = np.asarray(z, dtype=float).reshape(2)
        _check_finite("ball measurement", *z)
        r = _check_cov2("ball measurement covariance", r)
        started = not self._frames
        self._frames.append((self._cycles, z, r))
        del self._frames[: -self.window_frames]
        self._last_update_cycle = self._cycles
        self.counters["vision_updates"] += 1
        return "init" if started else "update"

    def update_report(self, x: float, y: float, age_s: float, sd_m: float) -> bool:
        _check_finite("ball report", x, y, age_s, sd_m)
        if age_s < 0.0 or sd_m <= 0.0:
            raise TrackerInputError(f"report needs age >= 0 and sd > 0, got age {age_s}, sd {sd_m}")
        if self._frames:
            return False
        self._frames.append((self._cycles, np.array([x, y]), np.eye(2) * sd_m**2))
        self._last_update_cycle = self._cycles
        self.counters["reports_fused"] += 1
        return True
