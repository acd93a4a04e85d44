"""The restricted vision perceptor: against the real-server recordings, noise statistics, cone, lines, format."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from services.simulator.vision import VisionParams, VisionSensor, camera_pose, format_see
from services.simulator.world import UnknownAgentError, World, WorldParams
from shared.field import SIMSPARK_FIELD
from shared.geometry import polar_to_xyz
from shared.robots import NAO

FIXTURES = Path(__file__).parent / "fixtures" / "simspark"
F = SIMSPARK_FIELD
NAMES = {"left": "Apollo3D", "right": "Opp"}
NUMBER = re.compile(r"-?\d+\.\d+")


# --- a small reader for the server's S-expressions (tests only) ------------------------


def sexp(text: str) -> list:
    stack: list = [[]]
    for token in re.findall(r"\(|\)|[^\s()]+", text):
        if token == "(":
            stack.append([])
        elif token == ")":
            done = stack.pop()
            stack[-1].append(done)
        else:
            stack[-1].append(token)
    assert len(stack) == 1, "unbalanced parentheses"
    return stack[0]


def read_see(text: str) -> dict:
    """The See entries of a perception: landmarks, ball, players' parts, lines (degrees)."""
    (see,) = [e for e in sexp(text) if e and e[0] == "See"]
    out = {"landmarks": {}, "ball": None, "players": {}, "lines": []}

    def pol(entry):
        assert entry[0] == "pol"
        return tuple(float(v) for v in entry[1:])

    for entry in see[1:]:
        if entry[0] == "P":
            team, unum = entry[1][1], int(entry[2][1])
            out["players"][(team, unum)] = {part[0]: pol(part[1]) for part in entry[3:]}
        elif entry[0] == "L":
            out["lines"].append((pol(entry[1]), pol(entry[2])))
        elif entry[0] == "B":
            out["ball"] = pol(entry[1])
        else:
            out["landmarks"][entry[0]] = pol(entry[1])
    return out


def deg_polar(polar) -> tuple[float, float, float]:
    """(d, az, el) radians -> (d, h, v) degrees as the server prints them."""
    return (polar[0], math.degrees(polar[1]), math.degrees(polar[2]))


def rad_polar(polar) -> np.ndarray:
    """(d, h, v) degrees as the server prints them -> (d, az, el) radians."""
    return np.array([polar[0], math.radians(polar[1]), math.radians(polar[2])])


# --- worlds -----------------------------------------------------------------------------


def world_with(seed: int = 0) -> World:
    return World(F, WorldParams(), np.random.default_rng(seed))


def sensor(seed: int = 0, **overrides) -> VisionSensor:
    return VisionSensor(F, VisionParams(**overrides), np.random.default_rng(seed), NAMES)


def recorded_world(record: dict) -> tuple[World, str, int]:
    """The world of one recorded perception: observer at its true pose, the others as set up."""
    w = world_with()
    side, unum = record["agent"]["side"], record["agent"]["unum"]
    truth = record["truth"]
    x, y, z = truth["self_xyz"]
    neck = math.radians(truth.get("neck_yaw_deg", 0.0))
    body = math.radians(truth["self_yaw_deg"]) - neck
    if side == "right":  # truth is in the right team's frame
        x, y, body = -x, -y, body + math.pi
    me = w.add_agent(side, unum)
    # the recorded robots stand lower than their natural height (see the fixture README)
    me.standing_torso_height = NAO.torso_height + (z - NAO.camera_height)
    w.move_agent(side, unum, x, y, body)
    me.head_pan = me.head_pan_target = neck
    for other in record["setup"]["others_global"]:
        o_side = "left" if other["team"] == NAMES["left"] else "right"
        o = w.add_agent(o_side, other["unum"])
        o.standing_torso_height = NAO.torso_height - 0.03
        w.move_agent(o_side, other["unum"], *other["xy"], math.radians(other["heading_deg"]))
    bx, by, _ = truth["ball_xyz"]
    if side == "right":
        bx, by = -bx, -by
    w.set_ball(bx, by)
    return w, side, unum


def records(*names: str) -> list[dict]:
    out = []
    for name in names:
        for line in (FIXTURES / f"{name}.jsonl").read_text().splitlines():
            record = json.loads(line)
            if record["has_see"]:
                out.append(record)
    return out


# --- against the real server ----------------------------------------------------------------


@pytest.mark.parametrize("name", ["static_poses", "right_team"])
def test_recorded_poses_give_the_same_visible_objects_at_the_same_places(name):
    vs = sensor()
    for record in records(name):
        w, side, unum = recorded_world(record)
        real = read_see(record["raw"])
        mine = vs.observe_polar(w, side, unum, noise=False)
        where = f"{record['block']}#{record['cycle_index']}"
        assert set(real["landmarks"]) == {lm.name for lm in mine.landmarks}, where
        assert (real["ball"] is None) == (mine.ball is None), where
        assert {k: set(v) for k, v in real["players"].items()} == {
            (p.team, p.unum): set(p.parts) for p in mine.players
        }, where
        assert len(real["lines"]) == len(mine.lines), where
        for lm in mine.landmarks:
            d, h, v = deg_polar(lm.polar)
            rd, rh, rv = real["landmarks"][lm.name]
            # noise (5 sigma) + calibration error and 2-decimal truth (~0.015 m)
            slack_deg = math.degrees(0.015 / d)
            assert abs(rd - d) < 5 * 0.000965 * d + 0.015, where
            assert abs(rh - h) < 5 * 0.148 + slack_deg, where
            assert abs(rv - v) < 5 * 0.1225 + slack_deg, where
        # same segments in the server's order; which end comes first may differ
        for (ra, rb), line in zip(real["lines"], mine.lines):
            real_ends = polar_to_xyz(np.array([rad_polar(ra), rad_polar(rb)]))
            my_ends = polar_to_xyz(np.array([line.a, line.b]))
            gap = min(np.linalg.norm(real_ends - my_ends, axis=1).max(),
                      np.linalg.norm(real_ends - my_ends[::-1], axis=1).max())
            assert gap < 0.01 * max(line.a[0], line.b[0]) + 0.03, where


def test_own_lower_arms_are_seen_like_on_the_real_server():
    record = records("static_poses")[0]
    w, side, unum = recorded_world(record)
    real = read_see(record["raw"])["players"][("Apollo3D", 1)]
    mine = sensor().observe_polar(w, side, unum, noise=False)
    (me,) = [p for p in mine.players if (p.team, p.unum) == ("Apollo3D", 1)]
    assert set(me.parts) == {"rlowerarm", "llowerarm"}  # never the own head
    for part in ("rlowerarm", "llowerarm"):
        d, h, v = deg_polar(me.parts[part])
        rd, rh, rv = real[part]
        assert abs(d - rd) < 0.015 and abs(h - rh) < 3.0 and abs(v - rv) < 3.0


# --- noise --------------------------------------------------------------------------------


def test_noise_statistics_match_the_configured_sigmas():
    w = world_with()
    w.add_agent("left", 1)
    w.move_agent("left", 1, -2.0, 1.0, 0.2)
    vs = sensor(seed=5)
    p = vs.params
    exact = {lm.name: lm.polar for lm in vs.observe_polar(w, "left", 1, noise=False).landmarks}
    n = 1500
    draws = {name: [] for name in exact}
    for _ in range(n):
        for lm in vs.observe_polar(w, "left", 1).landmarks:
            draws[lm.name].append(lm.polar)
    lo, hi = chi2.ppf([0.0005, 0.9995], n - 1)
    for name, values in draws.items():
        values = np.array(values)
        d0 = exact[name][0]
        rel = (values[:, 0] - d0) / d0
        h = np.degrees(values[:, 1])
        v = np.degrees(values[:, 2])
        for sample, sigma in ((rel, p.distance_sigma_rel), (h, p.h_sigma_deg), (v, p.v_sigma_deg)):
            statistic = (n - 1) * sample.var(ddof=1) / sigma**2
            assert lo < statistic < hi, name
        # the reported distance carries no calibration error: unbiased
        assert abs(rel.mean()) < 4 * p.distance_sigma_rel / math.sqrt(n), name


def test_calibration_error_is_fixed_per_agent_and_bounded():
    vs = sensor(seed=9)
    a = vs.calibration("left", 3)
    assert a.shape == (3,) and np.all(np.abs(a) <= vs.params.calibration_max_m)
    assert np.array_equal(a, vs.calibration("left", 3))
    assert not np.array_equal(a, vs.calibration("right", 3))
    other = sensor(seed=9)
    other.calibration("right", 3)  # first use in another order
    assert np.array_equal(other.calibration("left", 3), a)
    errors = np.array([vs.calibration("left", u) for u in range(1, 60)])
    assert errors.std() == pytest.approx(vs.params.calibration_max_m / math.sqrt(3), rel=0.25)


def test_calibration_error_shifts_the_angles_of_near_objects():
    w = observer(theta=1.0, pan=0.5)  # camera axes far from the global ones
    ball_at_camera_angles(w, 10.0, -30.0, 0.8)
    cal = sensor(seed=3, distance_sigma_rel=0.0, h_sigma_deg=0.0, v_sigma_deg=0.0)
    noisy = cal.observe_polar(w, "left", 1).ball
    exact = cal.observe_polar(w, "left", 1, noise=False).ball
    assert noisy[0] == exact[0]  # the distance keeps the true value, as on the server
    position, rotation = camera_pose(w.agents[("left", 1)])
    ball = np.array([w.ball.x, w.ball.y, w.ball.z])
    shifted = (ball - position + cal.calibration("left", 1)) @ rotation
    assert noisy[1] == pytest.approx(math.atan2(shifted[1], shifted[0]))
    assert noisy[2] == pytest.approx(math.atan2(shifted[2], math.hypot(shifted[0], shifted[1])))
    assert noisy[1] != pytest.approx(exact[1], abs=1e-6)


# --- cone, near cut, mirroring ------------------------------------------------------------------


def ball_at_camera_angles(w: World, az_deg: float, el_deg: float, distance: float) -> None:
    position, rotation = camera_pose(w.agents[("left", 1)])
    az, el = math.radians(az_deg), math.radians(el_deg)
    local = distance * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    x, y, z = position + rotation @ local
    w.set_ball(x, y, z)


def observer(x=0.0, y=0.0, theta=0.0, pan=0.0) -> World:
    w = world_with()
    a = w.add_agent("left", 1)
    w.move_agent("left", 1, x, y, theta)
    a.head_pan = a.head_pan_target = pan
    return w


@pytest.mark.parametrize(
    "az, el, seen",
    [(59.5, 0.0, True), (60.5, 0.0, False), (-59.5, 10.0, True), (-60.5, 10.0, False),
     (0.0, 59.5, True), (0.0, 60.5, False), (30.0, -59.5, True), (30.0, -60.5, False)],
)
def test_the_view_cone_is_checked_on_the_true_angles(az, el, seen):
    w = observer(pan=0.7)
    ball_at_camera_angles(w, az, el, 0.5)
    assert (sensor().observe_polar(w, "left", 1, noise=False).ball is not None) is seen


def test_noise_comes_after_the_cone_check():
    """An object just inside the cone is sometimes reported beyond 60 degrees; one outside never."""
    w = observer()
    vs = sensor(seed=1, calibration_max_m=0.0)
    ball_at_camera_angles(w, 59.95, 0.0, 3.0)
    reported = [vs.observe_polar(w, "left", 1).ball[1] for _ in range(300)]
    assert max(reported) > math.radians(60.0)
    ball_at_camera_angles(w, 60.05, 0.0, 3.0)
    assert all(vs.observe_polar(w, "left", 1).ball is None for _ in range(50))


def test_objects_nearer_than_a_tenth_of_a_metre_are_dropped():
    w = observer()
    ball_at_camera_angles(w, 0.0, 0.0, 0.09)
    assert sensor().observe_polar(w, "left", 1, noise=False).ball is None
    ball_at_camera_angles(w, 0.0, 0.0, 0.12)
    assert sensor().observe_polar(w, "left", 1, noise=False).ball[0] == pytest.approx(0.12)


MIRRORED = {"F1L": "F2R", "F2L": "F1R", "F1R": "F2L", "F2R": "F1L",
            "G1L": "G2R", "G2L": "G1R", "G1R": "G2L", "G2R": "G1L"}


def test_a_right_team_agent_sees_the_field_of_its_own_mirrored_frame():
    """Right agent at team-frame pose p == left agent at global pose p, landmark names mirrored."""
    pose = (-6.0, 2.5, 0.4)
    left = world_with()
    left.add_agent("left", 1)
    left.move_agent("left", 1, *pose)
    right = world_with()
    right.add_agent("right", 1)
    right.beam("right", 1, *pose)
    right.move_agent("right", 1, -pose[0], -pose[1], pose[2] + math.pi)  # exact, without beam noise
    assert right.agents[("right", 1)].team_pose() == pytest.approx(pose)
    vs = sensor()
    seen_left = {lm.name: lm.polar for lm in vs.observe_polar(left, "left", 1, noise=False).landmarks}
    seen_right = {lm.name: lm.polar for lm in vs.observe_polar(right, "right", 1, noise=False).landmarks}
    assert seen_right and {MIRRORED[n] for n in seen_right} == set(seen_left)
    for name, polar in seen_right.items():
        assert polar == pytest.approx(seen_left[MIRRORED[name]], abs=1e-9)


# --- lines ------------------------------------------------------------------------------------------


def line_ends_in_world(w: World, polar_end) -> np.ndarray:
    position, rotation = camera_pose(w.agents[("left", 1)])
    return position + rotation @ polar_to_xyz(np.asarray(polar_end))


def test_lines_are_clipped_to_the_view_pyramid_on_the_original_segment():
    w = observer()  # at the centre spot, facing +x
    vision = sensor().observe_polar(w, "left", 1, noise=False)
    ends = [(line_ends_in_world(w, line.a), line_ends_in_world(w, line.b), line) for line in vision.lines]
    # every end point lies on a painted segment of the field (z = 0)
    segments = F.lines_array
    for a, b, _ in ends:
        for point in (a, b):
            assert point[2] == pytest.approx(0.0, abs=1e-9)
            x1, y1, x2, y2 = segments.T
            t = np.clip(((point[0] - x1) * (x2 - x1) + (point[1] - y1) * (y2 - y1))
                        / ((x2 - x1) ** 2 + (y2 - y1) ** 2), 0.0, 1.0)
            gap = np.hypot(x1 + t * (x2 - x1) - point[0], y1 + t * (y2 - y1) - point[1]).min()
            assert gap < 1e-9
    # the touch lines run out of view: one end at the flag, the other on the 60 degree plane
    touch = [line for a, b, line in ends if abs(a[1]) == pytest.approx(F.half_width) and a[1] == pytest.approx(b[1])]
    assert len(touch) == 2
    for line in touch:
        az = sorted((abs(math.degrees(line.a[1])), abs(math.degrees(line.b[1]))))
        assert az[1] == pytest.approx(60.0, abs=1e-9)
        assert az[0] == pytest.approx(math.degrees(math.atan2(F.half_width, F.half_length)), abs=1e-6)
    # the halfway line under the camera is out of view, the far goal line is whole
    assert not any(abs(a[0]) < 1e-9 and abs(b[0]) < 1e-9 for a, b, _ in ends)
    assert any(a[0] == pytest.approx(F.half_length) and b[0] == pytest.approx(F.half_length)
               and abs(a[1] - b[1]) == pytest.approx(F.width) for a, b, _ in ends)
    assert all(abs(math.degrees(p[1])) <= 60.0 + 1e-9 and abs(math.degrees(p[2])) <= 60.0 + 1e-9
               for line in vision.lines for p in (line.a, line.b))


def test_a_line_passing_under_the_camera_is_cut_at_the_bottom_of_the_view():
    w = observer(theta=math.pi / 2)  # on the halfway line, looking along it
    vision = sensor().observe_polar(w, "left", 1, noise=False)
    halfway = [line for line in vision.lines
               if abs(line_ends_in_world(w, line.a)[0]) < 1e-9 and abs(line_ends_in_world(w, line.b)[0]) < 1e-9]
    assert len(halfway) == 1
    near, far = sorted((halfway[0].a, halfway[0].b))
    assert math.degrees(near[2]) == pytest.approx(-60.0, abs=1e-9)
    assert math.degrees(near[1]) == pytest.approx(0.0, abs=1e-9)
    assert line_ends_in_world(w, far)[1] == pytest.approx(F.half_width)


def test_line_end_points_get_independent_noise():
    w = observer()
    vs = sensor(seed=4, calibration_max_m=0.0)
    exact = vs.observe_polar(w, "left", 1, noise=False).lines
    errors = []
    for _ in range(400):
        noisy = vs.observe_polar(w, "left", 1).lines
        assert len(noisy) == len(exact)
        errors.append([[n.a[1] - e.a[1], n.b[1] - e.b[1]] for n, e in zip(noisy, exact)])
    errors = np.degrees(np.array(errors))  # (draws, lines, 2 ends)
    sd = errors.std(axis=0)
    assert sd.mean() == pytest.approx(vs.params.h_sigma_deg, rel=0.1)
    corr = np.corrcoef(errors[:, 0, 0], errors[:, 0, 1])[0, 1]
    assert abs(corr) < 0.2


# --- format and determinism ------------------------------------------------------------------------


def full_scene() -> World:
    w = world_with()
    a = w.add_agent("left", 1)
    w.move_agent("left", 1, -3.0, 0.5, 0.1)
    w.add_agent("left", 2)
    w.move_agent("left", 2, 1.0, 1.5, 2.0)
    w.add_agent("right", 5)
    w.move_agent("right", 5, 2.0, -1.0, math.pi)
    w.set_ball(-1.0, 0.0)
    a.head_pan = a.head_pan_target = 0.2
    return w


def test_see_text_has_the_server_format_with_two_decimals():
    w = full_scene()
    vs = sensor(seed=2)
    text = vs.observe(w, "left", 1)
    assert text.startswith("(See (G") and text.endswith(")")
    assert re.search(r"\(B \(pol -?\d+\.\d\d -?\d+\.\d\d -?\d+\.\d\d\)\)", text)
    assert re.search(r"\(P \(team Opp\) \(id 5\) \(head \(pol [^)]*\)\) \(rlowerarm \(pol", text)
    assert re.search(r"\(L \(pol [^)]*\) \(pol [^)]*\)\)", text)
    assert all(re.fullmatch(r"-?\d+\.\d\d", n) for n in NUMBER.findall(text))
    # what the text says is the structured observation, rounded
    parsed = read_see(text)
    vs_again = sensor(seed=2)
    vision = vs_again.observe_polar(w, "left", 1)
    assert set(parsed["landmarks"]) == {lm.name for lm in vision.landmarks}
    for lm in vision.landmarks:
        assert parsed["landmarks"][lm.name] == pytest.approx(deg_polar(lm.polar), abs=0.005 + 1e-9)
    assert parsed["ball"] == pytest.approx(deg_polar(vision.ball), abs=0.005 + 1e-9)
    assert len(parsed["lines"]) == len(vision.lines)
    assert ("Apollo3D", 2) in parsed["players"] and ("Opp", 5) in parsed["players"]


def test_format_of_an_empty_view_and_other_decimals():
    from shared.schemas import LandmarkSeen, Vision

    assert format_see(Vision()) == "(See)"
    text = format_see(Vision(landmarks=[LandmarkSeen("F1L", (10.0, math.radians(-5.0), 0.0))]), decimals=3)
    assert text == "(See (F1L (pol 10.000 -5.000 0.000)))"


def test_same_seed_gives_identical_see_strings():
    def texts(seed):
        w = full_scene()
        vs = sensor(seed)
        return [vs.observe_all(w) for _ in range(5)]

    assert texts(8) == texts(8)
    assert texts(8) != texts(9)
    first = texts(8)[0]
    assert set(first) == {("left", 1), ("left", 2), ("right", 5)}


def test_observe_all_equals_observing_one_by_one():
    w = full_scene()
    together = sensor(seed=6).observe_all(w)
    single = sensor(seed=6)
    assert together == {key: single.observe(w, *key) for key in w.agents}


def test_a_fallen_robot_sees_from_the_ground():
    w = observer()
    w.knock_down("left", 1)  # face down: the camera looks at the grass
    position, rotation = camera_pose(w.agents[("left", 1)])
    assert position[2] < 0.2
    assert rotation[:, 0] @ [0.0, 0.0, -1.0] == pytest.approx(1.0)
    vision = sensor().observe_polar(w, "left", 1, noise=False)
    assert not vision.landmarks


def test_bad_input_raises_typed_errors():
    w = full_scene()
    vs = VisionSensor(F, VisionParams(), np.random.default_rng(0))
    with pytest.raises(ValueError, match="team name"):
        vs.observe(w, "left", 1)  # robots in view but no names given
    assert vs.observe(w, "left", 1, team_names=NAMES).startswith("(See")
    with pytest.raises(UnknownAgentError):
        vs.observe(w, "right", 9, team_names=NAMES)
    with pytest.raises(ValueError):
        vs.observe(w, "up", 1)
    with pytest.raises(ValueError):
        VisionParams(fov_h_deg=200.0)
    with pytest.raises(ValueError):
        VisionParams(period_cycles=0)
    assert [c for c in range(9) if sensor().is_due(c)] == [0, 3, 6]


def test_repeated_observations_follow_every_change_of_the_world():
    """Observations in one cycle share work, but any change of the world shows at once."""
    w = full_scene()
    vs = sensor(seed=1)
    first = vs.observe_polar(w, "left", 1, noise=False)
    assert vs.observe_polar(w, "left", 1, noise=False) == first
    w.agents[("left", 1)].head_pan = -0.3  # an attribute edited directly
    turned = vs.observe_polar(w, "left", 1, noise=False)
    assert turned.landmarks != first.landmarks
    w.move_agent("right", 5, 0.0, 0.5, 0.0)
    moved = vs.observe_polar(w, "left", 1, noise=False)
    (opp,) = [p for p in moved.players if p.team == "Opp"]
    (opp_before,) = [p for p in turned.players if p.team == "Opp"]
    assert opp.parts["head"] != opp_before.parts["head"]
    w.set_ball(-2.0, 0.3)
    assert vs.observe_polar(w, "left", 1, noise=False).ball != moved.ball
