"""The team channel end to end, without Zenoh: codec speed, and turn-taking against everyone talking.

    apollo3d bench channel --json [--seed S] [--seconds 60] [--players 11]
    python -m bench.channel --json

Prints one JSON object:

- ``codec``: ``encode_us`` / ``decode_us``, the median over repeats of the
  mean time per message of a batch of varied valid messages (the functions of
  ``bench/channel_codec.py``), and the codec's quantization error.
- ``turn_taking`` and ``every_cycle``: ``--seconds`` of ``--players``
  agents of one team (seeded random walks over the SimSpark field, all
  within hearing range) talking through
  :class:`~services.channel_emulator.rules.ChannelRules` with the real
  server's capacity rule. ``turn_taking``: each agent composes its message
  (:class:`~services.coordinator.team_channel.TeamChannelAgent`) in its own
  slot only. ``every_cycle`` (the baseline): every agent speaks every cycle.
  Listeners decode what they hear. Figures (definitions in
  :mod:`services.channel_emulator.metrics`): ``offered``, ``carried``,
  ``delivered``, ``lost_to_capacity``, ``utilization``,
  ``age_of_information_s`` {median, p95}, ``every_message_delivered``
  (nothing lost and every carried message heard by every teammate),
  ``decoded`` / ``decode_rejections`` on the listeners' side, and
  ``rules_step_us`` (mean time of one server cycle of the rules).
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Sequence

import numpy as np

from shared.field import SIMSPARK_FIELD
from shared.schemas import AgentId, Hear
from shared.team_message import Role, TeamCodec
from shared.turn_taking import TurnSchedule

from bench.channel_codec import _median_us, _messages
from services.channel_emulator.metrics import ChannelMetrics
from services.channel_emulator.rules import CYCLE_S, ChannelRules, Listener, Utterance
from services.coordinator.team_channel import TeamChannelAgent

TEAM = "Apollo3D"
POLICIES = ("turn_taking", "every_cycle")
_FORMATION = (Role.GOALIE, Role.DEFENDER, Role.DEFENDER, Role.DEFENDER, Role.MIDFIELDER, Role.MIDFIELDER,
              Role.SUPPORTER, Role.HERO, Role.FORWARD, Role.FORWARD, Role.SUPPORTER)  # fmt: skip
#: Walking speed of the simulated agents and the ball (m/s): only the message contents depend on it.
_SPEED_MPS = 0.5


def _walks(rng: np.random.Generator, cycles: int, n: int) -> np.ndarray:
    """Seeded random walks (cycles, n, 2), metres, global frame, kept on the field."""
    f = SIMSPARK_FIELD
    start = rng.uniform((-f.half_length, -f.half_width), (f.half_length, f.half_width), size=(n, 2))
    heading = rng.uniform(-np.pi, np.pi, size=n) + rng.normal(0.0, 0.1, size=(cycles, n)).cumsum(axis=0)
    step = _SPEED_MPS * CYCLE_S * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    path = start + step.cumsum(axis=0)
    return np.clip(path, (-f.half_length, -f.half_width), (f.half_length, f.half_width))


def simulate(policy: str, seconds: float, players: int, seed: int) -> dict:
    """One policy's run (module docstring); same seed, same walks for both policies."""
    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {POLICIES}, got {policy!r}")
    cycles = round(seconds / CYCLE_S)
    rng = np.random.default_rng(seed)
    agents_xy = _walks(rng, cycles, players)
    ball_xy = _walks(rng, cycles, 1)[:, 0, :]
    schedule = TurnSchedule(players)
    roles = _FORMATION[:players]
    agents = [TeamChannelAgent(SIMSPARK_FIELD, AgentId(TEAM, u, "left"), schedule) for u in range(1, players + 1)]
    rules = ChannelRules()
    metrics = ChannelMetrics(TEAM, schedule)
    members = range(1, players + 1)
    hero = min(8, players)
    step_s = 0.0
    for c in range(cycles):
        utterances = []
        for agent in agents:
            x, y = agents_xy[c, agent.agent.unum - 1]
            args = (c, (x, y, 0.0, 0.9), tuple(ball_xy[c]), True, False, roles, hero, 0.7)
            text = agent.compose(*args) if policy == "turn_taking" else agent.encode(*args)
            if text is not None:
                utterances.append(Utterance(TEAM, agent.agent.unum, text, (float(x), float(y))))
        listeners = [Listener(TEAM, u, "left", tuple(map(float, agents_xy[c, u - 1]))) for u in members]
        t0 = time.perf_counter()
        outcome = rules.step(c, utterances, listeners)
        step_s += time.perf_counter() - t0
        metrics.offered(len(utterances))
        metrics.record(outcome)
        metrics.close_slots(c)
        metrics.sample_ages(outcome.delivery_cycle, members)
        for d in outcome.deliveries:
            agent = agents[d.listener[1] - 1]
            agent.on_hear(
                Hear(agent.agent, d.cycle, d.team, d.cycle * CYCLE_S, d.is_self, d.direction_deg, d.message, d.speaker)
            )
    n = metrics.counters
    rejections: dict[str, int] = {}
    for agent in agents:
        for reason, count in agent.rejections.items():
            if reason != "self":
                rejections[reason] = rejections.get(reason, 0) + count
    return {
        "offered": n["offered"],
        "carried": n["carried"],
        "delivered": n["delivered"],
        "lost_to_capacity": n["lost_to_capacity"],
        "utilization": round(metrics.utilization, 4),
        "age_of_information_s": {
            "median": metrics.age_quantile_s(0.5),
            "p95": metrics.age_quantile_s(0.95),
        },
        "every_message_delivered": n["lost_to_capacity"] == 0 and n["delivered"] == n["carried"] * (players - 1),
        "decoded": sum(a.decoded for a in agents),
        "decode_rejections": rejections,
        "rules_step_us": round(step_s / max(cycles, 1) * 1e6, 2),
    }


def run(argv: Sequence[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="apollo3d bench channel", description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object (the default)")
    parser.add_argument("--seed", type=int, default=2013)
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per policy")
    parser.add_argument("--players", type=int, default=11)
    parser.add_argument("--batch", type=int, default=1000, help="messages per codec timing batch")
    parser.add_argument("--repeats", type=int, default=15, help="codec timing batches (median taken)")
    args = parser.parse_args(argv)
    if args.seconds <= 0 or args.batch < 1 or args.repeats < 1:
        parser.error("--seconds must be > 0, --batch and --repeats >= 1")
    if not 2 <= args.players <= len(_FORMATION):
        parser.error(f"--players must be 2..{len(_FORMATION)}")

    codec = TeamCodec(SIMSPARK_FIELD)
    msgs = _messages(codec, np.random.default_rng(args.seed), args.batch)
    encoded = [codec.encode(m) for m in msgs]
    result: dict = {
        "seed": args.seed,
        "seconds": args.seconds,
        "players": args.players,
        "codec": {
            "field": codec.field.name,
            "encode_us": round(_median_us(codec.encode, msgs, args.repeats), 3),
            "decode_us": round(_median_us(codec.decode, encoded, args.repeats), 3),
            "quantization_error_m": list(codec.quantization_error_m),
        },
    }
    for policy in POLICIES:
        result[policy] = simulate(policy, args.seconds, args.players, args.seed)
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    run()
