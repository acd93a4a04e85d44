"""The ball's rolling model and Kalman filter, on field-frame measurements (no camera)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.tracker.ball import (
    BallModel,
    BallTracker,
    BallTrackerParams,
    FiniteDifferenceBall,
    TrackerInputError,
    delayed_position_model,
)

VISION_PERIOD = 3  # cycles between vision frames
R_SD = 0.01  # m, measurement sd used by these tests


def roll(model: BallModel, state, cycles: int) -> np.ndarray:
    """(cycles + 1, 4) true states, stepping the model."""
    out = [np.asarray(state, dtype=float)]
    for _ in range(cycles):
        out.append(model.step(out[-1]))
    return np.array(out)


def run_filter(tracker, truth: np.ndarray, rng: np.random.Generator, sd: float = R_SD) -> np.ndarray:
    """Feed ``truth`` (N, 4) to ``tracker``: predict every cycle, a noisy position every 3rd. Returns estimates."""
    r = np.eye(2) * sd**2
    estimates = []
    for k, s in enumerate(truth):
        if k:
            tracker.predict(1)
        if k % VISION_PERIOD == 0:
            tracker.update_vision(s[:2] + rng.normal(0.0, sd, 2), r)
        estimates.append(tracker.state)
    return np.array(estimates)


# --- the model ---------------------------------------------------------------------


@pytest.mark.parametrize("decay, friction", [(0.979, 0.0), (0.98, 0.3)])
def test_closed_forms_match_stepping(decay, friction):
    model = BallModel(decay_per_cycle=decay, rolling_friction_mps2=friction)
    states = roll(model, [0.0, 0.0, 3.0, 0.0], 400)
    k_stop = model.cycles_to_stop(3.0)
    for k in (1, 7, 50, int(k_stop)):
        assert model.distance_after(3.0, k) == pytest.approx(states[k, 0], abs=1e-9)
        assert model.speed_after(3.0, k) == pytest.approx(states[k, 2], abs=1e-9)
    # The stepped speed crosses the stop speed between floor(K) and ceil(K).
    speeds = states[:, 2]
    first_stopped = int(np.argmax(speeds <= model.stop_speed_mps))
    assert first_stopped - 1 < k_stop <= first_stopped
    assert model.stop_distance(3.0) == pytest.approx(states[first_stopped, 0], abs=model.stop_speed_mps * model.cycle_s)


@pytest.mark.parametrize("friction", [0.0, 0.3])
def test_cycles_to_travel_inverts_distance(friction):
    model = BallModel(rolling_friction_mps2=friction)
    for k in (0.5, 10.0, 60.0):
        d = model.distance_after(2.0, k)
        assert model.cycles_to_travel(2.0, d) == pytest.approx(k, abs=1e-6)
    assert model.cycles_to_travel(2.0, model.stop_distance(2.0) + 0.01) is None


def test_transition_matrix_is_the_power_of_one_step():
    model = BallModel()
    assert np.allclose(model.transition_matrix(5), np.linalg.matrix_power(model.transition_matrix(1), 5))
    x = np.array([1.0, 2.0, 1.5, -0.5])
    assert np.allclose(model.transition_matrix(1) @ x, model.step(x))


def test_model_rejects_bad_parameters():
    with pytest.raises(ValueError, match="decay_per_cycle"):
        BallModel(decay_per_cycle=1.0)
    with pytest.raises(ValueError, match="rolling_friction"):
        BallModel(rolling_friction_mps2=-0.1)


def test_delayed_position_model_runs_the_model_backwards():
    model = BallModel()
    states = roll(model, [0.0, 0.0, 2.0, 1.0], 15)
    h, extra = delayed_position_model(model, 15, accel_sd_mps2=0.5)
    assert np.allclose(h @ states[-1], states[0][:2], atol=1e-12)
    assert extra == pytest.approx(0.25 * 0.3**3 / 3)


# --- the filter ----------------------------------------------------------------------


@pytest.mark.parametrize("model", [BallModel(), BallModel(decay_per_cycle=0.985, rolling_friction_mps2=0.3)])
def test_rolling_ball_converges(model):
    rng = np.random.default_rng(1)
    truth = roll(model, [-4.0, 2.0, 2.5, -0.6], 150)
    tracker = BallTracker(BallTrackerParams(model=model))
    est = run_filter(tracker, truth, rng)
    late = slice(50, None)  # after 1 s
    pos_err = np.hypot(*(est[late, :2] - truth[late, :2]).T)
    vel_err = np.hypot(*(est[late, 2:] - truth[late, 2:]).T)
    assert np.sqrt(np.mean(pos_err**2)) < 0.01
    assert np.sqrt(np.mean(vel_err**2)) < 0.08
    assert tracker.counters["gate_events"] == 0
    assert tracker.counters["vision_updates"] == 51


# The vision noise of a ball about 2.3 m away: 0.15 deg of azimuth is 6 mm sideways. With three
# frames 0.06 s apart a straight-line fit cannot do better than sd / (0.06 sqrt 2) per axis.
KICK_SD = 0.006


def kick_scenario(params: BallTrackerParams, seed: int) -> tuple[float, BallTracker]:
    """Ball at rest for 1 s, kicked to (3, 1) m/s one cycle after a vision frame.

    Returns the velocity error (m/s) right after the third vision frame after the kick, and the tracker.
    """
    rng = np.random.default_rng(seed)
    model = params.model
    rest = np.tile([1.0, 1.0, 0.0, 0.0], (52, 1))  # cycles 0..51, a frame at 51
    kicked = roll(model, [1.0, 1.0, 3.0, 1.0], 60)
    truth = np.vstack((rest, kicked[1:]))  # kick acts in cycle 52
    tracker = BallTracker(params)
    r = np.eye(2) * KICK_SD**2
    frames_after = 0
    for k, s in enumerate(truth):
        if k > 0:
            tracker.predict(1)
        if k % VISION_PERIOD == 0:
            tracker.update_vision(s[:2] + rng.normal(0.0, KICK_SD, 2), r)
            if k > 52:
                frames_after += 1
                if frames_after == 3:
                    return float(np.hypot(*(tracker.state[2:] - s[2:]))), tracker
    raise AssertionError("scenario too short")


def test_kick_reinitializes_velocity_within_three_frames():
    errors = []
    for seed in range(20):
        err, tracker = kick_scenario(BallTrackerParams(), seed)
        errors.append(err)
        assert tracker.counters["gate_events"] == 1
        assert tracker.counters["outliers_rejected"] == 0
    assert np.sqrt(np.mean(np.square(errors))) < 0.15


def test_without_the_gate_the_kick_is_averaged_away():
    # The gate turned off: the filter's velocity lags the kick (why the gate exists).
    errors = [kick_scenario(BallTrackerParams(gate_probability=1.0), seed)[0] for seed in range(5)]
    assert min(errors) > 0.3


def test_one_outlier_is_one_gate_event_and_is_then_rejected():
    tracker = BallTracker()
    r = np.eye(2) * R_SD**2
    outcomes = []
    for k in range(60):
        if k:
            tracker.predict(1)
        if k % 3 == 0:
            outcomes.append(tracker.update_vision(np.array([0.5, 0.0]) if k == 30 else np.zeros(2), r))
    assert outcomes[10:12] == ["maneuver", "outlier"]
    assert tracker.counters["gate_events"] == 1
    assert tracker.counters["outliers_rejected"] == 1
    assert np.hypot(*tracker.state[:2]) < 0.01
    assert np.hypot(*tracker.state[2:]) < 0.05  # the outlier's 8 m/s is gone


def test_covariance_grows_while_unseen():
    tracker = BallTracker()
    tracker.update_vision(np.zeros(2), np.eye(2) * R_SD**2)
    before = np.trace(tracker.cov[:2, :2])
    tracker.predict(50)
    assert np.trace(tracker.cov[:2, :2]) > before
    assert tracker.age_s == pytest.approx(1.0)


# --- heard reports ---------------------------------------------------------------------


def seen_still_ball(tracker: BallTracker, xy=(2.0, 1.0)) -> None:
    for k in range(30):
        if k:
            tracker.predict(1)
        if k % 3 == 0:
            tracker.update_vision(np.array(xy), np.eye(2) * R_SD**2)


def test_stale_report_is_dropped_and_counted():
    tracker = BallTracker()
    seen_still_ball(tracker)
    before = tracker.state
    assert not tracker.update_report(2.5, 1.0, age_s=1.5, sd_m=0.1)
    assert tracker.counters["reports_stale"] == 1
    assert np.array_equal(tracker.state, before)


def test_implausible_report_is_gated_while_own_vision_is_recent():
    tracker = BallTracker()
    seen_still_ball(tracker)
    before = tracker.state
    assert not tracker.update_report(7.0, -3.0, age_s=0.1, sd_m=0.1)
    assert tracker.counters["reports_gated"] == 1
    assert np.array_equal(tracker.state, before)


def test_gated_report_takes_over_a_track_nobody_confirmed():
    tracker = BallTracker()
    seen_still_ball(tracker)
    tracker.predict(100)  # 2 s without seeing it
    assert tracker.update_report(7.0, -3.0, age_s=0.1, sd_m=0.1)
    assert tracker.counters["reports_reinit"] == 1
    assert tracker.state[:2] == pytest.approx([7.0, -3.0])


def test_consistent_report_is_fused_and_reduces_uncertainty():
    tracker = BallTracker()
    seen_still_ball(tracker)
    tracker.predict(30)
    before = np.trace(tracker.cov[:2, :2])
    assert tracker.update_report(2.0, 1.0, age_s=0.2, sd_m=0.05)
    assert np.trace(tracker.cov[:2, :2]) < before
    assert tracker.counters["reports_fused"] == 1
    assert tracker.age_s == 0.0


def test_report_age_is_taken_into_account():
    # A rolling ball, seen until cycle 30; at cycle 60 a teammate reports where it was at cycle 45.
    model = BallModel()
    truth = roll(model, [0.0, 0.0, 2.0, 0.0], 60)

    def fused(age_s: float) -> float:
        rng = np.random.default_rng(3)
        tracker = BallTracker()
        run_filter(tracker, truth[:31], rng)
        tracker.predict(30)
        tracker.update_report(*truth[45, :2], age_s=age_s, sd_m=0.02)
        return abs(tracker.state[0] - truth[60, 0])

    assert fused(0.3) < 0.02
    assert fused(0.3) < fused(0.0)  # ignoring the age pulls the ball back to where it was


def test_a_report_starts_an_unseen_track():
    tracker = BallTracker()
    assert tracker.update_report(3.0, 4.0, age_s=0.0, sd_m=0.2)
    assert tracker.initialized and tracker.state[:2] == pytest.approx([3.0, 4.0])


@pytest.mark.parametrize(
    "call",
    [
        lambda t: t.update_report(0.0, 0.0, age_s=-0.1, sd_m=0.1),
        lambda t: t.update_report(0.0, 0.0, age_s=0.1, sd_m=0.0),
        lambda t: t.update_report(math.nan, 0.0, age_s=0.1, sd_m=0.1),
        lambda t: t.update_vision(np.array([math.inf, 0.0]), np.eye(2)),
        lambda t: t.update_vision(np.zeros(2), np.zeros((2, 2))),
        lambda t: t.update_vision(np.zeros(2), np.eye(3)),
        lambda t: t.predict(-1),
    ],
)
def test_bad_input_raises(call):
    with pytest.raises(TrackerInputError):
        call(BallTracker())


# --- the baseline ----------------------------------------------------------------------


def test_finite_difference_velocity_of_a_straight_roll():
    fd = FiniteDifferenceBall(window_frames=2)
    r = np.eye(2) * 1e-6
    for k in range(7):
        if k:
            fd.predict(1)
        if k % 3 == 0:
            fd.update_vision(np.array([0.02 * k, 0.0]), r)  # 1 m/s along x
    assert fd.state[2:] == pytest.approx([1.0, 0.0])
    assert fd.extrapolate(10)[0][0] == pytest.approx(0.12 + 0.2)


def test_kalman_beats_finite_difference_on_velocity():
    model = BallModel()
    truth = roll(model, [-4.0, 2.0, 2.5, -0.6], 150)
    errors = {}
    for name, tracker in (("kf", BallTracker()), ("fd", FiniteDifferenceBall())):
        est = run_filter(tracker, truth, np.random.default_rng(5))
        errors[name] = np.sqrt(np.mean(np.sum((est[30:, 2:] - truth[30:, 2:]) ** 2, axis=1)))
    assert errors["kf"] < 0.5 * errors["fd"]


def test_a_consistent_report_corrects_each_axis_by_its_own_innovation():
    # A track started by a teammate's report at (2.95, 0.23), nobody seeing the ball; 4 cycles later the next
    # report says (2.953, 0.245). The fused estimate lies between the two on both axes, with no velocity to
    # speak of (a flat z against filterpy's H x once corrected y by x - y: y = 1.9 m and vy = 6 m/s here, as
    # in a traced game).
    tracker = BallTracker()
    assert tracker.update_report(2.95, 0.23, age_s=0.02, sd_m=0.2)
    tracker.predict(4)
    assert tracker.update_report(2.953, 0.245, age_s=0.02, sd_m=0.2)
    x, y, vx, vy = tracker.state
    assert 2.95 <= x <= 2.953 and 0.23 <= y <= 0.245
    assert math.hypot(vx, vy) < 0.5
    assert tracker.state.shape == (4,) and tracker.cov.shape == (4, 4)
    # And a rolling ball reported along its way stays on its line (y = -1) at its speed.
    model = BallModel()
    truth = roll(model, [0.0, -1.0, 2.0, 0.0], 80)
    tracker = BallTracker()
    run_filter(tracker, truth[:31], np.random.default_rng(5))
    for c in range(31, 81):
        tracker.predict(1)
        if c % 2 == 0:
            tracker.update_report(*truth[c - 1, :2], age_s=0.02, sd_m=0.05)
    assert tracker.state[:2] == pytest.approx(truth[80, :2], abs=0.05)
    assert tracker.state[2:] == pytest.approx(truth[80, 2:], abs=0.2)


def _kicked_while_looking_away(tracker: BallTracker, reports) -> tuple[np.ndarray, np.ndarray]:
    """A ball seen lying at (2, 1); the agent looks away, and 0.1 s later the ball is kicked at 5 m/s along +x.
    ``reports(cycle, truth_row)`` -> (x, y) or None is heard every 2 cycles (the content one cycle old).
    Returns the estimate and the truth 0.3 s after the kick."""
    seen_still_ball(tracker)
    tracker.predict(5)
    truth = roll(BallModel(), [2.0, 1.0, 5.0, 0.0], 15)
    for k in range(1, 16):
        tracker.predict(1)
        if k % 2 == 0:
            xy = reports(k, truth[k - 1])
            if xy is not None:
                tracker.update_report(*xy, age_s=0.02, sd_m=0.2)
    return tracker.state, truth[15]


def test_two_teammates_agreeing_on_a_kicked_ball_restart_the_track_of_an_agent_that_looked_away():
    # Without the pair rule every report would be gated for a second (the own vision saw the ball lie still).
    rng = np.random.default_rng(11)
    tracker = BallTracker()
    state, truth = _kicked_while_looking_away(tracker, lambda k, t: t[:2] + rng.normal(0.0, 0.02, 2))
    assert tracker.counters["reports_maneuver"] == 1 and tracker.counters["reports_gated"] == 1
    assert state[:2] == pytest.approx(truth[:2], abs=0.1)
    assert state[2:] == pytest.approx(truth[2:], abs=1.0)


def test_gated_reports_that_disagree_do_not_move_a_ball_the_agent_saw():
    # One teammate says the ball is 3 m off, the next 3 m off the other way: both gated, the track kept.
    tracker = BallTracker()
    state, _ = _kicked_while_looking_away(tracker, lambda k, t: (2.0, 4.0) if k % 4 == 0 else (2.0, -2.0))
    assert tracker.counters["reports_maneuver"] == 0 and tracker.counters["reports_gated"] == 7
    assert state[:2] == pytest.approx([2.0, 1.0], abs=0.05)
    # A vision frame in between breaks a pair: the report after it is judged against what the agent saw.
    tracker = BallTracker()
    seen_still_ball(tracker)
    assert not tracker.update_report(4.0, 1.0, age_s=0.02, sd_m=0.2)
    tracker.predict(2)
    tracker.update_vision(np.array([2.0, 1.0]), np.eye(2) * R_SD**2)
    tracker.predict(2)
    assert not tracker.update_report(4.2, 1.0, age_s=0.02, sd_m=0.2)
    assert tracker.counters["reports_maneuver"] == 0
