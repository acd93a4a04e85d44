"""The channel emulator service over a real Zenoh router, in-process, driven by the test's clock.

One emulator ("emulate") and one shadow of the same team run side by side:
the shadow predicts what the emulator delivers (it plays the real server),
so it must find every delivery and report the one the test forges. Agents
1-3 are known from the truth (positions), agent 4 only from its agent_io
liveliness token (no position: no range check, no direction).
"""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from services.channel_emulator.service import ChannelEmulatorService, ChannelEmulatorSettings
from shared import keys
from shared.config import ZenohSettings
from shared.schemas import AgentId, AgentTruth, GameClock, GroundTruth, Hear, Say, SayRejected, decode
from shared.service import run_services

pytestmark = pytest.mark.integration

A, B = "Apollo3D", "Opp"
# Global positions (the left team's frame), as in the real-server hear set plus a third teammate.
WHERE = {(A, 1): (-3.0, 0.0), (A, 2): (-3.0, 4.0), (A, 3): (0.0, 0.0), (B, 1): (1.0, -2.0)}


class Collector:
    """Decoded messages of one key expression (appended from Zenoh's threads)."""

    def __init__(self, session, key: str, schema):
        self.items: list = []
        self.sub = session.declare_subscriber(key, lambda s: self.items.append(decode(s.payload.to_bytes(), schema)))


async def wait_until(predicate, what: str, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.02)


def bearing(listener, speaker) -> float:
    (lx, ly), (sx, sy) = WHERE[listener], WHERE[speaker]
    return math.degrees(math.atan2(sy - ly, sx - lx))


def clock(cycle: int) -> GameClock:
    return GameClock(cycle=cycle, sim_time_s=cycle * 0.02, game_time_s=cycle * 0.02 - 1.0, play_mode="PlayOn",
                     team_left=A, team_right=B)


async def test_emulator_and_shadow_over_a_real_router(router, zenoh_session):
    emulator = ChannelEmulatorService(ChannelEmulatorSettings(team=A, opponent=B))
    shadow = ChannelEmulatorService(ChannelEmulatorSettings(team=A, opponent=B, mode="shadow", shadow_lag_cycles=3))
    hears = Collector(zenoh_session, keys.hear_all(A), Hear)
    rejections = Collector(zenoh_session, f"{keys.channel_root(A)}/rejected/*", SayRejected)
    said = Collector(zenoh_session, keys.channel_said(A), Say)

    def put(key: str, message) -> None:
        zenoh_session.put(key, message.encode())

    def say(unum: int, cycle: int, text: str, team: str = A) -> Say:
        return Say(AgentId(team, unum, "left" if team == A else "right"), cycle, text)

    truth = GroundTruth(
        cycle=100, sim_time_s=2.0, game_time_s=1.0, play_mode="PlayOn", ball=(0.0, 0.0, 0.04),
        ball_velocity=(0.0, 0.0, 0.0),
        agents=[AgentTruth(t, "left" if t == A else "right", u, x, y, 0.0) for (t, u), (x, y) in WHERE.items()],
    )
    token = zenoh_session.liveliness().declare_token(keys.agent_alive(A, 4, "agent_io"))
    stop = asyncio.Event()
    task = asyncio.create_task(
        run_services([emulator, shadow], ZenohSettings(connect=[router]), stop=stop, install_signal_handlers=False)
    )
    try:
        # Ready when an empty say comes back refused (both services subscribe in one go).
        async def probe(cycle: int) -> None:
            seen = (emulator.counters["rejected_empty"], shadow.counters["rejected_empty"])
            while (emulator.counters["rejected_empty"], shadow.counters["rejected_empty"]) == seen:
                put(keys.TRUTH, truth)
                put(keys.say(A, 1), say(1, cycle, ""))
                await asyncio.sleep(0.05)
            await wait_until(
                lambda: emulator.counters["rejected_empty"] > seen[0] and shadow.counters["rejected_empty"] > seen[1],
                "both services to see the probe",
            )

        await probe(0)
        both = (emulator, shadow)
        await wait_until(lambda: all(svc.gauges.get("truth_cycle") == 100 for svc in both), "the truth")
        await wait_until(lambda: all(svc.gauges.get("agents_alive") == 1 for svc in both), "agent 4's token")
        base = dict(emulator.counters)

        put(keys.CLOCK, clock(100))
        put(keys.channel_said(B), say(1, 100, "O1hi", team=B))  # what the opponents' emulator republishes
        put(keys.say(A, 1), say(1, 100, "A1hello"))
        put(keys.say(A, 2), say(2, 100, "A2hello"))
        put(keys.say(A, 3), say(3, 100, "x" * 21))
        await wait_until(lambda: len(said.items) >= 4, "the accepted says republished (by both services)")
        await wait_until(lambda: any(r.reason == "too_long" for r in rejections.items), "the too-long refusal")
        # Zenoh orders the samples of one key, not across keys: wait for the opponents' say too.
        await wait_until(lambda: all(svc.counters["opponent_says"] == 1 for svc in both), "the opponents' say")
        assert {(s.agent.unum, s.message) for s in said.items} == {(1, "A1hello"), (2, "A2hello")}

        put(keys.CLOCK, clock(101))
        put(keys.CLOCK, clock(102))  # processes the says of cycle 100
        await wait_until(lambda: len(hears.items) >= 10, "10 hears")

        got = {(h.listener.unum, h.team, h.is_self, h.message): h for h in hears.items}
        expected = {
            (1, A, True, "A1hello"): None, (1, A, False, "A2hello"): bearing((A, 1), (A, 2)),
            (1, B, False, "O1hi"): bearing((A, 1), (B, 1)),
            (2, A, True, "A2hello"): None, (2, A, False, "A1hello"): bearing((A, 2), (A, 1)),
            (2, B, False, "O1hi"): bearing((A, 2), (B, 1)),
            # A3 hears the first teammate processed (unum 1); A2's message is lost for it.
            (3, A, False, "A1hello"): bearing((A, 3), (A, 1)), (3, B, False, "O1hi"): bearing((A, 3), (B, 1)),
            (4, A, False, "A1hello"): None, (4, B, False, "O1hi"): None,
        }  # fmt: skip
        assert set(got) == set(expected)
        for k, direction in expected.items():
            h = got[k]
            assert h.cycle == 102 and h.game_time_s == pytest.approx(clock(102).game_time_s)
            assert h.listener == AgentId(A, k[0], "left")
            assert (h.direction_deg is None) if direction is None else h.direction_deg == pytest.approx(direction)
        assert got[(3, B, False, "O1hi")].speaker_unum == 1 and got[(2, A, False, "A1hello")].speaker_unum == 1

        # A say for a cycle already processed is refused as late; the shadow is told of a forged delivery.
        put(keys.say(A, 2), say(2, 100, "too_late"))
        put(keys.hear(A, 3), Hear(AgentId(A, 3, "left"), 102, A, 1.04, False, 0.0, "forged"))
        await wait_until(lambda: shadow.counters["shadow_heard"] == 11, "the shadow to hear all 11")
        for c in range(103, 107):
            put(keys.CLOCK, clock(c))
        await wait_until(lambda: all(svc.gauges.get("cycle") == 106 for svc in both), "tick 106")
        await wait_until(lambda: all(svc.counters["late_says"] == 1 for svc in both), "the late say")
        await wait_until(lambda: any(r.reason == "late" for r in rejections.items), "the late refusal")
        await probe(200)  # every say before it has been handled
        assert len(hears.items) == 11  # the 10 deliveries and the forged one, nothing else

        refused = {(r.agent.unum, r.cycle, r.reason) for r in rejections.items}
        assert {(3, 100, "too_long"), (2, 100, "late")} <= refused

        n = emulator.counters
        delta = {k: n[k] - base.get(k, 0) for k in n}
        assert delta["offered"] == 3 + 1 + delta["rejected_empty"]  # three says, the late one, the probes
        assert delta["carried"] == 2 and delta["delivered"] == 4 and delta["delivered_self"] == 2
        assert delta["delivered_opponents"] == 4 and delta["lost_to_capacity"] == 2
        assert delta["rejected_too_long"] == 1 and delta["late_says"] == 1
        assert (n["slots"], n["slots_used"]) == (3, 1)  # slots 49, 50 (cycles 100-101) and 51
        assert emulator.gauges["utilization"] == pytest.approx(1 / 3)
        assert emulator.gauges["aoi_median_s"] > 0 and emulator.gauges["aoi_p95_s"] >= emulator.gauges["aoi_median_s"]

        s = shadow.counters
        assert s["shadow_matches"] == 10
        assert (s["shadow_mismatches"], s["shadow_unexpected"], s["shadow_missing"]) == (1, 1, 0)
        assert s["delivered"] == 4  # it predicted the same, and published none of it (11 hears in all)
    finally:
        stop.set()
        await asyncio.wait_for(task, 10)
        token.undeclare()
        for c in (hears, rejections, said):
            c.sub.undeclare()


def test_the_channel_keys():
    assert keys.channel_said(B) == "apollo3d/game/channel/Opp/said"
    assert keys.agent_alive_all(A, "agent_io") == "apollo3d/Apollo3D/agent/*/alive/agent_io"
    assert keys.agent_unum(keys.agent_alive(A, 7, "agent_io")) == 7
    assert keys.agent_unum(keys.CLOCK) is None and keys.agent_unum("apollo3d/Apollo3D/agent/x/pose") is None


def test_settings_refuse_bad_values():
    with pytest.raises(ValueError, match="mode"):
        ChannelEmulatorSettings(mode="server")
    with pytest.raises(ValueError, match="opponent"):
        ChannelEmulatorSettings(team=A, opponent=A)
    with pytest.raises(ValueError):
        ChannelEmulatorSettings(cycles_per_slot=0)
    with pytest.raises(ValueError):
        ChannelEmulatorSettings(team="bad/name")
