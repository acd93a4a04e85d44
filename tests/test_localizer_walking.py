"""The localizer on a real rcssserver3d recording of a walking Nao (tests/fixtures/simspark/walking.jsonl.gz).

The robot walks, turns, kicks, falls twice and gets up, with its head pitched
down about 35 deg; the accelerometer of the real server is 10-20 deg off in
single samples of the walk and there is no odometry. The exact figures live
in ``apollo3d replay localization walking.jsonl.gz --score``; these bounds
fail when the localizer loses the walking robot (without the frames levelling
the torso it is metres off).
"""

from __future__ import annotations

import pytest

from conftest import FIXTURES
from services.localizer.particle_filter import LocalizerParams
from services.localizer.replay import default_params, replay_localization, score_localization

WALKING = FIXTURES / "simspark" / "walking.jsonl.gz"


@pytest.fixture(scope="module")
def score() -> dict:
    return score_localization(str(WALKING), replay_localization(str(WALKING), "simspark"))


def test_the_walking_robot_is_not_lost(score):
    assert score["frames"] > 800
    assert score["xy_median_m"] < 0.05
    assert score["xy_rmse_m"] < 0.05
    assert score["heading_rmse_deg"] < 1.0


def test_a_confident_estimate_is_right_and_comes_back_after_each_getup(score):
    assert score["confident_off_fraction"] <= 0.01
    assert len(score["getups"]) == 2
    assert score["getup_back_max_s"] is not None and score["getup_back_max_s"] <= 1.0


def test_without_levelling_the_frames_the_pitched_head_loses_the_robot():
    """The tilt the attitude filter leaves is what the frames correct: off, the error grows several-fold."""
    params = LocalizerParams(**{**default_params("simspark").__dict__, "level_frames": False})
    off = score_localization(str(WALKING), replay_localization(str(WALKING), "simspark", params))
    assert off["xy_rmse_m"] > 0.03


def test_the_tracker_sees_the_ball_from_the_walking_robot_with_the_localizers_tilt():
    """The tracker takes the levelled tilt from the pose: the ball within centimetres while walking
    (with its own accelerometer-and-gyro tilt alone: median 3.2 cm, RMSE 5.2 cm)."""
    import json
    import math

    from services.localizer.replay import open_recording
    from services.tracker.replay import replay_tracking

    with open_recording(str(WALKING)) as lines:
        records = [json.loads(line) for line in lines]
    errors = []
    for result in replay_tracking(str(WALKING), "simspark"):
        record = records[result["i"]]
        truth = record["truth"]
        if (
            "(B " not in record["raw"].split("(See", 1)[-1]
            or not record["has_see"]
            or truth["torso_tilt_deg"] > 20.0
            or truth["stale_cycles"] != 0
            or result["ball"] is None
        ):
            continue
        errors.append(math.hypot(result["ball"]["x"] - truth["ball_xyz"][0], result["ball"]["y"] - truth["ball_xyz"][1]))
    errors.sort()
    assert len(errors) > 700
    assert errors[len(errors) // 2] < 0.015
