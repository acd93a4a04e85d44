"""rcssservermj's monitor stream (services/mujoco_monitor/rsmp.py) and the platform table (shared/platform.py)."""

from __future__ import annotations

import pytest

from services.mujoco_monitor.rsmp import RSMPError, parse_update
from services.mujoco_monitor.service import MujocoMonitorSettings
from shared.platform import parse_server_url, platform_by_name, platform_of_server

from conftest import FIXTURES


def test_a_full_update_gives_time_ball_play_modes_and_score():
    update = parse_update((FIXTURES / "mujoco" / "monitor_full.rsmp").read_bytes())
    assert update.time_s == pytest.approx(0.04)
    assert update.ball == pytest.approx((0.0, 0.0, 0.1097))
    assert update.play_modes[0] == "BeforeKickOff" and "PlayOn" in update.play_modes
    assert update.play_modes[update.play_mode_index] == "BeforeKickOff"
    assert update.score == (0, 0) and update.game_time_s == 0.0
    assert update.teams == ("<LEFT>", "<RIGHT>")  # nobody has joined yet


def test_a_diff_update_leaves_out_what_did_not_move():
    update = parse_update((FIXTURES / "mujoco" / "monitor_diff.rsmp").read_bytes())
    assert update.time_s == pytest.approx(0.08)
    assert update.ball is None and update.play_modes is None and update.teams is None
    assert update.play_mode_index == 0


def test_garbage_is_a_typed_error():
    with pytest.raises(RSMPError, match="not an RSMP"):
        parse_update(b"(time (now 1.0))")
    full = (FIXTURES / "mujoco" / "monitor_full.rsmp").read_bytes()
    with pytest.raises(RSMPError, match="unreadable"):
        parse_update(full.replace(b"(score_left 0)", b"(score_left zero)"))


def test_monitor_settings_are_checked():
    with pytest.raises(ValueError, match="HOST:PORT"):
        MujocoMonitorSettings(monitor="localhost")
    with pytest.raises(ValueError, match="roll_ball_every_s"):
        MujocoMonitorSettings(roll_ball_every_s=-1.0)


def test_platforms_by_server_url():
    assert parse_server_url("mujoco://127.0.0.1:60000") == ("mujoco", "127.0.0.1", 60000)
    mj = platform_of_server("mujoco")
    assert mj is platform_by_name("rcssservermj")
    assert mj.robot.name == "t1" and mj.codec == "compact" and not mj.sees_lines
    assert mj.measurement_model.azimuth_sd_deg > 0 and mj.vision.azimuth_sd_deg == 0  # our model's error, not the server's
    ss = platform_of_server("simspark")
    assert ss.robot.name == "nao" and ss.codec == "text" and ss.measurement_model is ss.vision
    for bad in ("tcp://x:1", "mujoco://:60000", "simspark://host", "simspark://host:notaport"):
        with pytest.raises(ValueError):
            parse_server_url(bad)
    with pytest.raises(ValueError, match="known"):
        platform_by_name("rcssserver2d")
