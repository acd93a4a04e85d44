"""The field model: every field dimension and landmark lives here, nowhere else.

Frames
------
All coordinates are in metres, in a right-handed frame on the ground plane:
x towards the opponent goal, y to the left, z up, origin at the centre spot.
A field is always described in the *left team's* frame (SimSpark's global
frame). A right-team agent perceives the field mirrored (x and y negated);
:meth:`FieldModel.in_team_frame` gives the field as that team sees it, with the
same landmark names at mirrored positions, so that an agent's own goal is at
``x = -length/2`` in its own frame whatever its side.

Headings are radians, counter-clockwise positive, 0 along +x.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

#: The rules of both servers make player number 1 the goalie (it may use its hands in its penalty area).
GOALIE_UNUM = 1

__all__ = [
    "GOALIE_UNUM",
    "Landmark",
    "LineSegment",
    "FieldModel",
    "SIMSPARK_FIELD",
    "RCSSSERVERMJ_FIELDS",
    "field_by_name",
    "rcssservermj_markers_from_package",
]


@dataclass(frozen=True, slots=True)
class Landmark:
    """A point landmark the vision perceptor names (flag, goal post top, marker).

    ``kind`` is ``"flag"`` (corner flag), ``"goalpost"`` or ``"marker"``
    (rcssservermj field markers). Position in metres.
    """

    name: str
    x: float
    y: float
    z: float
    kind: str


@dataclass(frozen=True, slots=True)
class LineSegment:
    """A painted field line as a straight segment from (x1, y1) to (x2, y2), metres, z = 0."""

    name: str
    x1: float
    y1: float
    x2: float
    y2: float

    @property
    def length(self) -> float:
        return math.hypot(self.x2 - self.x1, self.y2 - self.y1)


@dataclass(frozen=True)
class FieldModel:
    """One soccer field: dimensions, landmarks and painted lines.

    Attributes are metres unless stated. ``players_per_team`` is the league's
    team size on this field.
    """

    name: str
    length: float
    width: float
    goal_width: float
    goal_depth: float
    goal_height: float
    penalty_depth: float
    penalty_width: float
    centre_circle_radius: float
    ball_radius: float
    players_per_team: int
    landmarks: tuple[Landmark, ...]
    lines: tuple[LineSegment, ...]
    #: "left" when coordinates are in the left team's frame (the global frame),
    #: "right" when mirrored for the right team.
    frame: str = "left"
    #: Extra room around the field that positions may still take (metres);
    #: the ball and players can be beyond the lines.
    margin: float = 2.0
    _by_name: dict = field(default=None, repr=False, compare=False)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        object.__setattr__(self, "_by_name", {lm.name: lm for lm in self.landmarks})

    # --- derived dimensions -------------------------------------------------
    @property
    def half_length(self) -> float:
        return self.length / 2.0

    @property
    def half_width(self) -> float:
        return self.width / 2.0

    @property
    def own_goal_x(self) -> float:
        """x of the goal line the frame's owner defends (always negative)."""
        return -self.half_length

    @property
    def opponent_goal_x(self) -> float:
        return self.half_length

    @property
    def goal_half_width(self) -> float:
        return self.goal_width / 2.0

    # --- landmarks ------------------------------------------------------------
    def landmark(self, name: str) -> Landmark:
        """The landmark called ``name``; KeyError if this field has none."""
        return self._by_name[name]

    def has_landmark(self, name: str) -> bool:
        return name in self._by_name

    @cached_property
    def landmark_names(self) -> tuple[str, ...]:
        return tuple(lm.name for lm in self.landmarks)

    @cached_property
    def landmark_xyz(self) -> np.ndarray:
        """(N, 3) array of landmark positions in this frame, in ``landmark_names`` order."""
        return np.array([[lm.x, lm.y, lm.z] for lm in self.landmarks], dtype=float)

    @cached_property
    def landmark_index(self) -> dict[str, int]:
        return {name: i for i, name in enumerate(self.landmark_names)}

    @cached_property
    def lines_array(self) -> np.ndarray:
        """(M, 4) array of line segments ``x1, y1, x2, y2`` in this frame."""
        return np.array([[s.x1, s.y1, s.x2, s.y2] for s in self.lines], dtype=float)

    # --- geometry helpers -----------------------------------------------------
    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        """True when (x, y) is on the field (lines included), grown by ``margin`` metres."""
        return abs(x) <= self.half_length + margin and abs(y) <= self.half_width + margin

    def clamp(self, x: float, y: float, margin: float = 0.0) -> tuple[float, float]:
        """(x, y) moved to the nearest point of the field shrunk by ``margin`` metres."""
        hx = self.half_length - margin
        hy = self.half_width - margin
        return min(max(x, -hx), hx), min(max(y, -hy), hy)

    def in_own_penalty_area(self, x: float, y: float) -> bool:
        """True when (x, y) is inside the penalty area at negative x of this frame."""
        return x <= -self.half_length + self.penalty_depth and abs(y) <= self.penalty_width / 2.0

    def in_goal(self, x: float, y: float, z: float = 0.0) -> int:
        """+1 when a point is inside the goal at +x (beyond the line), -1 at -x, else 0."""
        if abs(y) < self.goal_half_width and z < self.goal_height:
            if x > self.half_length and x < self.half_length + self.goal_depth:
                return 1
            if x < -self.half_length and x > -self.half_length - self.goal_depth:
                return -1
        return 0

    # --- mirroring --------------------------------------------------------------
    def mirrored(self) -> "FieldModel":
        """The same field with x and y negated (the other team's frame), names unchanged."""
        lms = tuple(replace(lm, x=-lm.x, y=-lm.y) for lm in self.landmarks)
        lines = tuple(replace(s, x1=-s.x1, y1=-s.y1, x2=-s.x2, y2=-s.y2) for s in self.lines)
        return replace(
            self,
            landmarks=lms,
            lines=lines,
            frame="right" if self.frame == "left" else "left",
            _by_name=None,
        )

    def in_team_frame(self, side: str) -> "FieldModel":
        """The field as the team playing on ``side`` ("left" or "right") sees it."""
        if side not in ("left", "right"):
            raise ValueError(f"side must be 'left' or 'right', not {side!r}")
        return self if side == self.frame else self.mirrored()


def mirror_point(x: float, y: float) -> tuple[float, float]:
    """A point of one team's frame in the other team's frame (x and y negated)."""
    return -x, -y


def mirror_heading(theta_rad: float) -> float:
    """A heading of one team's frame in the other's: theta + pi, wrapped to (-pi, pi]."""
    return wrap_angle(theta_rad + math.pi)


def wrap_angle(a: float) -> float:
    """An angle in radians wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _simspark_field() -> FieldModel:
    """SimSpark rcssserver3d 0.7.x, the 11-v-11 field used since 2013 (30 x 20 m)."""
    length, width = 30.0, 20.0
    hl, hw = length / 2, width / 2
    goal_width, goal_height = 2.1, 0.8
    pen_depth, pen_width = 1.8, 6.0
    radius = 2.0
    gw = goal_width / 2
    landmarks = (
        Landmark("F1L", -hl, +hw, 0.0, "flag"),
        Landmark("F2L", -hl, -hw, 0.0, "flag"),
        Landmark("F1R", +hl, +hw, 0.0, "flag"),
        Landmark("F2R", +hl, -hw, 0.0, "flag"),
        Landmark("G1L", -hl, +gw, goal_height, "goalpost"),
        Landmark("G2L", -hl, -gw, goal_height, "goalpost"),
        Landmark("G1R", +hl, +gw, goal_height, "goalpost"),
        Landmark("G2R", +hl, -gw, goal_height, "goalpost"),
    )
    px = hl - pen_depth
    py = pen_width / 2
    lines = [
        LineSegment("touch_left", -hl, +hw, +hl, +hw),
        LineSegment("touch_right", -hl, -hw, +hl, -hw),
        LineSegment("goal_line_L", -hl, -hw, -hl, +hw),
        LineSegment("goal_line_R", +hl, -hw, +hl, +hw),
        LineSegment("halfway", 0.0, -hw, 0.0, +hw),
        LineSegment("penalty_front_L", -px, -py, -px, +py),
        LineSegment("penalty_side_L1", -hl, +py, -px, +py),
        LineSegment("penalty_side_L2", -hl, -py, -px, -py),
        LineSegment("penalty_front_R", +px, -py, +px, +py),
        LineSegment("penalty_side_R1", +hl, +py, +px, +py),
        LineSegment("penalty_side_R2", +hl, -py, +px, -py),
    ]
    # The line perceptor draws the centre circle as 10 chords between points at
    # k * 36 degrees (a vertex on the +x axis; checked on the real-server captures).
    for k in range(10):
        a0 = math.radians(36.0 * k)
        a1 = math.radians(36.0 * (k + 1))
        lines.append(
            LineSegment(
                f"circle_{k}",
                radius * math.cos(a0),
                radius * math.sin(a0),
                radius * math.cos(a1),
                radius * math.sin(a1),
            )
        )
    return FieldModel(
        name="simspark",
        length=length,
        width=width,
        goal_width=goal_width,
        goal_depth=0.6,
        goal_height=goal_height,
        penalty_depth=pen_depth,
        penalty_width=pen_width,
        centre_circle_radius=radius,
        ball_radius=0.042,
        players_per_team=11,
        landmarks=landmarks,
        lines=tuple(lines),
    )


SIMSPARK_FIELD: FieldModel = _simspark_field()


# --- rcssservermj (the MuJoCo league server, PyPI rcsssmj 0.2.1) ---------------


@dataclass(frozen=True, slots=True)
class _MjFieldRules:
    """The numbers of one rcsssmj field version (``rcsssmj.games.soccer.soccer_fields``), metres.

    ``goalie_area`` and ``penalty_area`` are (depth from the goal line,
    width) as the rule book gives them; ``penalty_spot`` is the spot's
    distance from the goal line.
    """

    version: str  # the server's --field value
    length: float
    width: float
    goal_width: float
    goal_depth: float
    goal_height: float
    goalie_area: tuple[float, float]
    penalty_area: tuple[float, float]
    penalty_spot: float
    centre_circle_radius: float
    border: float
    players_per_team: int


# The two fields of rcsssmj 0.2.1 (FIFA7vs7SoccerField, FIFASoccerField);
# tests/test_mujoco_percept.py checks them against the installed package.
_MJ_RULES = {
    "rcssservermj_7v7": _MjFieldRules(
        "fifa7vs7", 55.0, 36.0, 3.66, 1.0, 1.83, (4.0, 7.3), (9.0, 16.5), 7.32, 5.5, 3.0, 7
    ),
    "rcssservermj_fifa": _MjFieldRules(
        "fifa", 105.0, 68.0, 7.32, 1.6, 2.44, (5.5, 18.32), (16.5, 40.32), 11.0, 9.15, 3.0, 11
    ),
}

#: The ball of rcssservermj (a sphere of radius 0.11 m in the world model).
_MJ_BALL_RADIUS = 0.11


def _mj_markers_by_rule(rules: _MjFieldRules) -> tuple[Landmark, ...]:
    """The field markers as rcsssmj 0.2.1 places them (``SoccerSimulation._create_world``).

    Used only when the package is not installed. Names: the first letter is
    the junction kind (l, t, x: L-, T-, X-junction; p penalty spot; g goal
    post top), then l/r/c for the left/right goal or the centre, u/l for
    +y/-y, and the feature (f field, c circle, pm penalty mark, p post,
    ga goalie area, pa penalty area). The server uses the *full* area
    widths where half widths were meant, so the ``*ga``/``*pa`` markers
    lie at y = +-width, not +-width/2 (on the FIFA field the penalty-area
    ones are even off the field): these are the points the server reports.
    """
    hx, hy = rules.length / 2, rules.width / 2
    gy, gz = rules.goal_width / 2, rules.goal_height
    spot_x = hx - rules.penalty_spot
    ga_x, ga_y = hx - rules.goalie_area[0], rules.goalie_area[1]
    pa_x, pa_y = hx - rules.penalty_area[0], rules.penalty_area[1]
    table = [
        ("l_luf", -hx, hy, 0.0), ("l_llf", -hx, -hy, 0.0),
        ("l_ruf", hx, hy, 0.0), ("l_rlf", hx, -hy, 0.0),
        ("t_cuf", 0.0, hy, 0.0), ("t_clf", 0.0, -hy, 0.0),
        ("x_cuc", 0.0, rules.centre_circle_radius, 0.0),
        ("x_clc", 0.0, -rules.centre_circle_radius, 0.0),
        ("p_lpm", -spot_x, 0.0, 0.0), ("p_rpm", spot_x, 0.0, 0.0),
        ("g_lup", -hx, gy, gz), ("g_llp", -hx, -gy, gz),
        ("g_rup", hx, gy, gz), ("g_rlp", hx, -gy, gz),
        ("l_luga", -ga_x, ga_y, 0.0), ("l_llga", -ga_x, -ga_y, 0.0),
        ("l_ruga", ga_x, ga_y, 0.0), ("l_rlga", ga_x, -ga_y, 0.0),
        ("t_luga", -hx, ga_y, 0.0), ("t_llga", -hx, -ga_y, 0.0),
        ("t_ruga", hx, ga_y, 0.0), ("t_rlga", hx, -ga_y, 0.0),
        ("l_lupa", -pa_x, pa_y, 0.0), ("l_llpa", -pa_x, -pa_y, 0.0),
        ("l_rupa", pa_x, pa_y, 0.0), ("l_rlpa", pa_x, -pa_y, 0.0),
        ("t_lupa", -hx, pa_y, 0.0), ("t_llpa", -hx, -pa_y, 0.0),
        ("t_rupa", hx, pa_y, 0.0), ("t_rlpa", hx, -pa_y, 0.0),
    ]
    return tuple(Landmark(n, x, y, z, _mj_marker_kind(n)) for n, x, y, z in table)


def _mj_marker_kind(name: str) -> str:
    return "goalpost" if name.startswith("g_") else "marker"


def rcssservermj_markers_from_package(version: str) -> tuple[Landmark, ...] | None:
    """The field markers the installed rcsssmj really uses, None when it is not installed.

    ``version`` is the server's field version (``"fifa7vs7"``, ``"fifa"``).
    Builds the package's own world (``SoccerSimulation._create_world``,
    no physics) and reads its ``<name>-vismarker`` sites, the points its
    vision perceptor reports; the ball's site ``B`` is not a landmark.
    Costs the import of mujoco (about 1 s) the first time.
    """
    try:
        from rcsssmj.games.soccer.sim.soccer_sim import SoccerSimulation
        from rcsssmj.games.soccer.soccer_fields import create_soccer_field
    except ImportError:
        return None
    world = SoccerSimulation(field=create_soccer_field(version))._create_world()
    if world is None:
        raise RuntimeError(f"rcsssmj could not build its soccer world for field {version!r}")
    suffix = "-vismarker"
    markers = []
    for site in world.sites:
        if site.name.endswith(suffix) and site.name != "B" + suffix:
            name = site.name[: -len(suffix)]
            x, y, z = (float(v) for v in site.pos)
            markers.append(Landmark(name, x, y, z, _mj_marker_kind(name)))
    return tuple(markers)


def _rcssservermj_field(name: str) -> FieldModel:
    """An rcssservermj field: markers from the installed package, else by the package's rules.

    Painted lines (touch and goal lines, halfway line, rule-book goalie and
    penalty areas) are given for drawing and planning only: the server
    reports no lines.
    """
    rules = _MJ_RULES[name]
    markers = rcssservermj_markers_from_package(rules.version) or _mj_markers_by_rule(rules)
    hx, hy = rules.length / 2, rules.width / 2
    lines = [
        LineSegment("touch_left", -hx, hy, hx, hy),
        LineSegment("touch_right", -hx, -hy, hx, -hy),
        LineSegment("goal_line_L", -hx, -hy, -hx, hy),
        LineSegment("goal_line_R", hx, -hy, hx, hy),
        LineSegment("halfway", 0.0, -hy, 0.0, hy),
    ]
    for area, (depth, width) in (("goalie", rules.goalie_area), ("penalty", rules.penalty_area)):
        fx, ay = hx - depth, width / 2
        for side, sign in (("L", -1.0), ("R", 1.0)):
            lines += [
                LineSegment(f"{area}_front_{side}", sign * fx, -ay, sign * fx, ay),
                LineSegment(f"{area}_side_{side}1", sign * hx, ay, sign * fx, ay),
                LineSegment(f"{area}_side_{side}2", sign * hx, -ay, sign * fx, -ay),
            ]
    return FieldModel(
        name=name,
        length=rules.length,
        width=rules.width,
        goal_width=rules.goal_width,
        goal_depth=rules.goal_depth,
        goal_height=rules.goal_height,
        penalty_depth=rules.penalty_area[0],
        penalty_width=rules.penalty_area[1],
        centre_circle_radius=rules.centre_circle_radius,
        ball_radius=_MJ_BALL_RADIUS,
        players_per_team=rules.players_per_team,
        landmarks=markers,
        lines=tuple(lines),
        margin=rules.border,
    )


#: rcssservermj's fields by our name; the server's ``--rules ssim`` (its default)
#: plays on "rcssservermj_7v7", ``--rules fifa`` on "rcssservermj_fifa".
RCSSSERVERMJ_FIELDS = tuple(_MJ_RULES)

_FIELDS: dict[str, FieldModel] = {"simspark": SIMSPARK_FIELD}


def field_by_name(name: str) -> FieldModel:
    """The field model called ``name``: ``"simspark"``, ``"rcssservermj_7v7"`` or ``"rcssservermj_fifa"``.

    The rcssservermj fields are built on first use (reading the installed
    rcsssmj package's markers when it is there) and cached.
    """
    model = _FIELDS.get(name)
    if model is None:
        if name not in _MJ_RULES:
            known = ", ".join(sorted({*_FIELDS, *_MJ_RULES}))
            raise ValueError(f"unknown field {name!r}; known: {known}")
        model = _FIELDS[name] = _rcssservermj_field(name)
    return model
