"""The localizer on real rcssserver3d recordings, checked against the server's ground truth.

Ground truth (``truth`` of each record, never read by the localizer): the
head centre ``self_xyz`` (with the neck pitch at 0 it has the body's x, y)
and the head's yaw; the body yaw is ``body_yaw_deg`` where the recording has
it (head_pan), else the head yaw (the neck pan was 0). Both in the agent's
own team frame, like the replay's output. Values have 2 decimals.
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from pathlib import Path

import pytest

from services.agent_io.simspark_percept import parse_perception
from services.localizer.replay import ReplayError, main, replay_localization
from shared.field import SIMSPARK_FIELD
from shared.schemas import AgentId

FIXTURES = Path(__file__).parent / "fixtures" / "simspark"


@lru_cache(maxsize=None)
def _cached_records(name: str) -> tuple[dict, ...]:
    return tuple(json.loads(line) for line in (FIXTURES / name).read_text().splitlines() if line.strip())


def _records(name: str) -> list[dict]:
    return [dict(r) for r in _cached_records(name)]


@lru_cache(maxsize=None)
def _replayed(name: str) -> tuple[dict, ...]:
    return tuple(replay_localization(str(FIXTURES / name)))


def _landmarks_in_view(record: dict) -> int:
    percept = parse_perception(record["raw"].encode(), AgentId(**record["agent"])).percept
    if percept.vision is None:
        return -1
    return sum(SIMSPARK_FIELD.has_landmark(lm.name) for lm in percept.vision.landmarks)


def _errors(record: dict, result: dict) -> tuple[float, float]:
    truth = record["truth"]
    body_yaw = truth.get("body_yaw_deg", truth["self_yaw_deg"])
    position = math.hypot(result["x"] - truth["self_xyz"][0], result["y"] - truth["self_xyz"][1])
    heading = abs((result["theta_deg"] - body_yaw + 180.0) % 360.0 - 180.0)
    return position, heading


@pytest.fixture(
    scope="module", params=["static_poses.jsonl", "right_team.jsonl", "head_pan.jsonl", "rolling_ball.jsonl"]
)
def replayed(request) -> tuple[str, list[dict], list[dict]]:
    name = request.param
    return name, _records(name), list(_replayed(name))


def _blocks(records: list[dict]) -> dict[str, list[int]]:
    blocks: dict[str, list[int]] = {}
    for i, r in enumerate(records):
        blocks.setdefault(r["block"], []).append(i)
    return blocks


def test_one_result_per_record_in_order(replayed):
    _, records, results = replayed
    assert [r["i"] for r in results] == list(range(len(records)))
    assert all(set(r) == {"i", "x", "y", "theta_deg", "confidence"} for r in results)
    assert all(0.0 <= r["confidence"] <= 1.0 for r in results)


def test_two_landmarks_in_view_after_ten_vision_frames_is_centimetre_exact(replayed):
    """After 10 vision frames with 2+ flags/posts in view: < 2 cm and < 0.3 deg, and vouched for.

    From then on, on every record of the pose, also when the panning head
    has turned the landmarks out of view for a while.
    """
    name, records, results = replayed
    checked = 0
    for block, rows in _blocks(records).items():
        seen = [i for i in rows if records[i]["has_see"] and _landmarks_in_view(records[i]) >= 2]
        if len(seen) < 10:
            continue
        tenth = seen[9]
        for i in rows[rows.index(tenth):]:
            position, heading = _errors(records[i], results[i])
            assert position < 0.02, f"{name} {block} record {i}: {position:.4f} m"
            assert heading < 0.3, f"{name} {block} record {i}: {heading:.3f} deg"
            assert results[i]["confidence"] >= 0.5, f"{name} {block} record {i}: confidence {results[i]['confidence']}"
            checked += 1
    assert checked > 0


def test_never_a_confident_wrong_pose(replayed):
    """On every record, teleports included: either within 0.05 m and 1 deg, or confidence < 0.5."""
    name, records, results = replayed
    for i, (record, result) in enumerate(zip(records, results)):
        position, heading = _errors(record, result)
        if result["confidence"] >= 0.5:
            assert position <= 0.05 and heading <= 1.0, (
                f"{name} record {i} ({record['block']}): {position:.3f} m, {heading:.2f} deg "
                f"at confidence {result['confidence']}"
            )


def test_poses_with_one_landmark_or_none_are_right_or_doubtful():
    """Facing a sideline (one flag, or lines only): right within 0.05 m, or confidence below 0.5."""
    records = _records("static_poses.jsonl")
    results = list(_replayed("static_poses.jsonl"))
    few = 0
    for block, rows in _blocks(records).items():
        seen = [i for i in rows if records[i]["has_see"]]
        if max(_landmarks_in_view(records[i]) for i in seen) >= 2:
            continue
        few += 1
        last = rows[-1]
        position, heading = _errors(records[last], results[last])
        assert (position <= 0.05 and heading <= 1.0) or results[last]["confidence"] < 0.5, block
    assert few == 3  # pose06 and pose07 (lines only), pose10 (one flag)


def test_lines_only_views_are_not_vouched_for():
    """pose06 sees a T of two lines (a mirror image and a penalty-box corner look the same): doubtful."""
    records = _records("static_poses.jsonl")
    results = list(_replayed("static_poses.jsonl"))
    for block in ("pose06", "pose07"):
        rows = _blocks(records)[block]
        assert all(results[i]["confidence"] < 0.5 for i in rows), block


def test_teleports_between_blocks_are_detected():
    """The first vision frames of each block (moved by the trainer, without notice) already fit the new pose."""
    records = _records("static_poses.jsonl")
    results = list(_replayed("static_poses.jsonl"))
    for block, rows in _blocks(records).items():
        seen = [i for i in rows if records[i]["has_see"]]
        if min(_landmarks_in_view(records[i]) for i in seen) < 2:
            continue
        # by the third vision frame of the block the estimate has left the previous pose
        position, _ = _errors(records[seen[2]], results[seen[2]])
        assert position < 0.05, f"{block}: {position:.3f} m two frames after the teleport"


def test_head_pan_body_heading_rmse():
    """While the neck sweeps +-90 deg: body (not head) position and heading RMSE once converged."""
    records = _records("head_pan.jsonl")
    results = list(_replayed("head_pan.jsonl"))
    sq_pos, sq_head = [], []
    for block, rows in _blocks(records).items():
        for i in rows[30:]:  # after 10 vision frames
            position, heading = _errors(records[i], results[i])
            sq_pos.append(position**2)
            sq_head.append(heading**2)
    assert math.sqrt(sum(sq_pos) / len(sq_pos)) <= 0.02
    assert math.sqrt(sum(sq_head) / len(sq_head)) <= 0.3
    # the head did turn: a head-heading estimate would be far off
    assert max(abs(r["truth"]["neck_yaw_deg"]) for r in records) > 60.0


def test_replay_reads_only_agent_raw_and_beam(tmp_path):
    """Changing every other field (the truth included) changes nothing."""
    records = _records("right_team.jsonl")[:12]
    tampered = []
    for r in records:
        t = dict(r)
        t["truth"] = {"self_xyz": [99.0, 99.0, 9.0], "self_yaw_deg": 123.0}
        t["setup"] = None
        t["has_see"] = not r["has_see"]
        t["extra"] = "ignored"
        tampered.append(t)
    original = tmp_path / "original.jsonl"
    changed = tmp_path / "changed.jsonl"
    original.write_text("".join(json.dumps(r) + "\n" for r in records))
    changed.write_text("".join(json.dumps(r) + "\n" for r in tampered))
    assert list(replay_localization(str(original))) == list(replay_localization(str(changed)))


def test_replay_beam_starts_at_the_beam_pose(tmp_path):
    """A ``beam`` record puts the agent there (team frame, degrees) before its perception."""
    record = _records("static_poses.jsonl")[1]  # pose01 without See: the beam is all the localizer knows
    assert not record["has_see"]
    path = tmp_path / "beam.jsonl"
    path.write_text(json.dumps({"agent": record["agent"], "raw": record["raw"], "beam": [-3.0, 2.0, 90.0]}) + "\n")
    (result,) = replay_localization(str(path))
    assert result["x"] == pytest.approx(-3.0, abs=1e-6)
    assert result["y"] == pytest.approx(2.0, abs=1e-6)
    assert result["theta_deg"] == pytest.approx(90.0, abs=1e-6)
    # the server's beam noise (+-0.05 m, +-10 deg) is too much to vouch for 0.05 m and 1 deg
    assert result["confidence"] < 0.5


def test_replay_agents_are_independent(tmp_path):
    """Records of two agents interleaved give each agent the result it gets alone."""
    left = _records("static_poses.jsonl")[:9]
    right = _records("right_team.jsonl")[:9]
    mixed = [r for pair in zip(left, right) for r in pair]
    for name, rows in (("left", left), ("right", right), ("mixed", mixed)):
        (tmp_path / f"{name}.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    alone_left = list(replay_localization(str(tmp_path / "left.jsonl")))
    alone_right = list(replay_localization(str(tmp_path / "right.jsonl")))
    together = list(replay_localization(str(tmp_path / "mixed.jsonl")))
    strip = lambda rs: [{k: v for k, v in r.items() if k != "i"} for r in rs]  # noqa: E731
    assert strip(together[0::2]) == strip(alone_left)
    assert strip(together[1::2]) == strip(alone_right)


def test_replay_errors_name_the_line(tmp_path):
    path = tmp_path / "bad.jsonl"
    good = _records("right_team.jsonl")[0]
    path.write_text(json.dumps(good) + "\n" + "{not json\n")
    with pytest.raises(ReplayError, match=r"bad.jsonl:2: not JSON"):
        list(replay_localization(str(path)))
    path.write_text(json.dumps({"agent": good["agent"]}) + "\n")
    with pytest.raises(ReplayError, match=r":1: a record needs 'agent' and 'raw'"):
        list(replay_localization(str(path)))
    path.write_text(json.dumps({"agent": good["agent"], "raw": "(time (now 1"}) + "\n")
    with pytest.raises(ReplayError, match=r":1: bad perception"):
        list(replay_localization(str(path)))
    path.write_text(json.dumps({**good, "beam": "here"}) + "\n")
    with pytest.raises(ReplayError, match=r"'beam' must be"):
        list(replay_localization(str(path)))
    path.write_text(json.dumps(good) + "\n")
    with pytest.raises(ReplayError, match="bad perception"):  # a SimSpark recording is no rcssservermj one
        list(replay_localization(str(path), server="mujoco"))


def test_main_prints_json_lines(tmp_path, capsys):
    path = tmp_path / "few.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in _records("right_team.jsonl")[:4]))
    assert main([str(path), "--json"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [json.loads(line)["i"] for line in lines] == [0, 1, 2, 3]
    assert main([str(path)]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0].split() == ["i", "x", "y", "theta_deg", "confidence"] and len(table) == 5
    assert main([str(tmp_path / "missing.jsonl"), "--json"]) == 2
    assert "error" in capsys.readouterr().err
