"""A rolling ball's path and where a walking player meets it (the Hero vote and the Hero's walk share it).

Frame: any ground-plane frame (metres, seconds). The ball slows as
``dv/dt = -k v`` (``k`` the speed decay, 1/s; 1.05 /s fitted to the real
server, :mod:`services.simulator.world`), so from ``b`` with velocity ``v``
it is at::

    b(t) = b + v (1 - exp(-k t)) / k        and stops at   b + v / k.

A player at ``p`` walking at ``s`` m/s meets it at ``b(t*)``, ``t*`` the
earliest time at which it can stand there::

    t* = min { t >= 0 : |b(t) - p| <= s t }

found on a grid of ``step_s`` and interpolated linearly inside the step
where ``s t - |b(t) - p|`` turns positive. A ball rolling toward the
player is met on its way; one that outruns it, where it stops; a ball
lying still, where it lies. No meeting within ``max_s`` gives ``b(max_s)``
(98.5 % of the roll at 4 s), and ``max_s = 0`` gives the ball as it is now.

The fixed point of ``t = |b(t) - p| / s`` would be simpler, but for a
ball faster than the walk coming toward the player the iteration swings
between both sides of the meeting instead of converging to it.
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = ["BALL_DECAY_PER_S", "rolled", "meeting_times", "meeting_points"]

#: the ball's speed decay k (1/s) the agents assume: the real server's, fitted (the embedded server uses it too)
BALL_DECAY_PER_S = 1.05


def rolled(ball: np.ndarray, velocity: np.ndarray, t: np.ndarray | float, decay_per_s: float) -> np.ndarray:
    """Where the ball is after ``t`` s: shape ``t.shape + (2,)`` ((2,) for a scalar ``t``)."""
    if not decay_per_s > 0.0:
        raise ValueError(f"the ball's speed decay must be > 0 /s, got {decay_per_s}")
    f = -np.expm1(-decay_per_s * np.asarray(t, dtype=float)) / decay_per_s
    return np.asarray(ball, dtype=float) + np.multiply.outer(f, np.asarray(velocity, dtype=float))


@functools.lru_cache(maxsize=16)
def _time_grid(max_s: float, step_s: float, decay_per_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The meeting search's times (s) and how far along its roll the ball is at each (:func:`rolled`'s factor).

    The same for every call with these parameters (read-only arrays).
    """
    if not decay_per_s > 0.0:
        raise ValueError(f"the ball's speed decay must be > 0 /s, got {decay_per_s}")
    steps = int(np.ceil(max_s / step_s - 1e-9))
    t = np.linspace(0.0, steps * step_s, steps + 1) if steps else np.zeros(1)
    t = np.minimum(t, max_s)
    f = -np.expm1(-decay_per_s * t) / decay_per_s
    t.flags.writeable = False
    f.flags.writeable = False
    return t, f


def meeting_times(
    xy: np.ndarray, ball: np.ndarray, velocity: np.ndarray, walk_speed_mps: float, decay_per_s: float,
    max_s: float = 4.0, step_s: float = 0.05,
) -> np.ndarray:
    """(n,): the time ``t*`` (s) at which each player at ``xy`` (n, 2) walking at ``walk_speed_mps`` meets the ball.

    ``max_s`` when it does not within ``max_s`` (module docstring).
    """
    if not walk_speed_mps > 0.0:
        raise ValueError(f"walk speed must be > 0 m/s, got {walk_speed_mps}")
    if not (max_s >= 0.0 and step_s > 0.0):
        raise ValueError(f"need max_s >= 0 s and step_s > 0 s, got {max_s}, {step_s}")
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    t, f = _time_grid(max_s, step_s, decay_per_s)
    path = np.asarray(ball, dtype=float) + np.multiply.outer(f, np.asarray(velocity, dtype=float))  # (m, 2)
    gap = walk_speed_mps * t[None, :] - np.hypot(path[None, :, 0] - xy[:, None, 0], path[None, :, 1] - xy[:, None, 1])
    reached = gap >= 0.0
    first = np.where(reached.any(axis=1), reached.argmax(axis=1), len(t) - 1)
    # Inside the step that reaches the ball: where the linear interpolation of the gap crosses zero.
    prev = np.maximum(first - 1, 0)
    rows = np.arange(len(xy))
    g0, g1 = gap[rows, prev], gap[rows, first]
    frac = np.where((first > 0) & (g1 > g0) & reached[rows, first], -g0 / np.where(g1 > g0, g1 - g0, 1.0), 1.0)
    return t[prev] + np.clip(frac, 0.0, 1.0) * (t[first] - t[prev])


def meeting_points(
    xy: np.ndarray, ball: np.ndarray, velocity: np.ndarray, walk_speed_mps: float, decay_per_s: float,
    max_s: float = 4.0, step_s: float = 0.05,
) -> np.ndarray:
    """(n, 2): where each player at ``xy`` (n, 2) walking at ``walk_speed_mps`` meets the ball (module docstring)."""
    t_meet = meeting_times(xy, ball, velocity, walk_speed_mps, decay_per_s, max_s, step_s)
    return rolled(ball, velocity, t_meet, decay_per_s)
