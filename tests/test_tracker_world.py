"""WorldTracker on synthetic percepts: projection, covariances, own body, players, outputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.field import SIMSPARK_FIELD
from shared.geometry import body_to_camera, camera_from_joints
from shared.robots import NAO
from shared.vision_model import VisionNoiseModel
from shared.schemas import AgentId, Percept, PlayerSeen, Pose, Vision, WorldModel, decode
from services.tracker.ball import BallModel, FiniteDifferenceBall
from services.tracker.prediction import predict_ball
from services.tracker.world_tracker import (
    TrackerInputError,
    WorldTracker,
    pose_arrays,
    project_polar,
)

ME = AgentId(team="Apollo3D", unum=1, side="left")
NOISE = VisionNoiseModel()
STANDING = ({}, (0.0, 0.0, 9.81))  # joints, accelerometer
LOOKING_AROUND = ({"hj1": 0.4, "hj2": -0.3}, (0.0, 0.0, 9.81))


def observe(points, pose, joints, acc, rng: np.random.Generator | None = None) -> np.ndarray:
    """Field points (N, 3) -> the polar observations (N, 3) the server would send, noised and rounded if ``rng``."""
    x, y, theta = pose
    cam_pos, cam_rot = camera_from_joints(NAO, joints, acc)
    d = np.asarray(points, dtype=float) - [x, y, 0.0]
    c, s = math.cos(theta), math.sin(theta)
    body = np.stack((c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]), axis=-1)
    polar = body_to_camera(body, cam_pos, cam_rot)
    if rng is None:
        return polar
    polar[:, 0] *= 1.0 + rng.normal(0.0, NOISE.distance_rel_sd, len(polar))
    polar[:, 1] += rng.normal(0.0, NOISE.azimuth_sd, len(polar))
    polar[:, 2] += rng.normal(0.0, NOISE.elevation_sd, len(polar))
    polar[:, 0] = np.round(polar[:, 0], 2)
    polar[:, 1:] = np.radians(np.round(np.degrees(polar[:, 1:]), 2))
    return polar


def percept(cycle: int, vision: Vision | None, posture=STANDING, agent: AgentId = ME) -> Percept:
    joints, acc = posture
    return Percept(agent=agent, cycle=cycle, server_time_s=cycle * 0.02, game_time_s=cycle * 0.02,
                   play_mode="PlayOn", joints_rad=dict(joints), acc_mps2=acc, vision=vision)


def robot_parts(xy, pose, posture, rng) -> dict[str, tuple[float, float, float]]:
    """A standing robot at ``xy``: head 0.54 m up, feet 0.05 m either side."""
    x, y = xy
    pts = np.array([[x, y, 0.54], [x, y + 0.05, 0.02], [x, y - 0.05, 0.02]])
    pol = observe(pts, pose, *posture, rng)
    return {name: tuple(p) for name, p in zip(("head", "lfoot", "rfoot"), pol)}


# --- projection ----------------------------------------------------------------------


def test_projection_inverts_the_camera():
    pose = (-3.0, 2.0, 0.7)
    pts = np.array([[0.0, 3.0, 0.042], [1.5, 1.0, 0.5], [-1.0, 4.0, 0.0]])
    cam_pos, cam_rot = camera_from_joints(NAO, *LOOKING_AROUND)
    polar = observe(pts, pose, *LOOKING_AROUND)
    back, _ = project_polar(polar, cam_pos, cam_rot, np.array(pose), np.zeros((3, 3)), NOISE)
    assert np.allclose(back, pts, atol=1e-9)


def test_measurement_covariance_is_the_jacobian_propagation():
    pose = np.array([-3.0, 2.0, 0.7])
    cam_pos, cam_rot = camera_from_joints(NAO, *LOOKING_AROUND)
    polar = observe(np.array([[2.0, 5.0, 0.042]]), pose, *LOOKING_AROUND)[0]
    pose_cov = np.diag([0.01, 0.02, 0.003])
    _, cov = project_polar(polar[None], cam_pos, cam_rot, pose, pose_cov, NOISE)
    # The same by finite differences of the projection.
    def f(v):
        return project_polar(v[:3][None], cam_pos, cam_rot, v[3:], pose_cov, NOISE)[0][0, :2]
    v0 = np.concatenate((polar, pose))
    jac = np.array([(f(v0 + e) - f(v0 - e)) / 2e-6 for e in np.eye(6) * 1e-6]).T
    sigma = np.zeros((6, 6))
    sigma[:3, :3] = np.diag(NOISE.variances_at(np.array([polar[0]]))[0])
    sigma[3:, 3:] = pose_cov
    expected = jac @ sigma @ jac.T + np.eye(2) * NOISE.calibration_variance
    assert np.allclose(cov[0], expected, rtol=1e-5, atol=1e-12)


def test_pose_uncertainty_inflates_the_measurement_noise():
    pose = np.array([0.0, 0.0, 0.0])
    cam_pos, cam_rot = camera_from_joints(NAO, *STANDING)
    polar = observe(np.array([[5.0, 0.0, 0.042]]), pose, *STANDING)
    _, exact = project_polar(polar, cam_pos, cam_rot, pose, np.zeros((3, 3)), NOISE)
    heading_sd = math.radians(2.0)
    _, unsure = project_polar(polar, cam_pos, cam_rot, pose, np.diag([0.0, 0.0, heading_sd**2]), NOISE)
    # A heading error moves a ball 5 m ahead sideways (y) by 5 m times the error, not along x.
    assert unsure[0, 1, 1] - exact[0, 1, 1] == pytest.approx((5.0 * heading_sd) ** 2, rel=1e-6)
    assert unsure[0, 0, 0] == pytest.approx(exact[0, 0, 0])


def test_pose_formats():
    cov9 = (0.01, 0, 0, 0, 0.02, 0, 0, 0, 0.003)
    m, c = pose_arrays(Pose(agent=ME, cycle=0, x=1.0, y=2.0, theta=0.5, cov=cov9))
    assert m.tolist() == [1.0, 2.0, 0.5] and c[1, 1] == 0.02
    assert pose_arrays((1.0, 2.0, 0.5, np.diag([0.01, 0.02, 0.003])))[1][2, 2] == 0.003
    assert not pose_arrays((1.0, 2.0, 0.5))[1].any()
    for bad in ((1.0, 2.0), (1.0, math.nan, 0.0), (1.0, 2.0, 0.5, (1, 2)), "pose", (0, 0, 0, np.diag([-1.0, 1, 1]))):
        with pytest.raises(TrackerInputError):
            pose_arrays(bad)


# --- the tracker on percepts -------------------------------------------------------------


def roll_in_view(tracker: WorldTracker, pose, posture, cycles: int, seed: int,
                 others=()) -> tuple[np.ndarray, np.ndarray]:
    """A ball rolling in view; vision every 3rd cycle. Returns true states and estimates (cycles, 4)."""
    rng = np.random.default_rng(seed)
    model = BallModel()
    s = np.array([-4.0, 1.0, 1.5, -0.3])
    truth, est = [], []
    for k in range(cycles):
        if k:
            s = model.step(s)
        vision = None
        if k % 3 == 0:
            ball = tuple(observe(np.array([[s[0], s[1], 0.042]]), pose, *posture, rng)[0])
            players = [PlayerSeen(team=t, unum=u, parts=robot_parts(xy, pose, posture, rng)) for t, u, xy in others]
            vision = Vision(ball=ball, players=players)
        tracker.on_percept(percept(k, vision, posture, agent=tracker.agent), pose)
        b = tracker.world(k).ball
        truth.append(s.copy())
        est.append([b.x, b.y, b.vx, b.vy])
    return np.array(truth), np.array(est)


@pytest.mark.parametrize("posture", [STANDING, LOOKING_AROUND], ids=["standing", "head_turned"])
def test_rolling_ball_from_percepts(posture):
    tracker = WorldTracker(SIMSPARK_FIELD, ME)
    truth, est = roll_in_view(tracker, (-8.0, 0.0, 0.2), posture, 120, seed=11)
    late = slice(30, None)
    assert np.sqrt(np.mean(np.sum((est[late, :2] - truth[late, :2]) ** 2, axis=1))) < 0.02
    assert np.sqrt(np.mean(np.sum((est[late, 2:] - truth[late, 2:]) ** 2, axis=1))) < 0.1
    assert tracker.ball.counters["gate_events"] == 0


def test_players_are_tracked_and_own_body_is_ignored():
    tracker = WorldTracker(SIMSPARK_FIELD, ME)
    rng = np.random.default_rng(5)
    pose = (-8.0, 0.0, 0.0)
    own_arms = {"rlowerarm": (0.18, math.radians(-33.8), math.radians(-23.2)),
                "llowerarm": (0.19, math.radians(36.8), math.radians(-22.5))}
    for k in range(0, 60, 3):
        players = [
            PlayerSeen(team="Apollo3D", unum=1, parts=own_arms),
            PlayerSeen(team="Apollo3D", unum=2, parts=robot_parts((-2.0, -3.0), pose, STANDING, rng)),
            PlayerSeen(team="Opp", unum=1, parts=robot_parts((2.0, 3.0), pose, STANDING, rng)),
        ]
        tracker.on_percept(percept(k, Vision(players=players)), pose)
    world = tracker.world(57)
    est = {(p.team, p.unum): p for p in world.players}
    assert set(est) == {("Apollo3D", 2), ("Opp", 1)}
    assert est[("Apollo3D", 2)].teammate and not est[("Opp", 1)].teammate
    assert (est[("Opp", 1)].x, est[("Opp", 1)].y) == pytest.approx((2.0, 3.0), abs=0.05)
    assert tracker.counters["own_body_ignored"] == 20
    assert world.ball is None


def test_players_unseen_for_the_timeout_are_lost():
    tracker = WorldTracker(SIMSPARK_FIELD, ME)
    rng = np.random.default_rng(8)
    pose = (0.0, 0.0, 0.0)
    seen = PlayerSeen("Opp", 3, robot_parts((3.0, 0.0), pose, STANDING, rng))
    tracker.on_percept(percept(0, Vision(players=[seen])), pose)
    for k in range(1, 151):
        tracker.on_percept(percept(k, Vision() if k % 3 == 0 else None), pose)
    assert not tracker.world(150).players[0].lost  # exactly 3 s
    tracker.on_percept(percept(151, None), pose)
    (p,) = tracker.world(151).players
    assert p.lost and p.age_s == pytest.approx(3.02)


def test_world_model_message():
    tracker = WorldTracker(SIMSPARK_FIELD, ME)
    roll_in_view(tracker, (-8.0, 0.0, 0.0), STANDING, 31, seed=1, others=[("Opp", 9, (0.0, 2.0))])
    world = tracker.world(30)
    assert world.ball.seen and world.ball.age_s == 0.0 and len(world.ball.cov) == 16
    assert decode(world.encode(), WorldModel) == world
    ahead = tracker.world(40)  # extrapolated 0.2 s without changing the tracker
    assert ahead.ball.x > world.ball.x and ahead.ball.age_s == pytest.approx(0.2)
    assert tracker.world(30) == world
    with pytest.raises(TrackerInputError):
        tracker.world(29)
    tracker.on_percept(percept(33, Vision()), (-8.0, 0.0, 0.0))
    assert not tracker.world(33).ball.seen


def test_prediction_of_a_shot_at_our_goal():
    tracker = WorldTracker(SIMSPARK_FIELD, ME)
    rng = np.random.default_rng(2)
    pose = (-13.5, 0.0, 0.0)
    posture = ({"hj2": -0.2}, (0.0, 0.0, 9.81))
    model = BallModel()
    # A shot from 10 m at our goal: it rolls at most dt a / (1 - a) = 0.93 s times its speed.
    s = np.array([-5.0, 1.0, -13.0, -0.9])
    for k in range(31):
        if k:
            s = model.step(s)
        vision = None
        if k % 3 == 0:
            vision = Vision(ball=tuple(observe(np.array([[s[0], s[1], 0.042]]), pose, *posture, rng)[0]))
        tracker.on_percept(percept(k, vision, posture), pose)
    pred = tracker.prediction()
    exact = predict_ball(s, np.zeros((4, 4)), model, tracker.field)
    assert pred.crosses_goal_line and exact.crosses_goal_line
    assert pred.cross_y == pytest.approx(exact.cross_y, abs=0.2)
    assert abs(pred.cross_y - exact.cross_y) < 4 * pred.cross_y_sd + 0.01
    assert pred.cross_time_s == pytest.approx(exact.cross_time_s, abs=0.1)


def test_vision_without_a_pose_is_counted_and_skipped():
    tracker = WorldTracker(SIMSPARK_FIELD, ME)
    tracker.on_percept(percept(0, Vision(ball=(3.0, 0.0, -0.15))), None)
    assert tracker.counters["vision_without_pose"] == 1 and tracker.world(0).ball is None
    assert tracker.prediction() is None


def test_reports_feed_the_teammate_and_ball_tracks():
    tracker = WorldTracker(SIMSPARK_FIELD, ME)
    tracker.on_percept(percept(0, None), (0.0, 0.0, 0.0))
    assert tracker.on_report(1, 0.1, self_xy=(5.0, 5.0)) == {"self": False, "ball": False}
    assert tracker.counters["own_reports_ignored"] == 1
    assert tracker.on_report(4, 0.1, self_xy=(-3.0, 2.0), ball_xy=(1.0, 1.0)) == {"self": True, "ball": True}
    (p,) = tracker.world(0).players
    assert (p.team, p.unum, p.teammate) == ("Apollo3D", 4, True)
    assert tracker.world(0).ball.x == pytest.approx(1.0)
    assert tracker.on_report(4, 2.0, ball_xy=(1.0, 1.0)) == {"self": False, "ball": False}
    assert tracker.stats()["ball_reports_stale"] == 1


def test_time_must_not_run_backwards_and_percepts_must_be_ours():
    tracker = WorldTracker(SIMSPARK_FIELD, ME)
    tracker.on_percept(percept(10, None), None)
    with pytest.raises(TrackerInputError, match="older"):
        tracker.on_percept(percept(9, None), None)
    with pytest.raises(TrackerInputError, match="given to the tracker"):
        tracker.on_percept(percept(11, None, agent=AgentId(team="Apollo3D", unum=2)), None)


def test_right_team_agent_works_in_its_own_frame():
    right = AgentId(team="Opp", unum=1, side="right")
    tracker = WorldTracker(SIMSPARK_FIELD, right)
    assert tracker.field.frame == "right" and tracker.field.own_goal_x == -15.0
    truth, est = roll_in_view(tracker, (-8.0, 0.0, 0.0), STANDING, 60, seed=3)
    assert np.hypot(*(est[-1, :2] - truth[-1, :2])) < 0.02


def test_finite_difference_baseline_plugs_in():
    tracker = WorldTracker(SIMSPARK_FIELD, ME, ball_filter=FiniteDifferenceBall())
    truth, est = roll_in_view(tracker, (-8.0, 0.0, 0.0), STANDING, 60, seed=4)
    assert np.hypot(*(est[-1, :2] - truth[-1, :2])) < 0.05
    assert tracker.prediction() is not None


def test_the_service_passes_ball_reports_on_once_the_own_sighting_is_a_tenth_of_a_second_old():
    from services.tracker.service import TrackerService, TrackerSettings
    from services.tracker.world_tracker import WorldTracker
    from shared.schemas import TeamReport

    service = TrackerService(TrackerSettings())
    me = AgentId("Apollo3D", 1, "left")
    service._tracker = WorldTracker(SIMSPARK_FIELD, me)
    ball = service._tracker.ball
    ball.update_vision(np.array([2.0, 1.0]), np.eye(2) * 1e-4)

    def hear(cycle: int) -> None:
        service._reports.append(TeamReport(listener=me, cycle=cycle, sender=2, age_s=0.02, sees_ball=True,
                                           ball=(2.01, 1.0), position=(0.0, 0.0)))
        service._fuse_reports(cycle)

    ball.predict(3)  # a vision frame missed: our own sighting (0.06 s) is fresher than any report
    hear(3)
    assert ball.counters["reports_fused"] == 0
    ball.predict(3)  # 0.12 s: the teammate's word counts
    hear(6)
    assert ball.counters["reports_fused"] == 1
    # A teammate that does not see the ball says nothing of it.
    ball.predict(2)
    service._reports.append(TeamReport(listener=me, cycle=8, sender=3, age_s=0.02, sees_ball=False,
                                       ball=(5.0, 5.0), position=(0.0, 0.0)))
    service._fuse_reports(8)
    assert ball.counters["reports_fused"] == 1 and ball.counters["reports_gated"] == 0


@pytest.mark.parametrize("values", [{"ball_reports_after_s": -1.0}, {"ball_reports_after_s": math.nan},
                                    {"pose_timeout_s": math.inf}, {"stale_after_cycles": 0}])
def test_a_bad_tracker_setting_is_a_config_error_naming_it(values):
    from services.tracker.service import TrackerSettings
    from shared.config import ConfigError, load

    with pytest.raises(ConfigError, match=next(iter(values))):
        load(TrackerSettings, values)
    assert load(TrackerSettings, {"ball_reports_after_s": 0.0}).ball_reports_after_s == 0.0
