"""The Hero vote: who takes the ball, chosen by a weighted vote over the team channel (paper, Section 4).

Every agent scores itself and each teammate it knows about by a *cost*, the
estimated time (seconds) that player needs to be behind the ball ready to
play it toward the opponent goal, then votes for the cheapest with a weight
in (0, 1) that says how sure it is. Votes travel in bytes 19-20 of the team
message; the Hero is the weighted tally of the fresh votes.

Frame: the team frame (own goal at negative x), metres, seconds, radians.

Cost (the paper's six criteria)
-------------------------------
``ball`` is where the candidate meets the ball (:func:`shared.ball_roll.meeting_points`
at ``walk_speed_mps``, from the voter's ball velocity): a ball lying still
is met where it lies, a rolling one where it will be when the candidate
gets there, so after a kick the vote goes at once to the player the ball
rolls to, not to the kicker it is rolling away from nor to a player it
passes on its way. ``target`` is the point the ball is played to (the
opponent goal's centre); ``u`` the unit vector from that ball to it; the
approach point ``P = ball - r u`` lies ``r = approach_m`` behind the ball. A player at
``A`` with heading ``theta`` (unknown heading: assumed to face the ball, as
formation players do) needs::

    time = path / walk_speed + turn / turn_speed  [+ get_up_s when fallen]

``path`` is the shortest walk from A to P around the disc of radius r about
the ball (P is on its rim): with ``a = A - ball``, ``phi`` the angle between
``a`` and ``-u``, and ``alpha = acos(r / |a|)``::

    path = |A - P|                                      if |a| <= r or phi <= alpha
         = sqrt(|a|^2 - r^2) + r (phi - alpha)           otherwise (tangent, then the arc)

``turn`` = |turn to the first leg's direction| + |turn from the arrival
direction to u|. Behind the ball the walk is straight and the turns small;
in front of it the player walks around the ball and arrives sideways
(an extra pi/2): *players in front of the ball need extra time for turning*.
Then::

    cost = time + unseen_ball_penalty_s   if the player does not see the ball (unknown: no penalty)
                - hero_bonus_s            if it is the Hero elected in the last cycle (hysteresis)
         = inf                            for the goalie (unum 1) while the ball is outside
                                          the own penalty area (it must not leave its goal)

The vote goes to the cheapest candidate, ties to the lowest unum.

Weight
------
The product of four confidences, each in (0, 1], clipped to
``[min_weight, max_weight]``::

    w = q_pose * q_ball * q_reports * q_margin
    q_pose    = the voter's localizer confidence (already computed from its pose covariance,
                so the covariance is not counted twice)
    q_ball    = 2^(-ball_age / ball_half_life_s) / (1 + sd_ball^2 / ball_sd_ref_m^2)
    q_reports = 2^(-age / report_half_life_s), age = the older of the two players compared
                (the winner and the runner-up; 0 for the voter itself)
    q_margin  = 1 - exp(-(cost_2 - cost_1) / margin_scale_s)  (1 without a runner-up)

Tally
-----
Each voter's latest vote counts ``w * 2^(-age / half_life_s) * q_ball_moved``
for its hero; votes older than ``max_age_s`` do not count. ``q_ball_moved =
exp(-d^2 / (2 moved_ball_sd_m^2))``, ``d`` the distance from the ball in the
vote's own message to the team's latest ball (:func:`reference_ball`: seen
first, then youngest, then lowest sender, all from the same messages): a vote
cast on a ball that has since been kicked elsewhere says little about who
should take it now, and without the discount the team follows a kick only
after about four new votes (0.15 s) have outweighed the old ones.

The Hero is the unum with the largest total; totals within ``tie_tolerance`` of the best are
ties, broken to the lowest unum. :func:`tally` sums in voter order, so the
result (bit for bit) does not depend on the order of the votes.

Agreement. Every teammate hears the same messages in the same cycle and
computes the same ages from the slot counters, so if each agent tallies the
latest *message* of every player -- its own vote included as it was *sent*
(quantized like the codec, :func:`quantize_weight`, aged since its slot) --
all agents tally the same set and elect the same Hero. Counting one's own
fresh, unsent vote instead would make each agent's tally slightly different.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from shared import ball_roll
from shared.field import GOALIE_UNUM, FieldModel
from shared.schemas import BallEstimate, PlayerEstimate, Pose, TeamReport
from shared.team_message import WEIGHT_LEVELS

__all__ = [
    "VoteError",
    "VoteParams",
    "PlayerView",
    "BallView",
    "Vote",
    "time_to_ball",
    "times_to_ball",
    "hero_costs",
    "choose_vote",
    "quantize_weight",
    "tally_totals",
    "tally",
    "votes_from_reports",
    "reference_ball",
    "nearest_hero",
    "HeroElection",
    "GOALIE_UNUM",
]



class VoteError(ValueError):
    """Bad input to the vote (a duplicate voter, a weight outside [0, 1], a non-finite position, ...)."""


@dataclass(frozen=True)
class VoteParams:
    """Speeds, penalties and confidence scales of the vote (m, s, rad, m/s, rad/s)."""

    walk_speed_mps: float = 0.7
    turn_speed_rps: float = 2.0
    #: the approach point is this far behind the ball; also the radius walked around it
    approach_m: float = 0.25
    #: a fallen player first gets up (the embedded server's get-up takes 2 s) and steadies
    get_up_s: float = 3.0
    unseen_ball_penalty_s: float = 1.0
    hero_bonus_s: float = 0.5
    #: the goalie is a candidate while the ball is in the own penalty area grown by this
    goalie_area_margin_m: float = 0.0
    ball_half_life_s: float = 1.0
    ball_sd_ref_m: float = 0.5
    report_half_life_s: float = 0.5
    margin_scale_s: float = 0.5
    min_weight: float = 0.02
    max_weight: float = 0.98
    #: tally: a vote's weight halves every half_life_s; older than max_age_s it is dropped
    #: (1.2 s stays below the slot counter's 1.28 s wrap). Eleven players speak in turn over 0.44 s, so
    #: with 0.2 s the last few votes decide: the team follows a kick within ~0.1 s instead of ~0.25 s.
    half_life_s: float = 0.2
    max_age_s: float = 1.2
    #: a vote cast on a ball this far from the team's latest one counts exp(-1/2) as much (0: no discount)
    moved_ball_sd_m: float = 0.5
    tie_tolerance: float = 1e-9
    #: the rolling ball (:mod:`shared.ball_roll`): speed decay (1/s), the longest look ahead (s; 0: the
    #: ball as it is now, the cost of sessions 1-6) and its time step (s)
    ball_decay_per_s: float = ball_roll.BALL_DECAY_PER_S
    intercept_max_s: float = 4.0
    intercept_step_s: float = 0.05

    def __post_init__(self) -> None:
        for name in (
            "walk_speed_mps", "turn_speed_rps", "ball_half_life_s", "ball_sd_ref_m",
            "report_half_life_s", "margin_scale_s", "half_life_s", "max_age_s", "ball_decay_per_s",
            "intercept_step_s",
        ):  # fmt: skip
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise VoteError(f"{name} must be > 0, got {v}")
        for name in ("approach_m", "get_up_s", "unseen_ball_penalty_s", "hero_bonus_s",
                     "goalie_area_margin_m", "tie_tolerance", "moved_ball_sd_m", "intercept_max_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise VoteError(f"{name} must be >= 0, got {v}")
        if not 0.0 < self.min_weight <= self.max_weight < 1.0:
            raise VoteError(f"need 0 < min_weight <= max_weight < 1, got {self.min_weight}, {self.max_weight}")


_DEFAULT = VoteParams()


@dataclass(frozen=True)
class PlayerView:
    """What a voter believes about one candidate (itself or a teammate).

    ``theta``: heading (rad), None when unknown (a heard teammate).
    ``sees_ball``: None when unknown (a teammate seen but not heard).
    ``age_s``: age of the information (0 for the voter itself).
    ``confidence``: localization confidence in [0, 1].
    """

    unum: int
    x: float
    y: float
    theta: float | None = None
    fallen: bool = False
    sees_ball: bool | None = None
    age_s: float = 0.0
    confidence: float = 1.0

    def __post_init__(self) -> None:
        if isinstance(self.unum, bool) or not isinstance(self.unum, (int, np.integer)) or self.unum < 1:
            raise VoteError(f"unum must be an int >= 1, got {self.unum!r}")
        if not (math.isfinite(self.x) and math.isfinite(self.y)):
            raise VoteError(f"player {self.unum}: position must be finite, got ({self.x}, {self.y})")
        if self.theta is not None and not math.isfinite(self.theta):
            raise VoteError(f"player {self.unum}: heading must be finite or None, got {self.theta}")
        if not (math.isfinite(self.age_s) and self.age_s >= 0.0):
            raise VoteError(f"player {self.unum}: age must be >= 0 s, got {self.age_s}")
        if not 0.0 <= self.confidence <= 1.0:
            raise VoteError(f"player {self.unum}: confidence must be in [0, 1], got {self.confidence}")

    @classmethod
    def from_pose(cls, pose: Pose, fallen: bool, sees_ball: bool) -> "PlayerView":
        """The voter itself, from its localizer's pose."""
        return cls(pose.agent.unum, pose.x, pose.y, pose.theta, bool(fallen), bool(sees_ball), 0.0,
                   min(max(pose.confidence, 0.0), 1.0))

    @classmethod
    def from_report(cls, report: TeamReport, age_s: float | None = None) -> "PlayerView | None":
        """A teammate from its heard message (None without a position); ``age_s`` defaults to the report's."""
        if report.position is None:
            return None
        return cls(
            report.sender, report.position[0], report.position[1], None, report.fallen, report.sees_ball,
            report.age_s if age_s is None else age_s, 1.0 if report.position_confident else 0.5,
        )

    @classmethod
    def from_estimate(cls, estimate: PlayerEstimate) -> "PlayerView | None":
        """A teammate from the voter's own tracker (None when lost); fallen and ball sight unknown."""
        if estimate.lost or not estimate.teammate:
            return None
        return cls(estimate.unum, estimate.x, estimate.y, None, False, None, estimate.age_s, 1.0)


@dataclass(frozen=True)
class BallView:
    """The voter's ball: position (m), age (s), position sd (m; None when the tracker gave no covariance), velocity (m/s)."""

    x: float
    y: float
    age_s: float = 0.0
    sd_m: float | None = None
    vx: float = 0.0
    vy: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.x) and math.isfinite(self.y)):
            raise VoteError(f"ball position must be finite, got ({self.x}, {self.y})")
        if not (math.isfinite(self.vx) and math.isfinite(self.vy)):
            raise VoteError(f"ball velocity must be finite, got ({self.vx}, {self.vy})")
        if not (math.isfinite(self.age_s) and self.age_s >= 0.0):
            raise VoteError(f"ball age must be >= 0 s, got {self.age_s}")
        if self.sd_m is not None and not (math.isfinite(self.sd_m) and self.sd_m >= 0.0):
            raise VoteError(f"ball sd must be >= 0 m, got {self.sd_m}")

    @classmethod
    def from_estimate(cls, ball: BallEstimate) -> "BallView":
        """From the tracker: sd = sqrt of the mean of the x and y variances of its 4x4 covariance."""
        sd = None
        if len(ball.cov) >= 6:
            sd = math.sqrt(max((ball.cov[0] + ball.cov[5]) / 2.0, 0.0))
        return cls(ball.x, ball.y, ball.age_s, sd, ball.vx, ball.vy)

    @property
    def xy(self) -> tuple[float, float]:
        return (self.x, self.y)

    @property
    def velocity(self) -> tuple[float, float]:
        return (self.vx, self.vy)


@dataclass(frozen=True)
class Vote:
    """``voter`` votes ``hero`` with ``weight`` in [0, 1]; ``age_s`` how old the vote is now."""

    voter: int
    hero: int
    weight: float
    age_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("voter", "hero"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise VoteError(f"{name} must be an unum >= 1, got {v!r}")
        if not 0.0 <= self.weight <= 1.0:  # refuses NaN too
            raise VoteError(f"vote weight must be in [0, 1], got {self.weight}")
        if not (math.isfinite(self.age_s) and self.age_s >= 0.0):
            raise VoteError(f"vote age must be >= 0 s, got {self.age_s}")


# --- time to the ball --------------------------------------------------------------------
def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def times_to_ball(
    xy: np.ndarray,
    theta: np.ndarray,
    fallen: np.ndarray,
    ball_xy: Sequence[float],
    target_xy: Sequence[float],
    params: VoteParams | None = None,
) -> np.ndarray:
    """Vectorized :func:`time_to_ball`: ``xy`` (N, 2); ``theta`` (N,), NaN = faces the ball; ``fallen`` (N,).

    ``ball_xy``: one ball (2,) for every candidate, or one per candidate (N, 2)
    (each one's meeting point with a rolling ball).
    """
    p = params or _DEFAULT
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    theta = np.asarray(theta, dtype=float).reshape(-1)
    fallen = np.asarray(fallen, dtype=bool).reshape(-1)
    ball = np.broadcast_to(np.asarray(ball_xy, dtype=float), xy.shape)
    target = np.asarray(target_xy, dtype=float).reshape(2)
    if not (np.all(np.isfinite(xy)) and np.all(np.isfinite(ball)) and np.all(np.isfinite(target))):
        raise VoteError("positions, ball and target must be finite")
    if len(xy) <= _FEW_CANDIDATES:
        return np.array([
            _time_to_ball(px, py, th, down, bx, by, target[0], target[1], p)
            for (px, py), th, down, (bx, by) in zip(xy.tolist(), theta.tolist(), fallen.tolist(), ball.tolist())
        ])
    to_target = target - ball
    dist_target = np.hypot(to_target[:, 0], to_target[:, 1])[:, None]
    u = np.where(dist_target > 1e-9, to_target / np.maximum(dist_target, 1e-12), np.array([1.0, 0.0]))
    aim = np.arctan2(u[:, 1], u[:, 0])
    r = p.approach_m
    approach = ball - r * u

    a = xy - ball  # ball -> player
    da = np.hypot(a[:, 0], a[:, 1])
    # phi: angle between a and -u (0 = straight behind the ball).
    cos_phi = np.clip(np.einsum("ij,ij->i", a, -u) / np.maximum(da, 1e-12), -1.0, 1.0)
    phi = np.arccos(cos_phi)
    alpha = np.arccos(np.clip(r / np.maximum(da, 1e-12), -1.0, 1.0))
    around = (da > r) & (phi > alpha)

    to_p = approach - xy
    straight = np.hypot(to_p[:, 0], to_p[:, 1])
    tangent = np.sqrt(np.maximum(da**2 - r**2, 0.0))
    path = np.where(around, tangent + r * (phi - alpha), straight)

    # First leg direction: straight at P, or along the tangent to the circle on P's side.
    straight_dir = np.arctan2(to_p[:, 1], to_p[:, 0])
    angle_a = np.arctan2(a[:, 1], a[:, 0])
    angle_p = np.arctan2(-u[:, 1], -u[:, 0])
    side = np.sign(_wrap(angle_p - angle_a))  # the way round to P: +1 counter-clockwise
    side = np.where(side == 0.0, 1.0, side)
    tangent_point_angle = angle_a + side * alpha
    t_pt = ball + r * np.column_stack((np.cos(tangent_point_angle), np.sin(tangent_point_angle)))
    tangent_dir = np.arctan2(t_pt[:, 1] - xy[:, 1], t_pt[:, 0] - xy[:, 0])
    first_dir = np.where(around, tangent_dir, straight_dir)
    # Arrival: along the straight leg, or tangent to the circle at P (perpendicular to u).
    arrive_dir = np.where(around, angle_p + side * np.pi / 2.0, straight_dir)
    near = straight < 1e-6  # already at P: only the final turn to u
    heading = np.where(np.isnan(theta), np.arctan2(-a[:, 1], -a[:, 0]), theta)
    turn = np.where(
        near,
        np.abs(_wrap(aim - heading)),
        np.abs(_wrap(first_dir - heading)) + np.abs(_wrap(aim - arrive_dir)),
    )
    return path / p.walk_speed_mps + turn / p.turn_speed_rps + np.where(fallen, p.get_up_s, 0.0)


#: up to a team of candidates the times are computed one by one in floats (numpy's per-call cost
#: is most of the time for so few), beyond it vectorized
_FEW_CANDIDATES = 16


def _wrap1(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _time_to_ball(px: float, py: float, theta: float, fallen: bool, bx: float, by: float, tx: float, ty: float,
                  p: VoteParams) -> float:
    """:func:`times_to_ball` of one candidate, the same steps in floats."""
    to_tx, to_ty = tx - bx, ty - by
    dist_target = math.hypot(to_tx, to_ty)
    if dist_target > 1e-9:
        d = max(dist_target, 1e-12)
        ux, uy = to_tx / d, to_ty / d
    else:
        ux, uy = 1.0, 0.0
    aim = math.atan2(uy, ux)
    r = p.approach_m
    apx, apy = bx - r * ux, by - r * uy
    ax, ay = px - bx, py - by  # ball -> player
    da = math.hypot(ax, ay)
    cos_phi = min(max((ax * -ux + ay * -uy) / max(da, 1e-12), -1.0), 1.0)
    phi = math.acos(cos_phi)
    alpha = math.acos(min(max(r / max(da, 1e-12), -1.0), 1.0))
    around = da > r and phi > alpha
    to_px, to_py = apx - px, apy - py
    straight = math.hypot(to_px, to_py)
    tangent = math.sqrt(max(da**2 - r**2, 0.0))
    path = tangent + r * (phi - alpha) if around else straight
    straight_dir = math.atan2(to_py, to_px)
    angle_a = math.atan2(ay, ax)
    angle_p = math.atan2(-uy, -ux)
    w = _wrap1(angle_p - angle_a)
    side = 1.0 if w >= 0.0 else -1.0  # the way round to P: +1 counter-clockwise (and on it)
    if around:
        tangent_point_angle = angle_a + side * alpha
        t_px, t_py = bx + r * math.cos(tangent_point_angle), by + r * math.sin(tangent_point_angle)
        first_dir = math.atan2(t_py - py, t_px - px)
        arrive_dir = angle_p + side * math.pi / 2.0
    else:
        first_dir = arrive_dir = straight_dir
    heading = math.atan2(-ay, -ax) if math.isnan(theta) else theta
    if straight < 1e-6:
        turn = abs(_wrap1(aim - heading))
    else:
        turn = abs(_wrap1(first_dir - heading)) + abs(_wrap1(aim - arrive_dir))
    return path / p.walk_speed_mps + turn / p.turn_speed_rps + (p.get_up_s if fallen else 0.0)


def time_to_ball(
    view: PlayerView,
    ball_xy: Sequence[float],
    target_xy: Sequence[float],
    params: VoteParams | None = None,
) -> float:
    """Seconds ``view`` needs to stand behind the ball facing ``target_xy`` (module docstring)."""
    theta = math.nan if view.theta is None else view.theta
    return float(times_to_ball(np.array([[view.x, view.y]]), np.array([theta]), np.array([view.fallen]),
                               ball_xy, target_xy, params)[0])


def _ball_in_goalie_area(ball_xy: Sequence[float], field: FieldModel, margin: float) -> bool:
    bx, by = ball_xy
    return bx <= -field.half_length + field.penalty_depth + margin and abs(by) <= field.penalty_width / 2 + margin


def hero_costs(
    candidates: Sequence[PlayerView],
    ball: BallView,
    field: FieldModel,
    last_hero: int | None = None,
    params: VoteParams | None = None,
    target_xy: Sequence[float] | None = None,
) -> dict[int, float]:
    """Each candidate's cost (s; ``inf`` = not a candidate), by unum. ``target_xy``: default the opponent goal."""
    p = params or _DEFAULT
    unums = [c.unum for c in candidates]
    if len(set(unums)) != len(unums):
        raise VoteError(f"each candidate once, got unums {sorted(unums)}")
    if not candidates:
        return {}
    target = (field.opponent_goal_x, 0.0) if target_xy is None else target_xy
    xy = np.array([[c.x, c.y] for c in candidates])
    met = ball_roll.meeting_points(xy, np.array(ball.xy), np.array(ball.velocity), p.walk_speed_mps,
                                   p.ball_decay_per_s, p.intercept_max_s, p.intercept_step_s)
    times = times_to_ball(
        xy,
        np.array([math.nan if c.theta is None else c.theta for c in candidates]),
        np.array([c.fallen for c in candidates]),
        met, target, p,
    )
    goalie_may_play = _ball_in_goalie_area(ball.xy, field, p.goalie_area_margin_m)
    costs = {}
    for c, t in zip(candidates, times):
        cost = float(t)
        if c.sees_ball is False:
            cost += p.unseen_ball_penalty_s
        if last_hero is not None and c.unum == last_hero:
            cost -= p.hero_bonus_s
        if c.unum == GOALIE_UNUM and not goalie_may_play:
            cost = math.inf
        costs[int(c.unum)] = cost
    return costs


def choose_vote(
    me: PlayerView,
    mates: Sequence[PlayerView],
    ball: BallView | None,
    field: FieldModel,
    last_hero: int | None = None,
    params: VoteParams | None = None,
    target_xy: Sequence[float] | None = None,
) -> Vote | None:
    """``me``'s vote (age 0): the cheapest candidate of ``[me] + mates`` and the weight of the module docstring.

    None when the ball is unknown or no candidate is allowed (the goalie
    alone with the ball outside its area). Raises :class:`VoteError` for a
    teammate listed twice or under ``me``'s number.
    """
    p = params or _DEFAULT
    if ball is None:
        return None
    views = [me, *mates]
    costs = hero_costs(views, ball, field, last_hero, p, target_xy)
    ranked = sorted((c, u) for u, c in costs.items() if math.isfinite(c))
    if not ranked:
        return None
    best_cost, best = ranked[0]
    age = {v.unum: v.age_s for v in views}
    if len(ranked) > 1:
        runner_cost, runner = ranked[1]
        q_margin = -math.expm1(-(runner_cost - best_cost) / p.margin_scale_s)
        oldest = max(age[best], age[runner])
    else:
        q_margin, oldest = 1.0, age[best]
    q_reports = 2.0 ** (-oldest / p.report_half_life_s)
    q_ball = 2.0 ** (-ball.age_s / p.ball_half_life_s)
    if ball.sd_m is not None:
        q_ball /= 1.0 + (ball.sd_m / p.ball_sd_ref_m) ** 2
    weight = me.confidence * q_ball * q_reports * q_margin
    return Vote(int(me.unum), int(best), min(max(weight, p.min_weight), p.max_weight), 0.0)


# --- the tally -------------------------------------------------------------------------------
def quantize_weight(weight: float, levels: int = WEIGHT_LEVELS) -> float:
    """The weight a teammate decodes from our message: the centre ``(level + 0.5) / levels`` of its level.

    ``level = min(floor(weight * levels), levels - 1)``, as the codec's
    encoder (:class:`~shared.team_message.TeamCodec`, 16 levels); use it for
    the own vote so that our tally counts what the teammates heard.
    """
    if not 0.0 <= weight <= 1.0:
        raise VoteError(f"vote weight must be in [0, 1], got {weight}")
    level = min(int(weight * levels), levels - 1)
    return (level + 0.5) / levels


def _fresh(votes: Iterable[Vote], max_age_s: float) -> list[Vote]:
    votes = list(votes)
    voters = [v.voter for v in votes]
    if len(set(voters)) != len(voters):
        dup = sorted({u for u in voters if voters.count(u) > 1})
        raise VoteError(f"one vote per voter (its latest), voters {dup} appear more than once")
    # Sorted by voter: the float sums below are then independent of the input order.
    return sorted((v for v in votes if v.age_s <= max_age_s), key=lambda v: v.voter)


def tally_totals(votes: Iterable[Vote], half_life_s: float = _DEFAULT.half_life_s,
                 max_age_s: float = _DEFAULT.max_age_s) -> dict[int, float]:
    """Per hero, the sum of ``weight * 2^(-age / half_life_s)`` over the fresh votes (voter order)."""
    if not (math.isfinite(half_life_s) and half_life_s > 0.0 and max_age_s >= 0.0):
        raise VoteError(f"need half_life_s > 0 and max_age_s >= 0, got {half_life_s}, {max_age_s}")
    totals: dict[int, float] = {}
    for v in _fresh(votes, max_age_s):
        totals[int(v.hero)] = totals.get(int(v.hero), 0.0) + v.weight * 2.0 ** (-v.age_s / half_life_s)
    return totals


def tally(
    votes: Iterable[Vote],
    half_life_s: float = _DEFAULT.half_life_s,
    max_age_s: float = _DEFAULT.max_age_s,
    tie_tolerance: float = _DEFAULT.tie_tolerance,
) -> int | None:
    """The elected Hero: the largest decayed total; ties (within ``tie_tolerance``) to the lowest unum.

    None when no fresh vote has a positive weight. A pure function of the
    vote set: any order of the same votes gives the same Hero.
    """
    totals = tally_totals(votes, half_life_s, max_age_s)
    best = max(totals.values(), default=0.0)
    if best <= 0.0:
        return None
    return min(h for h, t in totals.items() if t >= best - tie_tolerance)


def reference_ball(reports: Iterable[TeamReport], now_cycle: int, cycle_s: float = 0.02) -> tuple[float, float] | None:
    """The ball every listener derives from the same ``reports``: seen first, then youngest, then lowest sender."""
    with_ball = [r for r in reports if r.ball is not None]
    if not with_ball:
        return None
    return min(with_ball, key=lambda r: (not r.sees_ball, r.age_s + (now_cycle - r.cycle) * cycle_s, r.sender)).ball


def votes_from_reports(
    reports: Iterable[TeamReport], now_cycle: int, cycle_s: float = 0.02, moved_ball_sd_m: float = 0.0
) -> list[Vote]:
    """The latest vote of each sender among ``reports``, aged to ``now_cycle``.

    Age now = the report's ``age_s`` when heard + ``(now_cycle - cycle) *
    cycle_s``. Per sender the youngest report counts (its latest message);
    reports without a vote are skipped, but a newer report without a vote
    still hides an older one with a vote (the sender withdrew it). With
    ``moved_ball_sd_m`` > 0 each weight is multiplied by ``q_ball_moved``
    (module docstring) against the :func:`reference_ball` of the latest
    reports.
    """
    if not (math.isfinite(moved_ball_sd_m) and moved_ball_sd_m >= 0.0):
        raise VoteError(f"moved_ball_sd_m must be >= 0, got {moved_ball_sd_m}")
    latest: dict[int, tuple[float, TeamReport]] = {}
    for r in reports:
        age = r.age_s + (now_cycle - r.cycle) * cycle_s
        if age < -1e-9:
            raise VoteError(f"report of player {r.sender} heard in cycle {r.cycle}, after now ({now_cycle})")
        held = latest.get(r.sender)
        if held is None or age < held[0]:
            latest[r.sender] = (max(age, 0.0), r)
    ref = reference_ball([r for _, r in latest.values()], now_cycle, cycle_s) if moved_ball_sd_m > 0.0 else None

    def weight(r: TeamReport) -> float:
        if ref is None or r.ball is None:
            return r.vote_weight
        d2 = (r.ball[0] - ref[0]) ** 2 + (r.ball[1] - ref[1]) ** 2
        return r.vote_weight * math.exp(-0.5 * d2 / moved_ball_sd_m**2)

    return [
        Vote(r.sender, r.vote_hero, weight(r), age)
        for _, (age, r) in sorted(latest.items())
        if r.vote_hero is not None
    ]


# --- the "nearest" profile ---------------------------------------------------------------------
def nearest_hero(me: PlayerView, mates: Sequence[PlayerView], ball_xy: Sequence[float]) -> int:
    """The unum of the candidate nearest the ball (Euclidean, ties to the lowest unum): no vote, no criteria.

    What most teams do: each agent is Hero when this returns its own unum.
    """
    views = [me, *mates]
    unums = [v.unum for v in views]
    if len(set(unums)) != len(unums):
        raise VoteError(f"each candidate once, got unums {sorted(unums)}")
    bx, by = (float(v) for v in ball_xy)
    if not (math.isfinite(bx) and math.isfinite(by)):
        raise VoteError(f"ball position must be finite, got ({bx}, {by})")
    return int(min(views, key=lambda v: (math.hypot(v.x - bx, v.y - by), v.unum)).unum)


class HeroElection:
    """One agent's Hero vote and election over the cycles.

    :meth:`vote` casts this cycle's vote with the hysteresis bonus for the
    Hero of the last election; :meth:`elect` tallies a vote set (see the
    module docstring for which set makes the team agree) and remembers the
    result as the last Hero.
    """

    def __init__(self, field: FieldModel, params: VoteParams | None = None) -> None:
        self.field = field
        self.params = params or _DEFAULT
        self.last_hero: int | None = None

    def vote(self, me: PlayerView, mates: Sequence[PlayerView], ball: BallView | None,
             target_xy: Sequence[float] | None = None) -> Vote | None:
        return choose_vote(me, mates, ball, self.field, self.last_hero, self.params, target_xy)

    def elect(self, votes: Iterable[Vote]) -> int | None:
        p = self.params
        self.last_hero = tally(votes, p.half_life_s, p.max_age_s, p.tie_tolerance)
        return self.last_hero

    def reset(self) -> None:
        self.last_hero = None
