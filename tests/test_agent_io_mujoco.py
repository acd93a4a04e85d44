"""agent_io's ``mujoco://`` backend against a TCP server that replays real rcssservermj perceptions.

The server side plays back recorded perceptions (tests/fixtures/mujoco/,
with the ground truth ``pos``/``quat`` put back in, as the real server sends
them) one per reply, as rcssservermj's sync mode does. Checked:

* the ``init`` is the T1's; every reply is one message the server accepts
  (:func:`~services.agent_io.mujoco_effectors.check_message`): the whole
  standing posture with the head at the commanded angles, the beam only in
  BeforeKickOff, the say as ``(SPK say ...)`` of the base64 bytes;
* the ground truth never reaches the percept (what the localizer reads):
  it arrives on the agent's game-level truth key, in the team-neutral
  global frame, and the percept bytes do not carry it;
* a say of 11 bytes or not base64 is refused with its reason; a walk is
  counted as unavailable instead of being dropped.
"""

from __future__ import annotations

import asyncio
import base64
import json
import math
import re

import pytest

from shared import keys
from shared.framing import frame, read_frame
from shared.schemas import Action, AgentId, AgentTruthReport, Percept, Say, SayRejected, ServiceStatus, decode

from services.agent_io.mujoco_effectors import check_message
from conftest import FIXTURES, Collector, cli, spawn, stop, wait_until

pytestmark = pytest.mark.integration

TEAM, UNUM = "Apollo3D", 1


def recorded_perceptions() -> list[tuple[str, dict]]:
    """Apollo3D #1's static block: (perception with its truth put back, truth)."""
    out = []
    for line in (FIXTURES / "mujoco" / "static.jsonl").read_text().splitlines():
        record = json.loads(line)
        if record["block"] != f"{TEAM}_{UNUM}":
            continue
        t = record["truth"]
        raw = record["raw"]
        cut = raw.index("(GYR ")
        q = " ".join(repr(v) for v in t["torso_quat"])
        p = " ".join(repr(v) for v in t["torso_xyz"])
        out.append((f"{raw[:cut]}(quat (n torso_quat) (q {q}))(pos (n torso_pos) (p {p})){raw[cut:]}", t))
    return out


async def test_mujoco_backend_strips_truth_and_sends_what_the_server_accepts(tmp_path, router, zenoh_session):
    perceptions = recorded_perceptions()
    replies: list[bytes] = []
    init: list[bytes] = []
    release = asyncio.Event()

    async def handle(reader, writer):
        try:
            init.append(await read_frame(reader))
            await release.wait()
            for raw, _truth in perceptions:
                writer.write(frame(raw.encode("ascii")))
                await writer.drain()
                reply = await read_frame(reader)  # sync mode: one reply per perception
                if reply is None:
                    return
                replies.append(reply)
        except (ConnectionError, asyncio.IncompleteReadError):
            pass

    server = await asyncio.start_server(handle, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    percepts = Collector(zenoh_session, keys.percept(TEAM, UNUM))  # raw bytes: what the localizer gets
    truths = Collector(zenoh_session, keys.agent_truth(TEAM, UNUM), AgentTruthReport)
    rejected = Collector(zenoh_session, keys.rejected(TEAM, UNUM), SayRejected)
    status = Collector(zenoh_session, keys.agent_status(TEAM, UNUM, "agent_io"), ServiceStatus)
    alive = Collector(zenoh_session, keys.agent_alive(TEAM, UNUM, "agent_io"), liveliness=True)
    proc = spawn(
        cli("service", "agent_io", "--router", router, "--team", TEAM, "--unum", str(UNUM),
            "--set", f'server="mujoco://127.0.0.1:{port}"', "--set", "server_channel=true",
            "--set", "decision_timeout_s=3.0"),
        tmp_path / "agent_io.log",
    )
    try:
        await wait_until(lambda: alive.items, 30, "agent_io up")
        await asyncio.sleep(0.3)  # its subscriptions reach the router
        me = AgentId(TEAM, UNUM, "left")
        say_pub = zenoh_session.declare_publisher(keys.say(TEAM, UNUM))
        act_pub = zenoh_session.declare_publisher(keys.action(TEAM, UNUM))
        first_cycle = math.ceil(float(re.search(r"\(now ([0-9.]+)\)", perceptions[0][0]).group(1)) / 0.02 - 1e-6)
        payload = bytes(range(10))
        say_pub.put(Say(me, first_cycle, base64.b64encode(payload).decode()).encode())
        say_pub.put(Say(me, first_cycle + 1, base64.b64encode(bytes(11)).decode()).encode())
        say_pub.put(Say(me, first_cycle + 2, "not base64!").encode())
        # one action per recorded cycle: a beam, a head turn and a walk
        for k in range(len(perceptions)):
            act_pub.put(Action(me, first_cycle + k, head=(0.5, -0.2), walk=(0.2, 0.0, 0.0),
                               beam=(-3.0, 1.0, 0.0) if k == 0 else None).encode())
        await asyncio.sleep(0.3)
        release.set()
        await wait_until(lambda: len(replies) == len(perceptions), 30, "a reply per perception")
        await wait_until(lambda: len(truths.items) == len(perceptions), 10, "a truth report per perception")

        assert init == [b"(init T1 Apollo3D 1)"]
        for reply in replies:
            check_message(reply)  # raises for anything rcssservermj would choke on
            assert reply.count(b"(he1 ") == 1 and reply.count(b"(rle6 ") == 1  # the full posture
        assert b"(he1 28.6479 " in replies[-1] and b"(he2 11.4592 " in replies[-1]  # pan 0.5, tilt -0.2 (joint: +down)
        beams = [r for r in replies if b"(beam " in r]
        assert len(beams) == 1 and b"(beam -3 1 0)" in beams[0]  # BeforeKickOff in the recording
        said = [r for r in replies if b"(SPK " in r]
        assert len(said) == 1 and f"(SPK say 100 {base64.b64encode(payload).decode()})".encode() in said[0]
        assert sorted(r.reason for _, r in rejected.items) == ["not_base64", "too_long"]

        # The truth: on the truth key, global frame; never in the percept.
        for (_, report), (_raw, t) in zip(truths.items, perceptions):
            assert (report.truth.x, report.truth.y) == pytest.approx(t["torso_xyz"][:2])
        for _, data in percepts.items:
            assert b"torso_quat" not in data and b"torso_pos" not in data
        decoded = [decode(data, Percept) for _, data in percepts.items]
        assert len(decoded) == len(perceptions)
        assert not any(hasattr(p, "truth") for p in decoded)

        await wait_until(lambda: any(s.counters.get("walks") for _, s in status.items), 5, "status")
        counters = status.items[-1][1].counters
        assert counters["truth_stripped"] == len(perceptions)
        # the motion core walks: every walk command became joint targets, none was refused
        assert counters["walks"] == len(perceptions) and "unavailable_walk" not in counters
        assert 0.0 < status.items[-1][1].gauges["motion_ms"] < 20.0
        say_pub.undeclare()
        act_pub.undeclare()
    finally:
        stop(proc)
        server.close()
        for c in (percepts, truths, rejected, status, alive):
            c.close()


@pytest.mark.parametrize("side", ["left", "right"])
def test_the_recorder_writes_what_the_replays_read_with_the_truth_in_the_team_frame(tmp_path, side):
    from services.agent_io.mujoco_percept import parse_mujoco_perception
    from services.agent_io.service import PerceptionRecorder
    from services.localizer.replay import _truth_pose, read_records

    raw, truth = recorded_perceptions()[0]
    agent = AgentId(TEAM, UNUM, side)
    parsed = parse_mujoco_perception(raw.encode(), agent)
    path = tmp_path / "rec.jsonl"
    rec = PerceptionRecorder(str(path))
    rec.write(parsed.percept, raw.encode(), parsed.truth, (-3.0, 1.0, math.pi / 2))
    rec.write(parsed.percept, raw.encode(), parsed.truth, None)
    rec.close()
    records = list(read_records(str(path)))
    assert len(records) == 2 and records[0].raw == raw and records[0].agent == agent
    assert records[0].beam == pytest.approx((-3.0, 1.0, math.pi / 2)) and records[1].beam is None
    x, y, yaw_deg, tilt_deg = _truth_pose(json.loads(path.read_text().splitlines()[0])["truth"])
    gx, gy = truth["torso_xyz"][:2]
    assert (x, y) == pytest.approx((gx, gy) if side == "left" else (-gx, -gy))
    assert 0.0 <= tilt_deg < 20.0


def test_a_recording_path_that_cannot_be_opened_is_a_clear_error(tmp_path):
    from services.agent_io.service import AgentIOService, AgentIOSettings

    with pytest.raises(ValueError, match="record_path .* cannot be opened"):
        AgentIOService(AgentIOSettings(server="mujoco://127.0.0.1:60000", record_path=str(tmp_path / "no" / "{team}-{unum}.jsonl")))
