"""The refinement: Gauss-Newton on the frame likelihood around a pose hypothesis (an iterated EKF)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.localizer import kernels
from services.localizer.observation import build_frame
from services.localizer.refine import PoseTrack, RefineSettings
from services.localizer.synthetic import simulate_vision
from shared.field import SIMSPARK_FIELD
from shared.geometry import camera_in_body
from shared.robots import NAO
from shared.schemas import LandmarkSeen, Vision

FIELD = SIMSPARK_FIELD
SETTINGS = RefineSettings()
#: a standing agent alone: the Localizer fades only with another robot near
STILL = RefineSettings(fade_gate=math.inf)


def _frame(vision, pan=0.0):
    position, rotation = camera_in_body(NAO, pan, 0.0)
    return build_frame(vision, FIELD, position, rotation)


def _track(mean, sd=(0.1, 0.1, math.radians(2.0), 0.05)):
    return PoseTrack(np.asarray(mean, dtype=float), np.diag(np.square(sd)))


@pytest.mark.parametrize("offset", [(0.05, -0.03, 1.0, 0.01), (0.12, -0.08, 2.5, 0.02)])
def test_converges_from_centimetres_off_to_the_exact_pose(offset):
    truth = np.array([-6.0, 1.5, math.radians(30.0), -0.03])
    frame = _frame(simulate_vision(FIELD, tuple(truth[:3]), dz=truth[3]))
    dx, dy, dth_deg, ddz = offset
    track = _track(truth + (dx, dy, math.radians(dth_deg), ddz))
    result = track.update(frame, FIELD, SETTINGS)
    # a MAP estimate: the prior pulls a little (well under a millimetre here)
    np.testing.assert_allclose(track.mean, truth, atol=1e-3)
    assert abs(track.mean[2] - truth[2]) < math.radians(0.01)
    assert result.iterations < SETTINGS.max_iterations
    if dx < 0.1:
        assert result.inlier_fraction == 1.0
    else:  # far lines the prior puts over 0.5 m from any painted line sit this frame out
        assert result.inlier_fraction > 0.7


def test_covariance_is_consistent_with_the_errors():
    """Over noisy single frames, the normalized error e^T P^-1 e averages the state dimension."""
    rng = np.random.default_rng(1)
    truth = np.array([3.0, -4.0, math.radians(120.0), 0.0])
    nees = []
    for _ in range(60):
        frame = _frame(simulate_vision(FIELD, tuple(truth[:3]), rng))
        start = truth + rng.normal(0.0, [0.05, 0.05, 0.01, 0.01])
        track = _track(start, sd=(1.0, 1.0, 0.5, 0.2))  # a vague prior: the frame decides
        track.update(frame, FIELD, SETTINGS)
        e = track.mean - truth
        e[2] = (e[2] + math.pi) % (2 * math.pi) - math.pi
        nees.append(e @ np.linalg.solve(track.cov, e))
    assert 2.0 < np.mean(nees) < 7.0  # chi-square with 4 degrees of freedom averages 4


def test_frames_accumulate_while_standing():
    rng = np.random.default_rng(2)
    truth = np.array([-10.0, -3.0, math.radians(-10.0), -0.02])
    track = _track(truth[:3].tolist() + [0.0])
    sds = []
    for _ in range(10):
        track.update(_frame(simulate_vision(FIELD, tuple(truth[:3]), rng, dz=truth[3])), FIELD, SETTINGS)
        sds.append(math.sqrt(track.cov[0, 0]))
    assert sds[-1] < sds[0] / 2.5  # about 1/sqrt(10)
    assert math.hypot(*(track.mean[:2] - truth[:2])) < 0.005
    assert track.mean[3] == pytest.approx(truth[3], abs=0.003)  # the camera height, from the elevations


def test_an_outlier_is_gated_out():
    rng = np.random.default_rng(3)
    truth = np.array([0.0, 0.0, 0.0, 0.0])
    vision = simulate_vision(FIELD, (0.0, 0.0, 0.0), rng)
    name, (d, az, el) = vision.landmarks[0].name, vision.landmarks[0].polar
    corrupted = Vision(landmarks=[LandmarkSeen(name, (d + 2.0, az, el))] + vision.landmarks[1:], lines=vision.lines)
    track = _track(truth, sd=(0.02, 0.02, 0.005, 0.02))
    result = track.update(_frame(corrupted), FIELD, SETTINGS)
    assert result.inlier_fraction < 1.0
    assert math.hypot(*track.mean[:2]) < 0.01


def test_a_single_line_leaves_the_position_along_it_unknown():
    """Facing a touch line with nothing else in view: the distance to it is known, not where along it."""
    truth = (5.0, -9.0, math.radians(-90.0))
    vision = simulate_vision(FIELD, truth)
    assert len(vision.landmarks) == 0 and len(vision.lines) == 1
    track = _track(list(truth) + [0.0], sd=(0.3, 0.3, 0.05, 0.05))
    track.update(_frame(vision), FIELD, SETTINGS)
    sd = np.sqrt(np.diag(track.cov))
    assert sd[1] < 0.01  # across the line (y)
    assert sd[0] > 0.25  # along the line (x): the prior's 0.3 m barely shrinks


def _calibrated_track(mean, calibration_sd=0.005 / math.sqrt(3.0)):
    sd = (0.02, 0.02, math.radians(0.5), 0.02, calibration_sd, calibration_sd)
    return PoseTrack(np.asarray(mean, dtype=float), np.diag(np.square(sd)))


def test_the_calibration_offset_is_estimated_from_the_disagreement_of_distances_and_angles():
    """rcssserver3d's per-agent offset moves the angles and the line points, not the landmark distances.

    The 6-state track weighs the two against each other and gets nearer the
    offset and the true position than the 4-state track, which cannot tell
    them apart (over a few seeds: the 2-decimal distances of a standing
    agent round the same way frame after frame, so one run alone is noisy).
    """
    truth = np.array([-5.0, 2.0, math.radians(20.0)])
    offset = np.array([0.004, -0.0035, 0.0])
    errors_six, errors_four, offset_errors = [], [], []
    for seed in range(11, 15):
        rng = np.random.default_rng(seed)
        six = _calibrated_track(np.concatenate((truth, [0.0, 0.0, 0.0])))
        four = _track(np.append(truth, 0.0), sd=(0.02, 0.02, math.radians(0.5), 0.02))
        for i in range(300):
            pan = math.radians(60.0) * math.sin(0.05 * i)  # a scanning head sees the offset from many sides
            frame = _frame(simulate_vision(FIELD, tuple(truth), rng, pan=pan, calibration=offset), pan=pan)
            six.update(frame, FIELD, STILL)
            four.update(frame, FIELD, STILL)
        assert six.estimates_calibration and not four.estimates_calibration
        errors_six.append(math.hypot(*(six.mean[:2] - truth[:2])))
        errors_four.append(math.hypot(*(four.mean[:2] - truth[:2])))
        offset_errors.append(math.hypot(*(six.mean[4:6] - offset[:2])))
    assert np.mean(errors_six) < 0.7 * np.mean(errors_four)
    assert np.mean(errors_six) < 0.004
    assert np.mean(offset_errors) < 0.8 * math.hypot(*offset[:2])


def test_estimating_the_offset_costs_little_when_there_is_none():
    rng = np.random.default_rng(12)
    truth = np.array([3.0, -1.0, math.radians(-120.0)])
    six = _calibrated_track(np.concatenate((truth, [0.0, 0.0, 0.0])))
    four = _track(np.append(truth, 0.0), sd=(0.02, 0.02, math.radians(0.5), 0.02))
    for i in range(150):
        pan = math.radians(60.0) * math.sin(0.05 * i)
        frame = _frame(simulate_vision(FIELD, tuple(truth), rng, pan=pan), pan=pan)
        six.update(frame, FIELD, STILL)
        four.update(frame, FIELD, STILL)
    error_six = math.hypot(*(six.mean[:2] - truth[:2]))
    error_four = math.hypot(*(four.mean[:2] - truth[:2]))
    assert error_six < error_four + 0.001
    assert error_six < 0.003
    assert math.hypot(*six.mean[4:6]) < 0.005  # within the prior's range


def test_a_track_needs_four_or_six_states():
    with pytest.raises(ValueError, match="pose track"):
        PoseTrack(np.zeros(5), np.eye(5))


def test_fading_lets_the_track_follow_a_move_its_motion_model_did_not_expect():
    """A push of 4 cm nobody predicted: fading widens the prior so the frame's landmarks pull it over."""
    rng = np.random.default_rng(13)
    before = np.array([-4.0, 0.5, 0.0, 0.0])
    pushed = before + (0.04, -0.03, 0.0, 0.0)
    cov = np.diag(np.square((0.002, 0.002, math.radians(0.05), 0.005)))
    fading, stiff = PoseTrack(before, cov), PoseTrack(before, cov)
    no_fading = RefineSettings(fade_gate=math.inf)
    for _ in range(3):
        frame = _frame(simulate_vision(FIELD, tuple(pushed[:3]), rng))
        fading.update(frame, FIELD, SETTINGS)
        stiff.update(frame, FIELD, no_fading)
    assert math.hypot(*(fading.mean[:2] - pushed[:2])) < 0.005
    assert math.hypot(*(stiff.mean[:2] - pushed[:2])) > 0.01


def test_bad_fading_settings_are_refused():
    with pytest.raises(ValueError, match="fade_gate"):
        RefineSettings(fade_gate=0.0)
    with pytest.raises(ValueError, match="fade_max"):
        RefineSettings(fade_max=0.5)
    assert RefineSettings(fade_gate=math.inf).fade_gate == math.inf  # fading off


@pytest.mark.skipif(not kernels.available, reason="numba is not installed (the fast extra)")
@pytest.mark.parametrize("calibration", [False, True])
@pytest.mark.parametrize("settings", [SETTINGS, STILL], ids=["fading", "still"])
def test_the_compiled_refinement_gives_the_numpy_results(monkeypatch, calibration, settings):
    """The numba kernel and the numpy path: the same states, covariances, counts and iterations."""
    rng = np.random.default_rng(11)
    for k in range(12):
        truth = (rng.uniform(-12, 12), rng.uniform(-8, 8), rng.uniform(-math.pi, math.pi))
        pan = rng.uniform(-1.0, 1.0)
        vision = simulate_vision(FIELD, truth, rng, pan=pan, calibration=rng.uniform(-0.005, 0.005, 3))
        frame = _frame(vision, pan=pan)
        # off by centimetres, and every third one by a push the fading has to find
        off = rng.normal(0.0, [0.05, 0.05, 0.02, 0.01]) + ((0.4, -0.3, 0.0, 0.0) if k % 3 == 2 else 0.0)
        mean = np.append(np.asarray(truth) + off[:3], off[3])
        sd = [0.05, 0.05, 0.02, 0.02]
        if calibration:
            mean, sd = np.append(mean, (0.001, -0.002)), sd + [0.003, 0.003]
        results = []
        for kernel in (kernels.refine, None):
            monkeypatch.setattr(kernels, "refine", kernel)
            track = PoseTrack(mean, np.diag(np.square(sd)))
            results.append((track.update(frame, FIELD, settings), track.mean, track.cov))
        (ra, ma, ca), (rb, mb, cb) = results
        assert (ra.n_observations, ra.iterations) == (rb.n_observations, rb.iterations)
        assert ra.inlier_fraction == pytest.approx(rb.inlier_fraction, abs=1e-12)
        assert ra.chi2 == pytest.approx(rb.chi2, rel=1e-9, abs=1e-9)
        np.testing.assert_allclose(ma, mb, rtol=0, atol=1e-10)
        np.testing.assert_allclose(ca, cb, rtol=1e-8, atol=1e-14)
