"""The torso attitude filter (shared/attitude.py): against rcssservermj's truth, and its restart rules."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from shared.attitude import AttitudeFilter, AttitudeParams
from shared.geometry import torso_tilt_from_acc

from conftest import FIXTURES
from services.agent_io.mujoco_percept import parse_mujoco_perception
from shared.schemas import AgentId


def _true_pitch(q) -> float:
    """Pitch (rad, nose down positive) of a (w, x, y, z) torso quaternion, in its own heading frame."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    r20 = 2 * (x * z - w * y)
    return math.asin(-r20)


def test_pitch_follows_the_truth_of_a_swaying_t1_where_the_accelerometer_does_not():
    """head_scan: a T1 scanning with its head sways; the accelerometer alone is off by up to ~3 deg."""
    filt = AttitudeFilter()
    err_filter, err_acc = [], []
    for line in (FIXTURES / "mujoco" / "head_scan.jsonl").read_text().splitlines():
        record = json.loads(line)
        if record["block"] != "Apollo3D_1":
            continue
        p = parse_mujoco_perception(record["raw"].encode(), AgentId("Apollo3D", 1, "left")).percept
        _roll, pitch = filt.update(p.server_time_s, p.gyro_dps, p.acc_mps2)
        truth = _true_pitch(record["truth"]["torso_quat"])
        err_filter.append(pitch - truth)
        err_acc.append(torso_tilt_from_acc(p.acc_mps2)[1] - truth)
    rms = lambda e: math.degrees(float(np.sqrt(np.mean(np.square(e)))))  # noqa: E731
    assert rms(err_filter) < 0.3
    assert rms(err_acc) > 2 * rms(err_filter)


def test_at_rest_it_settles_on_the_accelerometer():
    filt = AttitudeFilter()
    acc = (-0.34, 0.1, 9.8)
    for k in range(200):
        roll, pitch = filt.update(k * 0.02, (0.0, 0.0, 0.0), acc)
    assert (roll, pitch) == pytest.approx(torso_tilt_from_acc(acc), abs=1e-3)


def test_a_jolt_is_ignored_and_a_fall_restarts_it():
    filt = AttitudeFilter()
    upright = (0.0, 0.0, 9.81)
    for k in range(50):
        filt.update(k * 0.02, (0.0, 0.0, 0.0), upright)
    # one violent sample (a beam, a push): far from gravity's magnitude, so not a tilt
    filt.update(50 * 0.02, (0.0, 100.0, 0.0), (-25.0, 0.0, 4.0))
    assert abs(filt.pitch) < math.radians(3)
    # leaning 30 deg (a slow fall): quiet samples that disagree for reset_samples cycles in a row
    leaning = (-9.81 * math.sin(0.52), 0.0, 9.81 * math.cos(0.52))
    pitches = [filt.update((51 + k) * 0.02, (0.0, 0.0, 0.0), leaning)[1] for k in range(AttitudeParams().reset_samples)]
    assert pitches[-1] == pytest.approx(torso_tilt_from_acc(leaning)[1])
    assert abs(pitches[0]) < math.radians(10)  # not at the first sample
    # lying on its back, then up again, unseen by the gyroscope: each at the reset_samples-th sample
    n = AttitudeParams().reset_samples
    t = 51 + n
    on_back = (9.81, 0.0, 0.0)
    back = [filt.update((t + k) * 0.02, (0.0, 0.0, 0.0), on_back)[1] for k in range(n)]
    assert abs(back[0] + math.pi / 2) > 0.5 and back[-1] == pytest.approx(-math.pi / 2, abs=1e-6)
    up = [filt.update((t + n + k) * 0.02, (0.0, 0.0, 0.0), (0.0, 0.0, 9.81)) for k in range(n)]
    assert up[-1] == pytest.approx((0.0, 0.0))


def test_a_walks_inconsistent_jolts_do_not_restart_it():
    """Quiet samples scattered 30-60 deg around upright (impacts) never agree: no restart, no fall."""
    filt = AttitudeFilter()
    filt.update(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 9.81))
    rng = np.random.default_rng(1)
    for k in range(1, 500):
        tilt = rng.uniform(math.radians(30), math.radians(60))
        azimuth = rng.uniform(-math.pi, math.pi)
        acc = (9.81 * math.sin(tilt) * math.cos(azimuth), 9.81 * math.sin(tilt) * math.sin(azimuth), 9.81 * math.cos(tilt))
        filt.update(k * 0.02, (0.0, 0.0, 0.0), acc)
        assert abs(filt.roll) < math.radians(25) and abs(filt.pitch) < math.radians(25)


def test_the_gyroscope_follows_a_fall_in_one_step():
    """A 90 deg turn within one cycle (the embedded world's fall) is integrated exactly."""
    filt = AttitudeFilter()
    filt.update(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 9.81))
    rate_dps = math.degrees(math.pi / 2) / 0.02
    _roll, pitch = filt.update(0.02, (0.0, rate_dps, 0.0), (0.0, 0.0, 30.0))  # a jolt: not quiet
    assert pitch == pytest.approx(math.pi / 2, abs=1e-6)


def test_after_a_gap_it_restarts_from_the_accelerometer():
    filt = AttitudeFilter()
    filt.update(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 9.81))
    tilted = (-1.0, 0.0, 9.76)
    roll, pitch = filt.update(5.0, (0.0, 0.0, 0.0), tilted)
    assert (roll, pitch) == pytest.approx(torso_tilt_from_acc(tilted))


def test_bad_gains_are_refused():
    with pytest.raises(ValueError, match="attitude gains"):
        AttitudeParams(k_p=0.0)
