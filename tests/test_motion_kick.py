"""The T1 kick in the offline model (rcsssmj's world, control law and one-cycle action delay), with
the tuned parameters of ``services/motion/params/t1_kick.json``: it moves a still ball at its spot at
least 2 m forward within 15 deg and the robot stays up; a bad parameter file gives an error naming the
bad key; the motion has the keyframes and the duration the file says. Launch speeds, distances and
success rates are measured by ``scripts/tune_kick.py`` (held out) and ``experiments/motion-t1``."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("rcsssmj")
pytest.importorskip("scipy")

from services.motion.kick import (  # noqa: E402
    DT, LEFT, RIGHT, Kick, KickParams, ball_radius, duration_s, kick_spot, load_kick, max_speed_mps,
    min_speed_mps, trial,
)
from services.motion.offline import OfflineT1  # noqa: E402
from services.motion.walk import Walk  # noqa: E402


@pytest.fixture(scope="module")
def sim():
    return OfflineT1()


@pytest.fixture(scope="module")
def walk():
    return Walk()


@pytest.fixture(scope="module")
def kick(walk):
    return Kick(walk, load_kick())


@pytest.mark.parametrize("side", [LEFT, RIGHT])
def test_kick_moves_a_still_ball_forward_and_stays_up(sim, walk, kick, side):
    r = trial(sim, walk, kick, side, max_speed_mps(kick.p), seed=0)
    assert not r["fell"], r
    assert r["distance_m"] >= 2.0, r
    assert abs(r["direction_err_deg"]) <= 15.0, r


def test_kick_spot_is_in_front_of_the_kicking_foot(walk, kick):
    xl, yl = kick_spot(0.0, LEFT, kick.p, walk)
    xr, yr = kick_spot(0.0, RIGHT, kick.p, walk)
    # mirrored legs, mirrored spots; the ball clears the sole's front edge
    assert yl > 0.0 > yr
    assert xl == pytest.approx(xr, abs=1e-3) and yl == pytest.approx(-yr, abs=2e-3)
    assert xl > walk.t1.left.sole_half_size[0] + ball_radius() - 0.05
    with pytest.raises(ValueError, match="turn"):
        kick_spot(kick.p.max_direction_rad + 0.1, LEFT, kick.p, walk)


def _data():
    return json.loads(json.dumps(load_kick().to_dict()))


@pytest.mark.parametrize("change, key", [
    (lambda d: d.update(kp_lge=100.0), "kp_lge"),
    (lambda d: d.update(kp_leg=-1.0), "kp_leg"),
    (lambda d: d.pop("frames"), "frames"),
    (lambda d: d["frames"][1].update(foot_q=0.1), "frames[1].foot_q"),
    (lambda d: d["frames"][1].update(foot_z=2.0), "frames[1].foot_z"),
    (lambda d: d["frames"][0].pop("s"), "frames[0].s"),
    (lambda d: d["frames"][-1].update(foot_x=0.1), "frames[-1]"),
    (lambda d: d.update(swing=99), "swing"),
    (lambda d: d.update(speed_table=[[0.2, 2.0], [0.4, 3.0]]), "speed_table"),
])
def test_a_bad_parameter_names_the_key(change, key):
    data = _data()
    change(data)
    with pytest.raises(ValueError) as err:
        KickParams(data)
    assert key in str(err.value)


def test_a_bad_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "kick.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not JSON"):
        load_kick(bad)
    data = _data()
    data["frames"][1]["foot_x"] = "far"
    bad.write_text(json.dumps({"params": data}))
    with pytest.raises(ValueError, match=r"frames\[1\]\.foot_x"):
        load_kick(bad)


def test_keyframes_and_duration_are_the_files(walk, kick):
    p = kick.p
    for v in (min_speed_mps(p), max_speed_mps(p)):
        seconds = kick.start(LEFT, v, walk.stance_deg())
        cycles = 0
        while kick.step() is not None:
            cycles += 1
        swing = p.swing_s(v)
        expected = sum(f["s"] for i, f in enumerate(p.frames) if i != p.swing) + swing
        assert seconds == pytest.approx(expected, abs=DT * len(p.frames))
        assert cycles * DT == pytest.approx(seconds, abs=1e-9)
        assert duration_s(p, v) == pytest.approx(seconds, abs=1e-9)
        assert len(kick._frames) == len(p.frames)
    # the kick ends in the stance it was built on (the walk's), where the walk takes over
    kick.start(RIGHT, max_speed_mps(p), walk.stance_deg())
    last = None
    while (cmd := kick.step()) is not None:
        last = cmd[:, 0].copy()
    assert np.allclose(last, kick.stance, atol=1e-9)


def test_a_faster_ask_swings_faster(kick):
    p = kick.p
    if len(p.speed_table) < 2:
        pytest.skip("one-row speed table")
    assert p.swing_s(max_speed_mps(p)) < p.swing_s(min_speed_mps(p))
    assert math.isclose(p.swing_s(100.0), p.swing_s(max_speed_mps(p)))
