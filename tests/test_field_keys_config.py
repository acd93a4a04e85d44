"""The field model, the key builder, the config loader and the framing helpers."""

import asyncio
import math

import pytest

from shared import keys
from shared.config import ConfigError, ZenohSettings, apply_overrides, load
from shared.field import SIMSPARK_FIELD, field_by_name, wrap_angle
from shared.framing import FrameError, frame, read_frame


def test_simspark_field_matches_the_spec():
    f = SIMSPARK_FIELD
    assert (f.length, f.width) == (30.0, 20.0)
    assert len(f.lines) == 21
    assert f.landmark("G1R").x == 15.0 and f.landmark("G1R").y == pytest.approx(1.05) and f.landmark("G1R").z == 0.8
    assert f.landmark("F2L").x == -15.0 and f.landmark("F2L").y == -10.0
    # The centre circle's chords: 10 of them, every vertex at radius 2.
    circle = [s for s in f.lines if s.name.startswith("circle")]
    assert len(circle) == 10
    for s in circle:
        assert math.hypot(s.x1, s.y1) == pytest.approx(2.0)
        assert s.length == pytest.approx(2 * 2.0 * math.sin(math.radians(18)))


def test_mirroring_negates_positions_and_keeps_names():
    right = SIMSPARK_FIELD.in_team_frame("right")
    assert right.landmark("F1L").x == 15.0 and right.landmark("F1L").y == -10.0
    assert right.in_team_frame("right") is right
    assert right.mirrored().landmark_xyz.tolist() == SIMSPARK_FIELD.landmark_xyz.tolist()
    assert SIMSPARK_FIELD.in_team_frame("left") is SIMSPARK_FIELD
    with pytest.raises(ValueError):
        SIMSPARK_FIELD.in_team_frame("up")


def test_field_geometry_helpers():
    f = SIMSPARK_FIELD
    assert f.in_goal(15.3, 0.0, 0.1) == 1 and f.in_goal(-15.3, 0.5) == -1 and f.in_goal(15.3, 2.0) == 0
    assert f.in_own_penalty_area(-14.0, 2.0) and not f.in_own_penalty_area(-12.0, 0.0)
    assert f.clamp(20.0, -20.0, margin=0.5) == (14.5, -9.5)
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    with pytest.raises(ValueError):
        field_by_name("moon")


def test_keys_layout():
    assert keys.percept("Apollo3D", 3) == "apollo3d/Apollo3D/agent/3/percept"
    assert keys.say("Apollo3D", 3) == "apollo3d/Apollo3D/channel/say/3"
    assert keys.hear("Apollo3D", 11) == "apollo3d/Apollo3D/channel/hear/11"
    assert keys.agent_subtree("T", 5) == "apollo3d/T/agent/5/**"
    assert keys.alive_key("T", 2, "tracker") == "apollo3d/T/agent/2/alive/tracker"
    assert keys.alive_key(None, None, "simulator") == "apollo3d/game/alive/simulator"
    assert keys.TRUTH.startswith("apollo3d/game/")
    for bad in ("a/b", "a*", "", "x" * 65, "sp ace"):
        with pytest.raises(ValueError):
            keys.percept(bad, 1)
    for bad_unum in (0, 100, "3", True):
        with pytest.raises(ValueError):
            keys.percept("T", bad_unum)


def test_config_load_checks_types_and_unknown_keys():
    s = load(ZenohSettings, {"mode": "client", "connect": ["tcp/127.0.0.1:1"]})
    assert s.connect == ["tcp/127.0.0.1:1"]
    with pytest.raises(ConfigError, match="zenoh.connect"):
        load(ZenohSettings, {"connect": "tcp/x"}, prefix="zenoh.")
    with pytest.raises(ConfigError, match="unknown setting"):
        load(ZenohSettings, {"colour": "red"})
    with pytest.raises(ConfigError, match="mode"):
        load(ZenohSettings, {"mode": "broker"})
    values = apply_overrides({}, ["a.b=3", "c=hello", "d=[1, 2]"])
    assert values == {"a": {"b": 3}, "c": "hello", "d": [1, 2]}
    with pytest.raises(ConfigError):
        apply_overrides({}, ["novalue"])


async def _read(data: bytes, limit: int):
    reader = asyncio.StreamReader()
    reader.feed_data(data)
    reader.feed_eof()
    return await read_frame(reader, limit)


async def test_framing_limits_and_truncation():
    assert await _read(frame(b"(syn)"), 100) == b"(syn)"
    assert await _read(b"", 100) is None
    with pytest.raises(FrameError, match="exceeds the limit"):
        await _read(b"\x7f\xff\xff\xff" + b"x" * 10, 1 << 20)
    with pytest.raises(FrameError, match="ended after 3 of 10"):
        await _read(b"\x00\x00\x00\x0aabc", 100)
    with pytest.raises(FrameError, match="inside a length prefix"):
        await _read(b"\x00\x00", 100)
