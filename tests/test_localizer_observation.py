"""The observation model: body-frame observations, their covariances, the compiled likelihood."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.localizer import kernels
from services.localizer.observation import (
    SIMSPARK_VISION_NOISE,
    FrameLikelihood,
    LikelihoodSettings,
    ObservationError,
    build_frame,
    camera_height_offset,
    field_geometry,
    missing_line_length,
    point_segment_distance,
    polar_covariance_cartesian,
)
from services.localizer.synthetic import simulate_vision
from shared.field import SIMSPARK_FIELD
from shared.geometry import camera_in_body, polar_to_xyz
from shared.robots import NAO
from shared.schemas import LandmarkSeen, LineSeen, Vision

FIELD = SIMSPARK_FIELD
GEOMETRY = field_geometry(FIELD)
EXACT = LikelihoodSettings(floor_sd=0.0, line_floor_sd=0.0, landmark_gate=1e12, line_gate=1e12)


def _frame(pose, rng=None, pan=0.0, dz=0.0, **kw):
    vision = simulate_vision(FIELD, pose, rng, pan=pan, dz=dz, **kw)
    position, rotation = camera_in_body(NAO, pan, 0.0)
    return build_frame(vision, FIELD, position, rotation)


def test_noise_free_landmarks_land_on_the_field_positions():
    pose = (-4.0, 2.0, math.radians(20.0))
    frame = _frame(pose, pan=math.radians(30.0))
    assert frame.n_landmarks >= 2
    c, s = math.cos(pose[2]), math.sin(pose[2])
    b = frame.landmark_body
    field_xy = np.column_stack((pose[0] + c * b[:, 0] - s * b[:, 1], pose[1] + s * b[:, 0] + c * b[:, 1]))
    np.testing.assert_allclose(field_xy, frame.landmark_field[:, :2], atol=1e-9)
    np.testing.assert_allclose(b[:, 2], frame.landmark_field[:, 2], atol=1e-9)


def test_polar_covariance_matches_monte_carlo():
    """First-order propagation of the server's polar noise agrees with sampling it (to a few %)."""
    rng = np.random.default_rng(1)
    polar = np.array([[8.0, math.radians(25.0), math.radians(-5.0)]])
    noise = SIMSPARK_VISION_NOISE
    var = noise.polar_variances(polar)[0]
    samples = polar + rng.standard_normal((200_000, 3)) * np.sqrt(var)
    xyz = polar_to_xyz(samples)
    # the calibration offset: uniform per axis
    a = noise.calibration_half_range
    xyz += rng.uniform(-a, a, xyz.shape)
    sampled = np.cov(xyz.T)
    predicted = polar_covariance_cartesian(polar, noise)[0]
    np.testing.assert_allclose(np.diag(predicted), np.diag(sampled), rtol=0.03)
    assert predicted[0, 1] == pytest.approx(sampled[0, 1], rel=0.05, abs=1e-8)


def test_likelihood_peaks_at_the_true_pose():
    pose = np.array([3.0, -2.0, math.radians(150.0)])
    frame = _frame(tuple(pose))
    likelihood = FrameLikelihood(frame, GEOMETRY, LikelihoodSettings())
    offsets = np.array([[0, 0, 0], [0.05, 0, 0], [0, -0.05, 0], [0, 0, math.radians(1.0)], [0.5, 0.5, 0.1]])
    ll = likelihood(pose + offsets).log_likelihood
    assert np.argmax(ll) == 0
    assert ll[0] == pytest.approx(0.0, abs=0.5)  # only the distance map's interpolation error remains
    assert np.all(ll[1:] < ll[0] - 1.0)


def test_compiled_likelihood_equals_the_direct_quadratic_form():
    """The matrix-product evaluation is the body-frame Mahalanobis distance, landmark by landmark."""
    rng = np.random.default_rng(2)
    truth = (-6.0, 1.0, math.radians(10.0))
    frame = _frame(truth, rng, with_lines=False)
    dz, dz_var = -0.02, 1e-4
    settings = LikelihoodSettings(floor_sd=0.01, landmark_gate=1e12)
    poses = np.array(truth) + rng.normal(0.0, [0.2, 0.2, 0.05], (50, 3))
    ll = FrameLikelihood(frame, GEOMETRY, settings, dz, dz_var)(poses).log_likelihood
    expected = []
    for x, y, th in poses:
        c, s = math.cos(th), math.sin(th)
        total = 0.0
        for lf, lb, cov in zip(frame.landmark_field, frame.landmark_body, frame.landmark_cov):
            d = lf[:2] - (x, y)
            pred = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], lf[2]])
            e = pred - (lb + (0.0, 0.0, dz))
            full = cov + 0.01**2 * np.eye(3) + np.diag([0.0, 0.0, dz_var])
            total += -0.5 * e @ np.linalg.solve(full, e)
        # landmarks a pose puts in view but the frame does not report cost a penalty
        expected.append(total)
    missing = FrameLikelihood(frame, GEOMETRY, settings, dz, dz_var)(poses).n_items - frame.n_landmarks
    np.testing.assert_allclose(ll + settings.missing_landmark_penalty * missing, expected, rtol=1e-9, atol=1e-9)


def test_one_outlier_costs_at_most_half_the_gate():
    """A landmark reported 3 m off does not make the true pose unlikely: its cost is capped."""
    truth = (0.0, 0.0, 0.0)
    vision = simulate_vision(FIELD, truth)
    bad = vision.landmarks[0]
    d, az, el = bad.polar
    corrupted = Vision(
        landmarks=[LandmarkSeen(bad.name, (d + 3.0, az, el))] + vision.landmarks[1:], lines=vision.lines
    )
    position, rotation = camera_in_body(NAO, 0.0, 0.0)
    settings = LikelihoodSettings()
    clean = FrameLikelihood(build_frame(vision, FIELD, position, rotation), GEOMETRY, settings)
    dirty = FrameLikelihood(build_frame(corrupted, FIELD, position, rotation), GEOMETRY, settings)
    pose = np.array([truth])
    assert dirty(pose).log_likelihood[0] >= clean(pose).log_likelihood[0] - settings.landmark_gate / 2 - 1e-9
    # the explained share counts landmarks on their own: 3 of the 4 seen fit
    k = len(vision.landmarks)
    assert dirty(pose).explained[0] == pytest.approx((k - 1) / k)
    assert clean(pose).explained[0] == pytest.approx(1.0)


def test_landmark_expected_in_view_but_missing_is_penalized():
    """SimSpark reports everything in the cone: a pose that puts an unreported flag in view loses."""
    truth = (0.0, 0.0, 0.0)
    vision = simulate_vision(FIELD, truth)
    assert {lm.name for lm in vision.landmarks} >= {"G1R", "G2R"}
    position, rotation = camera_in_body(NAO, 0.0, 0.0)
    without = Vision(landmarks=[lm for lm in vision.landmarks if lm.name != "G1R"], lines=vision.lines)
    score = FrameLikelihood(build_frame(without, FIELD, position, rotation), GEOMETRY, EXACT)(np.array([truth]))
    assert score.n_items[0] == score.n_observations + 1
    assert score.explained[0] < 1.0


def test_distance_map_matches_exact_distances():
    rng = np.random.default_rng(3)
    pts = np.column_stack((rng.uniform(-16, 16, 5000), rng.uniform(-11, 11, 5000)))
    exact, _ = point_segment_distance(pts, FIELD.lines_array)
    exact2 = np.min(exact, axis=1) ** 2
    approx = GEOMETRY.distance_map.squared_distance(pts[:, 0], pts[:, 1])
    res = GEOMETRY.distance_map.resolution
    near = np.sqrt(exact2) < 0.05  # the documented bound, near the lines
    assert np.count_nonzero(near) > 50
    assert np.max(np.abs(approx - exact2)[near]) <= res**2 / 2
    # farther away it may err more (between lines), but never by a line's worth
    assert np.max(np.abs(np.sqrt(approx) - np.sqrt(exact2))) < 0.05


def test_both_team_frames_share_one_distance_map():
    assert field_geometry(FIELD.in_team_frame("right")).distance_map is GEOMETRY.distance_map


def test_missing_line_length_is_zero_at_the_truth_and_positive_elsewhere():
    truth = np.array([5.0, 3.0, math.radians(-30.0)])
    frame = _frame(tuple(truth))
    moved = truth + (2.0, 0.0, 0.0)
    lengths = missing_line_length(np.array([truth, moved]), frame, GEOMETRY)
    assert lengths[0] == pytest.approx(0.0, abs=GEOMETRY.sample_length)
    assert lengths[1] > 1.0


def test_missing_line_length_of_a_few_poses_equals_that_of_many(monkeypatch):
    """The range-by-range marking (a few poses) and the one-comparison path (many) count the same samples."""
    monkeypatch.setattr(kernels, "missing_lines", None)
    rng = np.random.default_rng(8)
    for _ in range(20):
        truth = np.array([rng.uniform(-12, 12), rng.uniform(-8, 8), rng.uniform(-math.pi, math.pi)])
        frame = _frame(tuple(truth), rng, pan=rng.uniform(-1.5, 1.5))
        poses = truth + rng.normal(0.0, [0.5, 0.5, 0.2], (9, 3))
        together = missing_line_length(poses, frame, GEOMETRY)
        one_by_one = np.concatenate([missing_line_length(p[None, :], frame, GEOMETRY) for p in poses])
        np.testing.assert_array_equal(together, one_by_one)


@pytest.mark.skipif(not kernels.available, reason="numba is not installed (the fast extra)")
def test_the_compiled_missing_line_test_counts_as_numpy(monkeypatch):
    rng = np.random.default_rng(9)
    compiled, numpy_path = [], []
    for _ in range(30):
        truth = np.array([rng.uniform(-12, 12), rng.uniform(-8, 8), rng.uniform(-math.pi, math.pi)])
        frame = _frame(tuple(truth), rng, pan=rng.uniform(-1.5, 1.5))
        poses = truth + rng.normal(0.0, [0.5, 0.5, 0.2], (7, 3))
        dz = rng.normal(0.0, 0.02)
        compiled.append(missing_line_length(poses, frame, GEOMETRY, dz))
        with monkeypatch.context() as m:
            m.setattr(kernels, "missing_lines", None)
            numpy_path.append(missing_line_length(poses, frame, GEOMETRY, dz))
    np.testing.assert_array_equal(np.concatenate(compiled), np.concatenate(numpy_path))


def test_camera_height_offset_from_the_elevations():
    """A body 3 cm lower than the model: the pose-free estimate finds it to a few millimetres."""
    rng = np.random.default_rng(4)
    frame = _frame((-8.0, 0.0, 0.0), rng, dz=-0.03)
    dz, var = camera_height_offset(frame)
    assert dz == pytest.approx(-0.03, abs=3 * math.sqrt(var) + 0.002)
    assert math.sqrt(var) < 0.005


def test_bad_observations_raise():
    position, rotation = camera_in_body(NAO, 0.0, 0.0)
    with pytest.raises(ObservationError, match="distance must be positive"):
        build_frame(Vision(landmarks=[LandmarkSeen("F1L", (-1.0, 0.0, 0.0))]), FIELD, position, rotation)
    with pytest.raises(ObservationError, match="non-finite"):
        build_frame(Vision(lines=[LineSeen((1.0, float("nan"), 0.0), (2.0, 0.0, 0.0))]), FIELD, position, rotation)


def test_unknown_landmark_names_are_set_aside():
    position, rotation = camera_in_body(NAO, 0.0, 0.0)
    vision = Vision(landmarks=[LandmarkSeen("F1L", (5.0, 0.1, 0.0)), LandmarkSeen("X9Z", (3.0, 0.0, 0.0))])
    frame = build_frame(vision, FIELD, position, rotation)
    assert frame.landmark_names == ("F1L",)
    assert frame.ignored_landmarks == ("X9Z",)
