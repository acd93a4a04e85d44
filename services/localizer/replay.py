"""Offline replay: run the localizer over recorded perceptions (``apollo3d replay localization``).

Input: JSON Lines in the format of ``tests/fixtures/simspark/`` (one object
per perception of one agent). Only three keys are read:

* ``agent``: ``{"team": str, "unum": int, "side": "left"|"right"}``,
* ``raw``: the perception as the server sent it (S-expressions, text),
* ``beam`` (optional): the agent was beamed before this perception, to
  ``[x, y, rot_deg]`` of its team frame (the arguments of SimSpark's
  ``(beam x y rot)``), or ``{"x": m, "y": m, "theta_deg": deg}``.

Every other key (``truth``, ``setup``, ...) is ignored, so the evaluation
cannot leak into the estimate. Each agent ``(team, unum)`` gets its own
:class:`~services.localizer.particle_filter.Localizer`, seeded from its
identity so that a replay is reproducible. Output, one object per input
record, in order::

    {"i": line index (0-based), "x": m, "y": m, "theta_deg": deg, "confidence": 0..1}

in the agent's own team frame: the body's position on the ground and the
torso's heading (counter-clockwise from +x, in (-180, 180]).
"""

from __future__ import annotations

import argparse
import gzip
import json
import math
import os
import sys
import zlib
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator, Optional, Sequence

from shared.attitude import LYING_TILT_RAD
from shared.field import FieldModel
from shared.platform import platform_of_server
from shared.schemas import AgentId, Percept, SchemaError
from services.localizer.particle_filter import Localizer, LocalizerParams

__all__ = [
    "ReplayError",
    "ReplayRecord",
    "open_recording",
    "read_records",
    "agent_seed",
    "server_setup",
    "replay_localization",
    "score_localization",
    "main",
]

SERVERS = ("simspark", "mujoco")


class ReplayError(ValueError):
    """A record that cannot be replayed; the message names its line (1-based)."""


def _parser(server: str) -> Callable[[bytes, AgentId], Percept]:
    """The perception parser (raw bytes, agent -> Percept) of ``server``'s recordings; truth is stripped."""
    from services.agent_io.mujoco_percept import parse_mujoco_perception
    from services.agent_io.simspark_percept import PerceptionError, parse_perception

    parser = parse_mujoco_perception if server == "mujoco" else parse_perception

    def parse(raw: bytes, agent: AgentId) -> Percept:
        try:
            return parser(raw, agent).percept
        except PerceptionError as exc:
            raise ReplayError(f"bad perception: {exc}") from None

    return parse


def server_setup(server: str, field: str = "") -> tuple[FieldModel, Callable[[bytes, AgentId], Percept]]:
    """The field and the perception parser (raw bytes, agent -> Percept) of recordings from ``server``.

    ``field``: the field model's name (:func:`shared.field.field_by_name`);
    empty: the server's default (rcssservermj: the 7 v 7 field).
    """
    if server not in SERVERS:
        raise ReplayError(f"unknown server {server!r}; known: {', '.join(SERVERS)}")
    model = platform_of_server(server).field_model(field)
    return model, _parser(server)


def default_params(server: str, n_particles: int | None = None) -> LocalizerParams:
    """The localizer's parameters for recordings of ``server`` (its vision noise, whether it reports lines)."""
    extra = {} if n_particles is None else {"n_particles": n_particles}
    return LocalizerParams.for_platform(platform_of_server(server), **extra)


def _agent(value: object) -> AgentId:
    if not isinstance(value, dict):
        raise ReplayError(f"'agent' must be an object, got {type(value).__name__}")
    try:
        return AgentId(team=str(value["team"]), unum=int(value["unum"]), side=str(value.get("side", "left")))
    except KeyError as exc:
        raise ReplayError(f"'agent' lacks {exc.args[0]!r}") from None
    except (SchemaError, TypeError, ValueError) as exc:
        raise ReplayError(f"bad 'agent': {exc}") from None


def _beam(value: object) -> tuple[float, float, float]:
    """``beam`` -> (x m, y m, theta rad)."""
    try:
        if isinstance(value, dict):
            deg = value["theta_deg"] if "theta_deg" in value else value["rot_deg"]
            x, y, deg = float(value["x"]), float(value["y"]), float(deg)
        else:
            x, y, deg = (float(v) for v in value)  # type: ignore[union-attr]
    except (KeyError, TypeError, ValueError):
        raise ReplayError(f"'beam' must be [x, y, rot_deg] or {{x, y, theta_deg}}, got {value!r}") from None
    if not all(math.isfinite(v) for v in (x, y, deg)):
        raise ReplayError(f"'beam' must be finite, got {value!r}")
    return x, y, math.radians(deg)


@dataclass(frozen=True)
class ReplayRecord:
    """What a replay may read of one record: its line index (0-based), the agent, the raw perception,
    and the beam before it (x m, y m, theta rad of the team frame), if any."""

    i: int
    agent: AgentId
    raw: str
    beam: Optional[tuple[float, float, float]] = None


def open_recording(path: str):
    """A recording's lines as text, through gzip when the path ends in ``.gz``."""
    if str(path).endswith(".gz"):
        return gzip.open(path, "rt", encoding="utf-8")
    return open(path, encoding="utf-8")


def read_records(path: str) -> Iterator[ReplayRecord]:
    """The records of the JSONL file ``path``, in order, reading only ``agent``, ``raw`` and ``beam``.

    Blank lines are skipped (they are not records; ``i`` still counts file
    lines). Raises :class:`ReplayError` naming the line for a record that is
    not JSON or lacks ``agent`` or ``raw``, or whose ``agent`` or ``beam`` is
    malformed. Every replay (localization, tracking) reads its input here;
    a path ending in ``.gz`` is read through gzip.
    """
    with open_recording(path) as lines:
        for i, line in enumerate(lines):
            if not line.strip():
                continue
            try:
                record = json.loads(line)
                if not isinstance(record, dict):
                    raise ReplayError(f"a record must be a JSON object, got {type(record).__name__}")
                if "agent" not in record or "raw" not in record:
                    raise ReplayError("a record needs 'agent' and 'raw'")
                agent = _agent(record["agent"])
                raw = record["raw"]
                if not isinstance(raw, str):
                    raise ReplayError(f"'raw' must be a string, got {type(raw).__name__}")
                beam = None if record.get("beam") is None else _beam(record["beam"])
            except json.JSONDecodeError as exc:
                raise ReplayError(f"{path}:{i + 1}: not JSON ({exc.msg})") from None
            except ReplayError as exc:
                raise ReplayError(f"{path}:{i + 1}: {exc}") from None
            yield ReplayRecord(i, agent, raw, beam)


def agent_seed(agent: AgentId) -> int:
    """The seed of an agent's localizer in a replay: from its identity, so that a replay is reproducible."""
    return zlib.crc32(f"{agent.team}/{agent.unum}".encode())


def replay_localization(
    path: str, server: str = "simspark", params: Optional[LocalizerParams] = None
) -> Iterator[dict]:
    """Localize every record of the JSONL file ``path``; yields one result per record, in order.

    Records are read by :func:`read_records`. Raises :class:`ReplayError`
    naming the line for a record it refuses or whose perception does not
    parse.
    """
    field, parse = server_setup(server)
    robot = platform_of_server(server).robot
    params = params or default_params(server)
    localizers: dict[tuple[str, int], Localizer] = {}
    for record in read_records(path):
        agent = record.agent
        try:
            key = (agent.team, agent.unum)
            localizer = localizers.get(key)
            if localizer is None:
                localizer = localizers[key] = Localizer(
                    field, agent.side, robot=robot, params=params, seed=agent_seed(agent)
                )
            if record.beam is not None:
                localizer.beam(*record.beam)
            estimate = localizer.update(parse(record.raw.encode(), agent))
        except ReplayError as exc:
            raise ReplayError(f"{path}:{record.i + 1}: {exc}") from None
        yield {
            "i": record.i,
            "x": round(estimate.x, 4),
            "y": round(estimate.y, 4),
            "theta_deg": round(math.degrees(estimate.theta), 3),
            "confidence": round(estimate.confidence, 3),
        }


#: a torso tilted more than this (deg) is not upright: its frames are not scored
UPRIGHT_TILT_DEG = 20.0
_LYING_TILT_DEG = math.degrees(LYING_TILT_RAD)
#: what is scored starts at this vision frame (the filter's start-up is not)
SCORE_FROM_FRAME = 10
#: an estimate this far off (m) with a confidence of at least 0.5 vouches for a wrong pose
CONFIDENT_OFF_M = 0.10


def _truth_pose(truth: dict) -> Optional[tuple[float, float, float, float]]:
    """(x m, y m, heading deg, tilt deg) of the torso from a record's truth, or None without one.

    The torso's own truth (``torso_xyz``, ``torso_yaw_deg``, ``torso_tilt_deg``)
    where the recording has it; else the head's (``self_xyz``) with the body's
    heading (``body_yaw_deg``, or ``self_yaw_deg`` with the neck at 0), upright.
    """
    if "torso_xyz" in truth and "torso_yaw_deg" in truth:
        x, y = truth["torso_xyz"][:2]
        return float(x), float(y), float(truth["torso_yaw_deg"]), float(truth.get("torso_tilt_deg", 0.0))
    if "self_xyz" in truth and ("body_yaw_deg" in truth or "self_yaw_deg" in truth):
        x, y = truth["self_xyz"][:2]
        return float(x), float(y), float(truth.get("body_yaw_deg", truth.get("self_yaw_deg"))), 0.0
    return None


def score_localization(path: str, results: Iterable[dict]) -> dict:
    """The replay's ``results`` scored against the truth of the records of ``path`` (evaluation only).

    Scored: the vision frames of each agent from its ``SCORE_FROM_FRAME``-th,
    where the torso is within ``UPRIGHT_TILT_DEG`` of upright. Returns::

        {"frames", "xy_rmse_m", "xy_median_m", "xy_p95_m", "xy_max_m", "heading_rmse_deg",
         "confident_off_fraction": share of scored frames with confidence >= 0.5 and more than
                                   CONFIDENT_OFF_M off,
         "getups": [{"agent", "upright_at_s", "back_after_s"}]: after each fall, from the first
                   upright frame to the first confident estimate within CONFIDENT_OFF_M (null: never),
         "getup_back_max_s"}
    """
    by_index = {r["i"]: r for r in results}
    frames: dict[tuple[str, int], int] = {}
    down: dict[tuple[str, int], bool] = {}
    pending: dict[tuple[str, int], dict] = {}
    xy: list[float] = []
    heading: list[float] = []
    confident_off = 0
    getups: list[dict] = []
    with open_recording(path) as lines:
        for i, line in enumerate(lines):
            if not line.strip() or i not in by_index:
                continue
            record = json.loads(line)
            truth = _truth_pose(record.get("truth") or {})
            if truth is None or "(See" not in record["raw"]:
                continue
            agent = record["agent"]
            key = (str(agent["team"]), int(agent["unum"]))
            frames[key] = frames.get(key, 0) + 1
            x, y, yaw_deg, tilt_deg = truth
            est = by_index[i]
            err = math.hypot(est["x"] - x, est["y"] - y)
            time_s = float(record.get("sim_time", 0.0))
            if tilt_deg > _LYING_TILT_DEG:
                down[key] = True
                pending.pop(key, None)
            elif down.get(key) and tilt_deg <= UPRIGHT_TILT_DEG:
                down[key] = False
                pending[key] = {"agent": f"{key[0]}/{key[1]}", "upright_at_s": time_s, "back_after_s": None}
                getups.append(pending[key])
            if key in pending and est["confidence"] >= 0.5 and err <= CONFIDENT_OFF_M:
                pending.pop(key)["back_after_s"] = round(time_s - getups[-1]["upright_at_s"], 3)
            if frames[key] < SCORE_FROM_FRAME or tilt_deg > UPRIGHT_TILT_DEG:
                continue
            xy.append(err)
            heading.append((est["theta_deg"] - yaw_deg + 180.0) % 360.0 - 180.0)
            confident_off += est["confidence"] >= 0.5 and err > CONFIDENT_OFF_M
    if not xy:
        raise ReplayError(f"{path}: no scored frame (the records need 'truth' and vision frames)")
    e = sorted(xy)
    backs = [g["back_after_s"] for g in getups]
    return {
        "frames": len(xy),
        "xy_rmse_m": round(math.sqrt(sum(v * v for v in xy) / len(xy)), 4),
        "xy_median_m": round(e[len(e) // 2], 4),
        "xy_p95_m": round(e[min(len(e) - 1, int(0.95 * len(e)))], 4),
        "xy_max_m": round(e[-1], 4),
        "heading_rmse_deg": round(math.sqrt(sum(v * v for v in heading) / len(heading)), 3),
        "confident_off_fraction": round(confident_off / len(xy), 4),
        "getups": getups,
        "getup_back_max_s": None if not backs or None in backs else max(backs),
    }


def replay_arguments(what: str, description: str, argv: Optional[Sequence[str]]) -> argparse.Namespace:
    """The command line shared by ``apollo3d replay <what>``: FILE, --server, --json."""
    parser = argparse.ArgumentParser(prog=f"apollo3d replay {what}", description=description)
    parser.add_argument("file", metavar="FILE", help="JSON Lines recording")
    parser.add_argument("--server", choices=SERVERS, default="simspark", help="server that recorded FILE")
    parser.add_argument("--json", action="store_true", help="print JSON Lines (default: a text table)")
    if what == "localization":
        parser.add_argument(
            "--score",
            action="store_true",
            help="print one JSON object: the estimates scored against the records' truth (upright frames)",
        )
    return parser.parse_args(argv)


def print_replay(
    results: Iterable[dict], as_json: bool, header: str, row: Callable[[dict], str]
) -> int:
    """Print a replay's results (JSON Lines, or a table of ``header`` and ``row``); the exit code."""
    try:
        if not as_json:
            print(header)
        for result in results:
            print(json.dumps(result) if as_json else row(result))
    except BrokenPipeError:  # the reader went away (| head): not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        return 0
    except (ReplayError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``replay localization FILE [--server simspark|mujoco] [--json]``: print one line per record."""
    args = replay_arguments(
        "localization",
        "Run the localizer offline over recorded perceptions (JSON Lines with 'agent' and 'raw').",
        argv,
    )
    if args.score:
        try:
            print(json.dumps(score_localization(args.file, replay_localization(args.file, args.server))))
        except (ReplayError, OSError, json.JSONDecodeError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        return 0
    return print_replay(
        replay_localization(args.file, args.server),
        args.json,
        f"{'i':>6} {'x':>9} {'y':>9} {'theta_deg':>10} {'confidence':>10}",
        lambda r: f"{r['i']:>6} {r['x']:>9.4f} {r['y']:>9.4f} {r['theta_deg']:>10.3f} {r['confidence']:>10.3f}",
    )


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
