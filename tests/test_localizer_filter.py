"""The Localizer on synthetic percepts (SimSpark's noise model applied to known poses)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.localizer.motion import compose
from services.localizer.particle_filter import (
    Localizer,
    LocalizerError,
    LocalizerParams,
    PoseEstimate,
    mirror_pose,
)
from services.localizer.synthetic import simulate_vision
from shared.field import SIMSPARK_FIELD
from shared.robots import NAO
from shared.schemas import AgentId, Percept

FIELD = SIMSPARK_FIELD


def percept(cycle, vision=None, *, pan=0.0, odometry=None, play_mode="PlayOn", acc=(0.0, 0.0, 9.81), side="left"):
    return Percept(
        agent=AgentId("T", 2, side),
        cycle=cycle,
        server_time_s=cycle * 0.02,
        game_time_s=cycle * 0.02,
        play_mode=play_mode,
        joints_rad={"hj1": pan, "hj2": 0.0, "llj1": 0.0, "rlj1": 0.0},
        acc_mps2=acc,
        vision=vision,
        odometry=odometry,
    )


def run_static(loc, truth, rng, frames=10, start=0, **kw):
    """Percepts of a body standing at ``truth``: vision every third cycle. Returns the last estimate."""
    est = None
    for k in range(3 * frames):
        cycle = start + k
        vision = simulate_vision(FIELD, truth, rng, **kw) if k % 3 == 0 else None
        est = loc.update(percept(cycle, vision, pan=kw.get("pan", 0.0)))
    return est


def errors(est: PoseEstimate, truth) -> tuple[float, float]:
    heading = (est.theta - truth[2] + math.pi) % (2 * math.pi) - math.pi
    return math.hypot(est.x - truth[0], est.y - truth[1]), abs(math.degrees(heading))


def test_global_localization_from_nothing():
    """No beam, no prior: a few frames of a view with flags give millimetres and hundredths of a degree."""
    rng = np.random.default_rng(0)
    truth = (-6.5, 2.3, math.radians(-20.0))
    loc = Localizer(FIELD, "left", seed=0)
    est = run_static(loc, truth, rng, frames=10, dz=-0.03, calibration=rng.uniform(-0.005, 0.005, 3))
    position, heading = errors(est, truth)
    assert position < 0.01 and heading < 0.1
    assert est.confidence >= 0.5 and not est.lost and est.vision_frames == 10
    # within 1 cm: each frame also levels the torso from what it sees (observation.level_frame),
    # and the server's calibration offset tilts the elevations a little, which costs the height
    # a few millimetres (the position none)
    assert est.camera_height == pytest.approx(NAO.camera_height - 0.03, abs=0.01)
    assert est.cov.shape == (3, 3) and np.all(np.linalg.eigvalsh(est.cov) > 0)


def test_same_seed_same_estimates_other_seed_same_answer():
    truth = (4.0, -3.0, 2.0)
    runs = []
    for seed in (7, 7, 8):
        rng = np.random.default_rng(123)  # the same percepts
        loc = Localizer(FIELD, "left", seed=seed)
        est = run_static(loc, truth, rng, frames=6)
        runs.append((est.x, est.y, est.theta, loc.particles.copy()))
    assert runs[0][:3] == runs[1][:3]
    np.testing.assert_array_equal(runs[0][3], runs[1][3])
    assert not np.array_equal(runs[0][3][: len(runs[2][3])], runs[2][3][: len(runs[0][3])])
    assert math.hypot(runs[2][0] - truth[0], runs[2][1] - truth[1]) < 0.01


def test_beam_starts_with_the_servers_beam_noise():
    loc = Localizer(FIELD, "left", seed=1)
    loc.beam(-10.0, 0.0, 0.0)
    p = loc.particles
    assert np.all(np.abs(p[:, 0] + 10.0) <= 0.05) and np.all(np.abs(p[:, 1]) <= 0.05)
    assert np.all(np.abs(p[:, 2]) <= math.radians(10.0) + 1e-12)
    assert p[:, 2].std() == pytest.approx(math.radians(20.0) / math.sqrt(12.0), rel=0.1)
    est = loc.update(percept(0))
    assert (est.x, est.y, est.theta) == pytest.approx((-10.0, 0.0, 0.0))
    assert est.confidence < 0.5  # the beam noise is larger than what a confidence >= 0.5 vouches for


def test_walking_with_odometry_is_tracked():
    """A walk along a curve, odometry with 5 % scale error: the filter stays within a couple of cm."""
    rng = np.random.default_rng(2)
    loc = Localizer(FIELD, "left", seed=2)
    pose = np.array([-8.0, -2.0, 0.3])
    loc.beam(*pose)
    odo = np.array([100.0, 50.0, 1.0])  # an arbitrary odometry frame
    worst = 0.0
    for cycle in range(300):
        step = np.array([0.012, 0.002, math.radians(0.4)])  # 0.6 m/s forward, turning left
        pose = compose(pose[None, :], step)[0]
        odo = compose(odo[None, :], step * 1.05)[0]  # the walk engine overestimates by 5 %
        vision = simulate_vision(FIELD, tuple(pose), rng) if cycle % 3 == 0 else None
        est = loc.update(percept(cycle, vision, odometry=tuple(odo)))
        if cycle > 30:
            worst = max(worst, errors(est, pose)[0])
    assert worst < 0.05
    assert errors(est, pose)[0] < 0.02 and errors(est, pose)[1] < 0.3


def test_body_heading_while_the_head_pans():
    """The camera chain removes the neck yaw: the estimate is the torso's heading."""
    rng = np.random.default_rng(3)
    truth = (-6.0, 1.0, math.radians(15.0))
    loc = Localizer(FIELD, "left", seed=3)
    est = None
    for k in range(90):
        pan = math.radians(80.0) * math.sin(2 * math.pi * k / 90)
        vision = simulate_vision(FIELD, truth, rng, pan=pan) if k % 3 == 0 else None
        est = loc.update(percept(k, vision, pan=pan))
    position, heading = errors(est, truth)
    assert position < 0.01 and heading < 0.1


def test_lines_only_view_is_ambiguous_until_a_flag_is_seen():
    """At the halfway line facing the touch line the mirrored pose sees the same: no confidence.

    Turning the head to see a flag tells the halves apart.
    """
    rng = np.random.default_rng(4)
    truth = (0.0, 9.0, math.radians(90.0))
    loc = Localizer(FIELD, "left", seed=4)
    est = run_static(loc, truth, rng, frames=8)
    assert est.confidence < 0.5
    both = [tuple(truth), tuple(mirror_pose(np.array(truth)))]
    assert min(errors(est, t)[0] for t in both) < 0.05 or est.confidence < 0.2
    # now look left along the touch line, where F1L is in view
    pan = math.radians(85.0)
    est = run_static(loc, truth, rng, frames=8, start=100, pan=pan)
    position, heading = errors(est, truth)
    assert position < 0.02 and heading < 0.2 and est.confidence >= 0.5


def test_kidnap_is_detected_and_recovered():
    rng = np.random.default_rng(5)
    first, second = (-3.0, -4.0, 0.4), (9.0, 5.0, -2.4)
    loc = Localizer(FIELD, "left", seed=5)
    run_static(loc, first, rng, frames=10)
    est = run_static(loc, second, rng, frames=4, start=100)
    position, heading = errors(est, second)
    assert position < 0.02 and heading < 0.3 and est.confidence >= 0.5
    assert est.vision_frames <= 4  # the hypothesis is new


def test_an_outlier_does_not_move_the_estimate():
    rng = np.random.default_rng(6)
    truth = (-6.0, 1.0, 0.0)
    loc = Localizer(FIELD, "left", seed=6)
    run_static(loc, truth, rng, frames=10)
    vision = simulate_vision(FIELD, truth, rng)
    name, (d, az, el) = vision.landmarks[0].name, vision.landmarks[0].polar
    from shared.schemas import LandmarkSeen, Vision

    bad = Vision(landmarks=[LandmarkSeen(name, (d * 0.7, az + 0.1, el))] + vision.landmarks[1:], lines=vision.lines)
    est = loc.update(percept(40, bad))
    assert errors(est, truth)[0] < 0.01


def test_vision_is_ignored_while_fallen_and_a_get_up_is_suspected_as_a_move():
    rng = np.random.default_rng(7)
    truth = (2.0, 2.0, 1.0)
    loc = Localizer(FIELD, "left", seed=7)
    run_static(loc, truth, rng, frames=6)
    lying = (9.81, 0.0, 0.0)  # on its back
    before = loc.estimate
    est = loc.update(percept(100, simulate_vision(FIELD, (5.0, 5.0, 0.0), rng), acc=lying))
    assert (est.x, est.y) == pytest.approx((before.x, before.y), abs=1e-3)
    # up again, elsewhere (the referee moved it): found from the view
    est = run_static(loc, (-2.0, -7.0, -0.5), rng, frames=5, start=200)
    assert errors(est, (-2.0, -7.0, -0.5))[0] < 0.02


def test_right_team_uses_its_own_frame():
    """A right-team agent's view is the field mirrored; its estimate is in its own frame."""
    rng = np.random.default_rng(8)
    truth = (-5.0, 0.0, 0.0)  # own frame: own goal behind it
    right_field = FIELD.in_team_frame("right")
    loc = Localizer(FIELD, "right", seed=8)
    est = None
    for k in range(30):
        vision = simulate_vision(right_field, truth, rng) if k % 3 == 0 else None
        est = loc.update(percept(k, vision, side="right"))
    assert errors(est, truth)[0] < 0.01


@pytest.mark.parametrize("preset", ["paper_algorithm1", "flat_likelihood"])
def test_baseline_presets_localize_coarsely(preset):
    rng = np.random.default_rng(9)
    truth = (-6.0, 1.0, 0.1)
    loc = Localizer(FIELD, "left", params=getattr(LocalizerParams, preset)(), seed=9)
    loc.beam(*truth)
    est = run_static(loc, truth, rng, frames=10)
    assert errors(est, truth)[0] < 0.3
    assert loc.params.estimator != "refined"


def test_bad_arguments_raise():
    with pytest.raises(LocalizerError, match="side"):
        Localizer(FIELD, "middle")
    with pytest.raises(LocalizerError, match="n_particles"):
        LocalizerParams(n_particles=3)
    with pytest.raises(LocalizerError, match="estimator"):
        LocalizerParams(estimator="median")
    with pytest.raises(LocalizerError, match="finite"):
        Localizer(FIELD, "left").beam(float("nan"), 0.0, 0.0)


def test_before_any_vision_the_filter_is_lost():
    est = Localizer(FIELD, "left", seed=10).update(percept(0))
    assert est.lost and est.confidence == 0.0 and est.vision_frames == 0
    assert est.n_particles == 1000


def _standing_with_odometry(loc, truth, rng, frames, players=()):
    """A body standing at ``truth`` whose walk engine reports no motion; ``players`` are seen in every frame."""
    from shared.schemas import Vision

    est = None
    for k in range(3 * frames):
        vision = None
        if k % 3 == 0:
            seen = simulate_vision(FIELD, truth, rng)
            vision = Vision(landmarks=seen.landmarks, lines=seen.lines, players=list(players))
        est = loc.update(percept(k, vision, odometry=(0.0, 0.0, 0.0)))
    return est


def test_a_body_nobody_can_push_averages_its_frames_longer():
    """Odometry still, legs still: the quiet motion floor, unless another robot is near enough to push."""
    from shared.schemas import PlayerSeen

    truth = (-4.0, 1.0, math.radians(10.0))
    alone = Localizer(FIELD, "left", seed=1)
    crowded = Localizer(FIELD, "left", seed=1)
    alone.beam(*truth)
    crowded.beam(*truth)
    near = PlayerSeen("Other", 3, {"head": (0.8, 0.2, -0.3)})
    own_arm = PlayerSeen("T", 2, {"llowerarm": (0.2, 0.5, -1.0)})  # its own arm is no pusher
    est_alone = _standing_with_odometry(alone, truth, np.random.default_rng(2), 40, players=[own_arm])
    est_crowded = _standing_with_odometry(crowded, truth, np.random.default_rng(2), 40, players=[near])
    # the heading: the position variance also holds the calibration offset, the same for both
    assert est_alone.cov[2, 2] < 0.5 * est_crowded.cov[2, 2]
    assert errors(est_alone, truth)[0] < 0.005


@pytest.mark.parametrize("penalty", [0.0, None])
def test_a_lines_only_view_after_an_unseen_push_does_not_flip_to_the_mirror(penalty):
    """Pushed 0.36 m while only lines are in view (facing a touch line): the sensor reset offers the
    pushed pose, which the best moves to, and the mirror pose, which fits lines exactly as well. The
    mirror must not take over; without the newborn's penalty it ties with the best (the control)."""
    rng = np.random.default_rng(5)
    truth = (1.0, -8.0, math.radians(-90.0))
    params = LocalizerParams() if penalty is None else LocalizerParams(reset_birth_penalty=penalty)
    loc = Localizer(FIELD, "left", params=params, seed=5)
    loc.beam(*truth)
    run_static(loc, truth, rng, frames=20)
    pushed = (truth[0] + 0.3, truth[1] + 0.2, truth[2])
    mirror = mirror_pose(np.array(pushed))
    confidences_at_mirror = []
    for k in range(12):
        est = run_static(loc, pushed, rng, frames=1, start=60 + 3 * k)
        assert loc.last_update["n_observations"] > 0 and not est.lost or k == 0
        if math.hypot(est.x - mirror[0], est.y - mirror[1]) < 0.5:
            confidences_at_mirror.append(est.confidence)
    if penalty is None:
        assert confidences_at_mirror == []
        assert errors(est, pushed)[0] < 0.02 and est.confidence >= 0.5
    else:
        assert confidences_at_mirror  # the twins tie: the estimate may flip


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: LocalizerParams(reset_birth_penalty=-1.0), "reset_birth_penalty"),
        (lambda: LocalizerParams(contact_distance_m=float("nan")), "contact_distance_m"),
        (lambda: LocalizerParams(contact_memory_s=-0.5), "contact_memory_s"),
    ],
)
def test_bad_recovery_and_contact_settings_are_refused(make, match):
    with pytest.raises(LocalizerError, match=match):
        make()


def test_the_server_standing_the_robot_up_elsewhere_is_a_kidnap_found_at_once():
    """rcssservermj's referee stands a robot that lay 15 s at the touchline with every joint at 0: the attitude
    restarts from the accelerometer at once (the gyroscope saw no turn) and the next frames find the new pose."""
    rng = np.random.default_rng(5)
    loc = Localizer(FIELD, "left", seed=1)
    here, there = (-3.0, 1.0, 0.3), (2.0, -9.5, math.pi / 2)
    run_static(loc, here, rng, frames=15)
    bent = {"hj1": 0.0, "hj2": 0.0, "llj1": 0.6, "rlj1": 0.6}

    def p(cycle, joints, acc, vision=None):
        return Percept(AgentId("T", 2), cycle, cycle * 0.02, cycle * 0.02, "PlayOn", joints_rad=joints, acc_mps2=acc,
                       vision=vision)

    for k in range(45, 120):  # lying on its back, no frames used
        loc.update(p(k, bent, (9.81, 0.0, 0.0)))
    assert loc._lying()
    cycle = 120
    est = loc.update(p(cycle, {"hj1": 0.0, "hj2": 0.0, "llj1": 0.0, "rlj1": 0.0}, (0.0, 0.0, 9.81)))
    assert not loc._lying()  # at once, not after the accelerometer's quiet samples
    for k in range(1, 30):
        vision = simulate_vision(FIELD, there, rng) if k % 3 == 0 else None
        est = loc.update(p(cycle + k, bent, (0.0, 0.0, 9.81), vision))
    assert errors(est, there)[0] < 0.1
