"""rcssservermj's monitor stream (RSMP 1.0): the global time, the ball and the game state, parsed.

Each update is one S-expression ``((RSMP 1 0) <part> ...)``; the parts used
here (``rcsssmj/server/remote_monitor.py``, ``games/soccer/sim/
soccer_state_info.py`` in the installed package):

* ``((gt 1 0) <t>)`` — the simulation time, seconds; the agents' cycle of
  that update is ``round(t / 0.02)``.
* ``((gs 1 0)(time t)(half h)(score_left n)(score_right n)(play_mode i)
  [(team_left L)(team_right R)] ...)`` — the play mode as an index into
  the ``play_modes`` list of the full update's ``((ge 1 0) ...)`` part
  (that list is the server's ``PlayMode`` enum in order).
* ``((sg 1 0) full|diff (nd ...))`` — the scene graph. The world's bodies
  come in a fixed order, the ball first: ``(nd <ball>(nd TRF(SLT m0 .. m15)
  ...))`` where the SLT is the column-major 4x4 transform in the world, so
  the position is m12..m14. A diff update leaves out a transform that moved
  less than 0.005 m, so the ball is good to 5 mm.

The scene graph is large (hundreds of kB for a full update with 14
robots); it is scanned with regular expressions for the few values needed
instead of parsed whole.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Optional

__all__ = ["MonitorUpdate", "RSMPError", "parse_update", "ball_position"]

_TIME = re.compile(rb"\(\(gt 1 0\)\s*([-0-9.eE+]+)\)")
_BALL = re.compile(
    rb"\(\(sg 1 0\)(full|diff)\(nd(?: TRF\(SLT[^)]*\))?\(nd(?: DSC\(ball\))?\(nd TRF\(SLT ([^)]*)\)"
)
_GAME = re.compile(rb"\(\(gs 1 0\)((?:\([^()]*\))*)")
_PAIR = re.compile(rb"\((\w+) ([^()]*)\)")
_PLAY_MODES = re.compile(rb"\(play_modes ([^()]*)\)")


class RSMPError(ValueError):
    """A monitor update that is not RSMP 1.0 or has unreadable values."""


@dataclass(frozen=True)
class MonitorUpdate:
    """What one monitor update says; None where this update does not say it.

    ``time_s``: simulation time (s). ``ball``: the ball's centre (x, y, z) m,
    global frame. ``play_mode_index`` into :attr:`play_modes` (sent in full
    updates only). ``score``: (left, right). ``teams``: (left, right) names.
    """

    time_s: Optional[float] = None
    ball: Optional[tuple[float, float, float]] = None
    play_mode_index: Optional[int] = None
    play_modes: Optional[tuple[str, ...]] = None
    game_time_s: Optional[float] = None
    score: Optional[tuple[int, int]] = None
    teams: Optional[tuple[str, str]] = None


def ball_position(message: bytes) -> Optional[tuple[float, float, float]]:
    """The ball's position in a scene update, None when the update does not move it (module docstring)."""
    m = _BALL.search(message)
    if m is None:
        return None
    values = m.group(2).split()
    if len(values) != 16:
        raise RSMPError(f"the ball's transform has {len(values)} values, expected 16")
    try:
        return float(values[12]), float(values[13]), float(values[14])
    except ValueError:
        raise RSMPError(f"the ball's transform is not numeric: {m.group(2)[:80]!r}") from None


def parse_update(message: bytes) -> MonitorUpdate:
    """The values of one monitor update (module docstring); :class:`RSMPError` when it is not RSMP 1.0."""
    if not message.startswith(b"((RSMP 1 0)"):
        raise RSMPError(f"not an RSMP 1.0 update: {message[:40]!r}")
    try:
        t = _TIME.search(message)
        time_s = float(t.group(1)) if t else None
        fields: dict[bytes, bytes] = {}
        g = _GAME.search(message)
        if g is not None:
            fields = {k: v for k, v in _PAIR.findall(g.group(1))}
        modes = _PLAY_MODES.search(message)
        teams = None
        if b"team_left" in fields and b"team_right" in fields:
            teams = (fields[b"team_left"].decode("ascii", "replace"), fields[b"team_right"].decode("ascii", "replace"))
        score = None
        if b"score_left" in fields and b"score_right" in fields:
            score = (int(fields[b"score_left"]), int(fields[b"score_right"]))
        return MonitorUpdate(
            time_s=time_s,
            ball=ball_position(message),
            play_mode_index=int(fields[b"play_mode"]) if b"play_mode" in fields else None,
            play_modes=tuple(modes.group(1).decode("ascii").split()) if modes else None,
            game_time_s=float(fields[b"time"]) if b"time" in fields else None,
            score=score,
            teams=teams,
        )
    except ValueError as exc:
        if isinstance(exc, RSMPError):
            raise
        raise RSMPError(f"unreadable value in a monitor update: {exc}") from None
