"""Start a whole game (or one team against a given server) as local processes, and report on it.

What runs, each in its own process group, logs in ``<run_dir>/logs``:

* a Zenoh router (``apollo3d router``): every service is a client of it;
* the embedded server (``apollo3d server``), unless a server URL is given;
* per team: its channel emulator and its observer (``apollo3d service
  channel_emulator|observer --team T``);
* per agent: agent_io, localizer, tracker, coordinator (``apollo3d service
  <name>``), or all four in one process with ``layout = "process-per-agent"``.

The summary's ``teams.<side>.hero`` (and our team's at the top level,
``hero``): the ground-truth Hero figures of :mod:`deploy.evaluation` and the
observer's ``role_conflicts`` (conflict onsets in PlayOn) and
``agreement_s`` (median agreement episode, seconds); ``teams.<side>.play``:
the side's kicks, shots, shots on target and the ball's territory
(:class:`deploy.evaluation.PlayTally`).

The deploy waits for every service's liveliness token, restarts a crashed
process with backoff (counted), prints a one-line live status, and at the end
writes ``summary.json`` into the run directory. Ctrl-C stops everything within
a few seconds. During the game :class:`deploy.faults.LivenessWatch` restarts
frozen processes, tells a router gap from deaths and times every recovery
(the summary's ``faults``); ``run_game(plan, during=hook)`` runs a
:data:`GameHook` alongside (``apollo3d chaos`` and ``soak`` are such hooks).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import re
import signal
import socket
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Awaitable, Callable, Sequence

from shared import keys
from shared.field import SIMSPARK_FIELD, FieldModel, field_by_name
from shared.config import ConfigError, ZenohSettings, zenoh_config
from shared.framing import frame
from shared.schemas import EstimateLog, GameClock, GroundTruth, SchemaError, ServiceStatus, TeamAgreement, decode

from deploy.access import AccessFiles, ensure_access, principal_of
from shared.platform import Platform, parse_server_url, platform_by_name, platform_of_server

from deploy.evaluation import GameEvaluator, HeroRule, TracingEvaluator, write_trace_line
from deploy.faults import LivenessWatch
from deploy.hosts import HostPlan, Placement, process_of_alive_key, single_host, validate_hosts

from deploy.registry import AGENT_SERVICES
from deploy.supervisor import ProcessSpec, Supervisor

log = logging.getLogger("deploy.game")

LAYOUTS = ("process-per-service", "process-per-agent")
SERVERS = ("embedded", "rcssservermj")
#: one of each per team
TEAM_SERVICES = ("channel_emulator", "observer")


@dataclass
class TeamPlan:
    name: str
    side: str
    players: int = 11
    #: the coordinator's profile: voting, nearest, no-comm or skeleton
    profile: str = "voting"
    #: this team's coordinator settings over the game's ``[services.coordinator]``, e.g.
    #: ``{"tactics": {"formation": {"forward_lead_m": 3.5}}}`` (``apollo3d game --tactic``)
    coordinator: dict[str, Any] = field(default_factory=dict)


@dataclass
class GamePlan:
    """Everything a game deploy needs (from the command line and the TOML file)."""

    seconds: float = 60.0
    fast: bool = False
    seed: int = 0
    #: "process-per-agent" (the default: the four services of an agent share one process and
    #: hand messages to each other on its event loop) or "process-per-service" (each its own
    #: process; every message crosses the router). On a 2-core machine the first plays an
    #: 11-v-11 game about 2.5 times faster (figures in the README).
    layout: str = "process-per-agent"
    teams: list[TeamPlan] = field(
        default_factory=lambda: [TeamPlan("Apollo3D", "left"), TeamPlan("Opponent", "right")]
    )
    run_dir: str = ""
    #: an external server (simspark://host:port, mujoco://host:port); empty: start ``server``
    server_url: str = ""
    #: the server the deploy starts when no server_url is given: "embedded" (ours, SimSpark
    #: protocol) or "rcssservermj" (the league's MuJoCo server from PyPI, as a subprocess)
    server: str = "embedded"
    #: rcssservermj: roll the ball to a random spot this often in PlayOn (s; 0 never: the robots
    #: walk and play it themselves), for tracking tests with standing robots (agent_io walk = false)
    roll_ball_every_s: float = 0.0
    monitor_port: int = 0
    start_timeout_s: float = 180.0
    json_output: bool = False
    #: extra settings per service name (the TOML's [services.<name>] tables)
    service_settings: dict[str, dict[str, Any]] = field(default_factory=dict)
    simulator_settings: dict[str, Any] = field(default_factory=dict)
    #: Zenoh usrpwd authentication and per-principal access-control rules (deploy.access)
    access_control: bool = True
    #: where the credentials go (default <run_dir>/secrets); several hosts of one game share them
    secrets_dir: str = ""
    #: the TOML's [[hosts]] (deploy.hosts); empty: everything on this machine, one router
    hosts: list[HostPlan] = field(default_factory=list)
    #: run only this host's share of ``hosts`` (empty: every host's, here)
    host: str = ""
    #: write the Hero trace (one JSON line per PlayOn cycle and side: the ball, every player, the
    #: acting Heroes and who the team elected; and the agents' estimate batches as they arrive;
    #: deploy.evaluation.TracingEvaluator) to this file, relative to ``run_dir``; empty: none.
    #: ``bench hero --rescore`` scores it again.
    hero_trace: str = ""

    def __post_init__(self) -> None:
        if self.server not in SERVERS:
            raise ConfigError(f"server must be one of {', '.join(SERVERS)}, not {self.server!r}")
        if self.server_url:
            try:
                parse_server_url(self.server_url)
            except ValueError as exc:
                raise ConfigError(str(exc)) from None
        if self.layout not in LAYOUTS:
            raise ConfigError(f"layout must be one of {', '.join(LAYOUTS)}, not {self.layout!r}")
        if self.seconds <= 0:
            raise ConfigError(f"seconds must be positive, not {self.seconds}")
        if not isinstance(self.hero_trace, str):
            raise ConfigError(f"hero_trace must be a file name, not {self.hero_trace!r}")
        names = [t.name for t in self.teams]
        if len(set(names)) != len(names):
            raise ConfigError("the two teams need different names")
        for t in self.teams:
            keys.check_team_name(t.name)
            if not 1 <= t.players <= 11:
                raise ConfigError(f"team {t.name}: players must be 1..11, not {t.players}")
        if self.platform.name == "rcssservermj" and max(t.players for t in self.teams) > 11:
            raise ConfigError("rcssservermj plays at most 11 per team")

    @property
    def embedded(self) -> bool:
        """Whether the deploy starts the embedded server."""
        return not self.server_url and self.server == "embedded"

    @property
    def starts_rcssservermj(self) -> bool:
        """Whether the deploy starts an rcssservermj as a subprocess."""
        return not self.server_url and self.server == "rcssservermj"

    @property
    def platform(self) -> Platform:
        """The simulator the agents play on (robot, vision, field, codec)."""
        if self.server_url:
            return platform_of_server(parse_server_url(self.server_url)[0])
        return platform_by_name("rcssservermj" if self.server == "rcssservermj" else "simspark")

    @property
    def field_name(self) -> str:
        """The field model: rcssservermj plays 7 v 7 on 55 x 36 ("ssim" rules) and 11 v 11 on FIFA's 105 x 68."""
        if self.platform.name == "rcssservermj" and max(t.players for t in self.teams) > 7:
            return "rcssservermj_fifa"
        return self.platform.field

    @property
    def team_services(self) -> tuple[str, ...]:
        """The per-team services: on rcssservermj neither the emulator (it knows SimSpark's rules
        only) nor the observer (it needs the speakers' echoes, which rcssservermj does not send)."""
        return TEAM_SERVICES if self.platform.name == "simspark" else ()


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "deploy.cli", *args]


def _sets(values: dict[str, Any]) -> list[str]:
    """``--set key=value`` arguments; a table becomes one ``--set`` per leaf (``a.b.c=value``)."""
    out = []
    for k, v in values.items():
        if isinstance(v, dict):
            out += _sets({f"{k}.{sub}": leaf for sub, leaf in v.items()})
        else:
            out += ["--set", f"{k}={json.dumps(v)}"]
    return out


def _merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` laid on it, tables merged key by key (neither is modified)."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def hero_rule_for(platform: Platform) -> HeroRule:
    """The Hero rule for the robots of ``platform``: from their measured motion profile where there is one."""
    if platform.motion_profile:
        from shared.motion_profile import load_profile

        profile = load_profile(platform.motion_profile)
        if profile is not None:
            return HeroRule.for_profile(profile)
    return HeroRule()


class GameMonitor:
    """The deploy's own view of the game over Zenoh: liveliness, clock and service status."""

    def __init__(self, field: FieldModel = SIMSPARK_FIELD, hero_trace: str | Path | None = None,
                 teams: dict[str, str] | None = None, hero_rule: HeroRule | None = None) -> None:
        """``hero_trace``: a file the Hero trace (:class:`~deploy.evaluation.TracingEvaluator`) is
        streamed to, which then also listens to the observers of ``teams`` (name -> side); ``hero_rule``:
        the Hero rule of the robots that play (default the embedded world's)."""
        rule = hero_rule or HeroRule()
        self.alive: set[str] = set()
        self.clock: GameClock | None = None
        self.status: dict[str, ServiceStatus] = {}
        self.bad_payloads = 0
        self.token_drops = 0
        self._trace_file = None
        #: Hero-trace lines that could not be written (the first failure stops the trace, not the game)
        self.trace_lost = 0
        self.evaluator: GameEvaluator
        if hero_trace:
            try:
                self._trace_file = open(hero_trace, "w")
            except OSError as exc:
                raise ConfigError(f"hero_trace: cannot write {hero_trace} ({exc.strerror or exc})") from None
            self.evaluator = TracingEvaluator(hero_rule=rule, field=field, sink=self._write_trace, keep=False)
            self.evaluator.team_sides = dict(teams or {})
        else:
            self.evaluator = GameEvaluator(hero_rule=rule, field=field)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._subs: list[Any] = []

    def bridge(self, fn):
        """A Zenoh callback that hands ``fn(key, kind, payload)`` to the monitor's loop (never blocks Zenoh's thread)."""
        loop = self._loop

        def cb(sample) -> None:
            try:
                loop.call_soon_threadsafe(fn, str(sample.key_expr), sample.kind, sample.payload.to_bytes())
            except RuntimeError:
                pass

        return cb

    def start(self, session) -> None:
        self._loop = asyncio.get_running_loop()
        bridge = self.bridge
        self._subs.append(session.liveliness().declare_subscriber(keys.ALL_ALIVE, bridge(self._on_alive), history=True))
        self._subs.append(session.declare_subscriber(keys.CLOCK, bridge(self._on_clock)))
        self._subs.append(session.declare_subscriber(keys.ALL_STATUS, bridge(self._on_status)))
        # The deploy is an evaluation tool: it may read the truth, the agents never do.
        self._subs.append(session.declare_subscriber(keys.TRUTH, bridge(self._on_truth)))
        self._subs.append(session.declare_subscriber(keys.ALL_EVAL, bridge(self._on_eval)))
        if isinstance(self.evaluator, TracingEvaluator):
            for team in self.evaluator.team_sides:
                self._subs.append(session.declare_subscriber(keys.observer_view(team), bridge(self._on_agreement)))

    def _on_alive(self, key: str, kind, _payload: bytes) -> None:
        import zenoh

        if kind == zenoh.SampleKind.PUT:
            self.alive.add(key)
        else:
            self.alive.discard(key)
            self.token_drops += 1

    def _on_clock(self, _key: str, _kind, payload: bytes) -> None:
        try:
            self.clock = decode(payload, GameClock)
        except SchemaError:
            self.bad_payloads += 1

    def _on_truth(self, _key: str, _kind, payload: bytes) -> None:
        try:
            self.evaluator.on_truth(decode(payload, GroundTruth))
        except SchemaError:
            self.bad_payloads += 1

    def _on_eval(self, _key: str, _kind, payload: bytes) -> None:
        try:
            self.evaluator.on_log(decode(payload, EstimateLog))
        except SchemaError:
            self.bad_payloads += 1

    def _write_trace(self, record: dict[str, Any]) -> None:
        if self._trace_file is None:
            self.trace_lost += 1
            return
        try:
            write_trace_line(self._trace_file, record)
        except OSError as exc:  # a full disk: the game goes on, the trace stops here
            self.trace_lost += 1
            log.warning("hero trace stopped: %s", exc)
            with contextlib.suppress(OSError):
                self._trace_file.close()
            self._trace_file = None

    def _on_agreement(self, _key: str, _kind, payload: bytes) -> None:
        if not isinstance(self.evaluator, TracingEvaluator):
            return  # only the trace records the observers' view
        try:
            self.evaluator.on_agreement(decode(payload, TeamAgreement))
        except SchemaError:
            self.bad_payloads += 1

    def _on_status(self, key: str, _kind, payload: bytes) -> None:
        try:
            self.status[key] = decode(payload, ServiceStatus)
        except SchemaError:
            self.bad_payloads += 1

    def close(self) -> None:
        for sub in self._subs:
            with contextlib.suppress(Exception):
                sub.undeclare()
        self._subs.clear()
        if self._trace_file is not None:
            with contextlib.suppress(OSError):
                self._trace_file.close()
            self._trace_file = None


def expected_alive(plan: GamePlan, embedded: bool) -> dict[str, list[str]]:
    """The liveliness keys the game needs, by group ("game" and each team name)."""
    game = [keys.game_alive("simulator")] if embedded else []
    if plan.platform.name == "rcssservermj":
        game.append(keys.game_alive("mujoco_monitor"))
    out: dict[str, list[str]] = {"game": game}
    for team in plan.teams:
        out[team.name] = [
            keys.agent_alive(team.name, unum, svc) for unum in range(1, team.players + 1) for svc in AGENT_SERVICES
        ] + [keys.team_alive(team.name, svc) for svc in plan.team_services]
    return out


#: the Zenoh arguments of a process, from its (team, unum, service); see run_game
JoinArgs = Callable[[str | None, int | None, str], list[str]]


def process_specs(
    plan: GamePlan,
    router: str,
    server_url: str,
    embedded_ports: tuple[int, int] | None,
    join: JoinArgs | None = None,
    mujoco_ports: tuple[int, int] | None = None,
) -> list[ProcessSpec]:
    """The processes of a game, in start order (router excluded).

    ``embedded_ports`` (agent, monitor): the embedded server's, when it plays;
    ``mujoco_ports`` (agent, monitor): an rcssservermj the deploy starts.

    ``join(team, unum, service)``: how that process joins Zenoh (its host's
    router, its credentials); default ``--router <router>`` for all.
    """
    specs: list[ProcessSpec] = []
    join = join or (lambda _team, _unum, _service: ["--router", router])
    if embedded_ports is not None:
        agent_port, monitor_port = embedded_ports
        sim = {
            "agent_port": agent_port,
            "monitor_port": monitor_port,
            "mode": "fast" if plan.fast else "realtime",
            "seed": plan.seed,
            "start_agents": sum(t.players for t in plan.teams),
            "stop_after_s": 0.0,
            **{f"team_{t.side}": t.name for t in plan.teams},
            **plan.simulator_settings,
        }
        specs.append(ProcessSpec("simulator", _cli("service", "simulator", *join(None, None, "simulator"), *_sets(sim)), alive_keys=[keys.game_alive("simulator")]))
    specs += mujoco_specs(plan, server_url, join, mujoco_ports)
    names = [t.name for t in plan.teams]
    for team in plan.teams:
        if not plan.team_services:
            break
        others = [n for n in names if n != team.name]
        channel = {
            "opponent": others[0] if others else "",
            "players": team.players,
            # With a real server the server carries the messages; the emulator only predicts them.
            "mode": "emulate" if embedded_ports is not None else "shadow",
            **plan.service_settings.get("channel_emulator", {}),
        }
        specs.append(
            ProcessSpec(
                f"{team.name}-channel",
                _cli("service", "channel_emulator", *join(team.name, None, "channel_emulator"), "--team", team.name,
                     *_sets(channel)),
                alive_keys=[keys.team_alive(team.name, "channel_emulator")],
            )
        )
        specs.append(
            ProcessSpec(
                f"{team.name}-observer",
                _cli("service", "observer", *join(team.name, None, "observer"), "--team", team.name,
                     *_sets({"players": team.players, "schedule_players": team.players,
                             "field": plan.field_name, **plan.service_settings.get("observer", {})})),
                alive_keys=[keys.team_alive(team.name, "observer")],
            )
        )
    # What the cores must know of the simulator: its robot, vision noise, field and codec.
    where = {"platform": plan.platform.name, "field": plan.field_name}
    for team in plan.teams:
        for unum in range(1, team.players + 1):
            per_service = {
                "agent_io": {
                    "server": server_url,
                    # A real server carries say/hear itself and publishes no clock: one agent does.
                    # The embedded server has the walk, kick and get-up effectors, with or without
                    # the odometry that "auto" would tell them by (simulator.real_walk sends none).
                    **(
                        {"effectors": "extended"}
                        if embedded_ports is not None
                        else {"server_channel": True, "publish_clock": team is plan.teams[0] and unum == 1}
                    ),
                    **plan.service_settings.get("agent_io", {}),
                },
                "localizer": {"seed": plan.seed, **where, **plan.service_settings.get("localizer", {})},
                "tracker": {**where, **plan.service_settings.get("tracker", {})},
                "coordinator": _merged({
                    "profile": team.profile,
                    "players": team.players,
                    **where,
                    **plan.service_settings.get("coordinator", {}),
                }, team.coordinator),
            }
            ident = ["--team", team.name, "--unum", str(unum)]
            # rcssserver3d in sync mode hangs when agents join concurrently: one at a time
            # (agent_io is alive once its scene/init went out).
            one_at_a_time = plan.platform.name == "simspark" and not plan.embedded
            if plan.layout == "process-per-agent":
                argv = _cli("service", "agent", *join(team.name, unum, "agent"), *ident)
                for svc, values in per_service.items():
                    argv += _sets({f"{svc}.{k}": v for k, v in values.items()})
                specs.append(
                    ProcessSpec(
                        f"{team.name}-{unum}",
                        argv,
                        alive_keys=[keys.agent_alive(team.name, unum, s) for s in AGENT_SERVICES],
                        gate=one_at_a_time,
                    )
                )
            else:
                for svc in AGENT_SERVICES:
                    specs.append(
                        ProcessSpec(
                            f"{team.name}-{unum}-{svc}",
                            _cli("service", svc, *join(team.name, unum, svc), *ident, *_sets(per_service[svc])),
                            alive_keys=[keys.agent_alive(team.name, unum, svc)],
                            gate=one_at_a_time and svc == "agent_io",
                        )
                    )
    return specs


def mujoco_specs(
    plan: GamePlan, server_url: str, join: JoinArgs, mujoco_ports: tuple[int, int] | None
) -> list[ProcessSpec]:
    """rcssservermj (when the deploy starts it) and its monitor link, which gates the agents' start.

    The server runs in ``<run_dir>/rcssservermj`` (it writes its logs into its
    working directory), headless, in sync mode when the game is fast, with
    FIFA rules (11 per team, 105 x 68) for more than 7 players a side.
    """
    if plan.platform.name != "rcssservermj":
        return []
    specs = []
    if mujoco_ports is not None:
        agent_port, monitor_port = mujoco_ports
        workdir = Path(plan.run_dir) / "rcssservermj"
        workdir.mkdir(parents=True, exist_ok=True)
        argv = [sys.executable, "-m", "rcsssmj", "--no-render", "--aport", str(agent_port), "--mport", str(monitor_port)]
        if plan.fast:
            argv.append("--no-realtime")
        if plan.field_name == "rcssservermj_fifa":
            argv += ["--rules", "fifa"]
        # A crashed server is not restarted under a running game: its agents would join a new game.
        specs.append(ProcessSpec("rcssservermj", argv, cwd=str(workdir), restart=False))
        monitor = f"127.0.0.1:{monitor_port}"
    else:
        _, host, port = parse_server_url(server_url)
        monitor = f"{host}:{plan.monitor_port or port + 1}"
    settings = {
        "monitor": monitor,
        "seed": plan.seed,
        # Our own server: we are its referee (kick-off) and roll the ball; someone else's: we only watch.
        # (3 s after both teams are in: beamed robots sway for a second or two after the beam)
        **({"kick_off_after_s": 3.0, "roll_ball_every_s": plan.roll_ball_every_s} if mujoco_ports else {}),
        **plan.service_settings.get("mujoco_monitor", {}),
    }
    specs.append(
        ProcessSpec(
            "mujoco_monitor",
            _cli("service", "mujoco_monitor", *join(None, None, "mujoco_monitor"), *_sets(settings)),
            alive_keys=[keys.game_alive("mujoco_monitor")],
            # rcsssmj 0.2.1 crashes when an agent joins before its first simulation step
            gate=True,
        )
    )
    return specs


def process_cpu_s(pid: int) -> float | None:
    """CPU time (s, user + system, all threads) of process ``pid`` from ``/proc``; None when it is gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            # the command name (field 2) may hold spaces: the fields after its ")" start with field 3
            fields = f.read().rsplit(b")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime: fields 14, 15


class CpuMeter:
    """The CPU the game's processes on this host used between two snapshots (the summary's ``cpu``).

    :meth:`start` at the first clock, :meth:`stop` when the game ends: for
    every supervised process (and this deploy process) the CPU time it used
    in between, from ``/proc`` (10 ms ticks). ``per_agent_cycle_ms``: each
    agent's CPU (its one process, or its services' processes) divided by
    the cycles played, mean and max over the agents; an agent with a
    process restarted in between is left out (``agents_restarted``).
    ``total_cores``: the CPU of all the processes over the wall time, the
    cores the game kept busy on average (a process that died in between
    counts until its last snapshot only: not at all).
    """

    def __init__(self, team_names: Sequence[str]) -> None:
        names = "|".join(re.escape(t) for t in sorted(team_names, key=len, reverse=True))
        #: an agent's process: "<team>-<unum>" (process-per-agent) or "<team>-<unum>-<service>"
        self._agent = re.compile(rf"^({names})-(\d+)(?:-[a-z_]+)?$") if names else None
        self._start: tuple[float, int, dict[str, tuple[int, float]]] | None = None
        self._stop: tuple[float, int, dict[str, tuple[int, float]]] | None = None

    @staticmethod
    def _snapshot(pids: dict[str, int]) -> dict[str, tuple[int, float]]:
        out = {}
        for name, pid in pids.items():
            cpu = process_cpu_s(pid)
            if cpu is not None:
                out[name] = (pid, cpu)
        own = os.times()
        out["deploy"] = (os.getpid(), own.user + own.system)
        return out

    def start(self, pids: dict[str, int], cycle: int) -> None:
        self._start = (time.monotonic(), cycle, self._snapshot(pids))

    def stop(self, pids: dict[str, int], cycle: int) -> None:
        if self._start is not None:
            self._stop = (time.monotonic(), cycle, self._snapshot(pids))

    def summary(self) -> dict[str, Any]:
        if self._start is None or self._stop is None:
            return {"per_agent_cycle_ms": None, "total_cores": None}
        (t0, c0, before), (t1, c1, after) = self._start, self._stop
        cycles = max(c1 - c0, 0)
        used: dict[str, float] = {}
        restarted: set[str] = set()
        for name, (pid, cpu) in after.items():
            was = before.get(name)
            if was is not None and was[0] == pid:
                used[name] = cpu - was[1]
            else:
                used[name] = cpu  # started in between: all its CPU is the game's
                restarted.add(name)
        agents: dict[tuple[str, int], float] = {}
        broken: set[tuple[str, int]] = set()
        for name, cpu in used.items():
            m = self._agent.match(name) if self._agent is not None else None
            if m is None:
                continue
            key = (m.group(1), int(m.group(2)))
            agents[key] = agents.get(key, 0.0) + cpu
            if name in restarted:
                broken.add(key)
        per_cycle = [1e3 * cpu / cycles for key, cpu in agents.items() if key not in broken] if cycles else []
        wall = t1 - t0
        return {
            "per_agent_cycle_ms": {
                "mean": round(sum(per_cycle) / len(per_cycle), 3),
                "max": round(max(per_cycle), 3),
            } if per_cycle else None,
            "total_cores": round(sum(used.values()) / wall, 3) if wall > 0 else None,
            "agents": len(per_cycle),
            "agents_restarted": len(broken),
            "cycles": cycles,
            "wall_s": round(wall, 3),
            "processes": len(used),
        }


async def wait_for_router(endpoint: str, timeout_s: float = 20.0) -> None:
    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            _, w = await asyncio.open_connection(host, int(port))
            w.close()
            return
        except OSError:
            if time.monotonic() > deadline:
                raise RuntimeError(f"the Zenoh router did not come up on {endpoint}") from None
            await asyncio.sleep(0.05)


async def send_trainer(host: str, port: int, command: str) -> None:
    """Send one trainer command to a monitor port."""
    reader, writer = await asyncio.open_connection(host, port)
    try:
        writer.write(frame(command.encode("ascii")))
        await writer.drain()
    finally:
        writer.close()
        with contextlib.suppress(Exception):
            await writer.wait_closed()


def _players_connected(mon: GameMonitor, team_name: str, side: str) -> int:
    """How many of a team's robots are on the server: the server's count (the embedded one's clock),
    else, for a server that is not ours and counts nothing for us, our agent_io's own."""
    c = mon.clock
    connected = 0 if c is None else (c.connected_left if side == "left" else c.connected_right)
    if not connected:
        prefix = f"{keys.ROOT}/{team_name}/agent/"
        connected = sum(
            1
            for key, st in mon.status.items()
            if key.startswith(prefix) and st.service == "agent_io" and st.gauges.get("connected") == 1.0
        )
    return connected


def _status_line(
    mon: GameMonitor, plan: GamePlan, expected_total: int, wall0: float, first: GameClock | None = None
) -> str:
    """One line of progress; ``t`` counts from ``first`` (a server someone else runs may be well into its time)."""
    c = mon.clock
    if c is None:
        return f"waiting for the server... services {len(mon.alive)}/{expected_total}"
    wall = time.monotonic() - wall0
    played = (c.cycle - first.cycle) * 0.02 if first is not None else c.sim_time_s
    rtf = played / wall if wall > 0 else 0.0
    players = {t.side: _players_connected(mon, t.name, t.side) for t in plan.teams}
    return (
        f"t={played:6.1f}s/{plan.seconds:.0f}s  {c.play_mode:<14} "
        f"{c.team_left or 'left'} {c.score_left}:{c.score_right} {c.team_right or 'right'}  "
        f"players {players.get('left', 0)}+{players.get('right', 0)}  services {len(mon.alive)}/{expected_total}  "
        f"x{rtf:4.1f} realtime  late {c.late_cycles}"
    )


def _sum_counter(statuses: list[ServiceStatus], name: str) -> int:
    return int(sum(s.counters.get(name, 0) for s in statuses))


def channel_summary(status: ServiceStatus) -> dict[str, Any]:
    """The team channel's figures from its emulator's status counters and gauges."""
    c, g = status.counters, status.gauges
    rejected = {k[len("rejected_"):]: v for k, v in c.items() if k.startswith("rejected_")}
    return {
        "offered": c.get("offered", 0),
        "delivered": c.get("delivered", 0),
        "rejected": rejected,
        "lost_to_capacity": c.get("lost_to_capacity", 0),
        "late_says": c.get("late_says", 0),
        "utilization": round(g.get("utilization", 0.0), 4),
        "age_of_information_s": {
            "median": g.get("aoi_median_s"),
            "p95": g.get("aoi_p95_s"),
        },
    }


def hero_summary(mon: GameMonitor, team: TeamPlan) -> dict[str, Any]:
    """A team's Hero figures: measured from the truth, plus its observer's conflicts and agreement time."""
    out: dict[str, Any] = mon.evaluator.hero_summary(team.side)
    observer = mon.status.get(keys.team_status(team.name, "observer"))
    c = observer.counters if observer is not None else {}
    g = observer.gauges if observer is not None else {}
    # None: no observer status arrived (not: no conflict)
    out["role_conflicts"] = c.get("role_conflicts", 0) if observer is not None else None
    out["role_conflict_cycles"] = c.get("role_conflict_cycles", 0) if observer is not None else None
    median = g.get("agreement_median_s")
    out["agreement_s"] = round(median, 4) if median is not None else None
    out["agreement_episodes"] = c.get("agreement_episodes", 0)
    out["agreed_fraction"] = round(g["agreed_fraction"], 5) if "agreed_fraction" in g else None
    return out


def build_summary(
    plan: GamePlan,
    mon: GameMonitor,
    sup: Supervisor,
    expected: dict[str, list[str]],
    wall_seconds: float,
    first_clock: GameClock | None,
    alive_at_end: set[str] | None = None,
) -> dict[str, Any]:
    """The game's summary. ``alive_at_end``: the liveliness tokens held when the game ended (default: now);
    a service of another host's team may stop while this host still waits for the final counters."""
    alive = mon.alive if alive_at_end is None else alive_at_end
    clock = mon.clock
    cycles = clock.cycle - (first_clock.cycle if first_clock else 0) if clock else 0
    sim_seconds = round(cycles * 0.02, 3)
    summary: dict[str, Any] = {
        "sim_seconds": sim_seconds,
        "wall_seconds": round(wall_seconds, 3),
        "realtime_factor": round(sim_seconds / wall_seconds, 3) if wall_seconds > 0 else 0.0,
        "cycles": cycles,
        "late_cycles": clock.late_cycles if clock else 0,
        "mode": "fast" if plan.fast else "realtime",
        "seed": plan.seed,
        "layout": plan.layout,
        "run_dir": str(sup.run_dir),
        "hero_trace": str(Path(sup.run_dir) / plan.hero_trace) if plan.hero_trace else None,
        # records left out of the trace after a write failed (0: the trace is whole)
        "hero_trace_lost": mon.trace_lost,
        "teams": {},
    }
    for team in plan.teams:
        side = team.side
        statuses = [
            st for key, st in mon.status.items() if key.startswith(f"{keys.ROOT}/{team.name}/agent/")
        ]
        io = [st for st in statuses if st.service == "agent_io"]
        team_procs = [c for n, c in sup.children.items() if n.startswith(f"{team.name}-")]
        connected = _players_connected(mon, team.name, side)
        goals = 0
        if clock is not None:
            goals = clock.score_left if side == "left" else clock.score_right
        exp = expected[team.name]
        coordinators = [st for st in statuses if st.service == "coordinator"]
        reused = [st.gauges["plans_reused_fraction"] for st in coordinators if "plans_reused_fraction" in st.gauges]
        summary["teams"][side] = {
            "name": team.name,
            "profile": team.profile,
            # the tactic parameters this team played with beside the defaults (--tactic)
            "tactics": team.coordinator.get("tactics", {}),
            "players_connected": connected,
            "goals": goals,
            "services": {
                "expected": len(exp),
                "alive": sum(1 for k in exp if k in alive),
                "restarts": sum(c.restarts for c in team_procs),
            },
            "percepts": {
                "published": _sum_counter(io, "percepts_published"),
                "parse_errors": _sum_counter(io, "parse_errors"),
                # objects left out of perceptions for a non-finite number (the perception stays)
                "nonfinite_dropped": _sum_counter(io, "nonfinite_dropped"),
            },
            "decode_errors": _sum_counter(statuses, "decode_errors"),
            "decision_timeouts": _sum_counter(io, "decision_timeouts"),
            "late_actions": _sum_counter(io, "late_actions"),
            # the share of cycles whose formation and role plan were reused unchanged (Tactician), mean
            # over the team's coordinators; None before any reported it
            "plans_reused_fraction": round(sum(reused) / len(reused), 4) if reused else None,
            # cycles the team's players held still as the understudy (tactics understudy_hold_s)
            "understudy_cycles": int(sum(st.gauges.get("understudy_cycles", 0.0) for st in coordinators)),
            # actions the server has no effector for (walk, kick, get-up on a real server), by kind
            "unavailable_actions": {
                k[len("unavailable_"):]: _sum_counter(io, k)
                for k in sorted({k for st in io for k in st.counters if k.startswith("unavailable_")})
            },
        }
        summary["teams"][side]["hero"] = hero_summary(mon, team)
        summary["teams"][side]["play"] = mon.evaluator.play_summary(side)
        if any("motion_ms" in st.gauges for st in io):
            # rcssservermj's motion core: the cycles it walked, and its CPU per cycle (last cycle, ms)
            summary["teams"][side]["motion"] = {
                "walk_cycles": _sum_counter(io, "walks"),
                "motion_ms_max": round(max(st.gauges.get("motion_ms", 0.0) for st in io), 3),
                # the motion cores' own counts: falls they detected, get-ups started and ended upright
                "falls_detected": int(sum(st.gauges.get("motion_falls", 0.0) for st in io)),
                "getups": int(sum(st.gauges.get("motion_getups", 0.0) for st in io)),
                "getups_done": int(sum(st.gauges.get("motion_getups_done", 0.0) for st in io)),
                "kicks": int(sum(st.gauges.get("motion_kicks", 0.0) for st in io)),
                # the server set a robot's joints to 0 (the referee's drop at the touchline after 15 s on the ground)
                "drops": int(sum(st.gauges.get("motion_drops", 0.0) for st in io)),
                # from the server's truth: falls, the lying share, falls per player-minute, metres walked
                **mon.evaluator.motion_summary(side),
            }
        channel = mon.status.get(keys.team_status(team.name, "channel_emulator"))
        if channel is not None:
            summary["teams"][side]["channel"] = channel_summary(channel)
        elif plan.platform.name != "simspark":
            # No emulator: what the server carried, as the agents counted it.
            summary["teams"][side]["channel"] = {
                "said": _sum_counter(io, "says_sent"),
                "heard": _sum_counter(io, "hears_published"),
                "reports_decoded": _sum_counter(coordinators, "reports_published"),
                "rejected": {
                    k[len("says_rejected_"):]: v
                    for st in io
                    for k, v in st.counters.items()
                    if k.startswith("says_rejected_")
                },
            }
    left = summary["teams"].get("left", {})
    if "channel" in left:
        # Our team's channel figures at the top level (the issue's `channel.*` keys).
        summary["channel"] = left["channel"]
    if "hero" in left:
        summary["hero"] = left["hero"]
    summary.update(mon.evaluator.summary())
    summary["bad_payloads"] = mon.bad_payloads
    monitor = mon.status.get(keys.game_status("mujoco_monitor"))
    if monitor is not None:
        summary["rcssservermj"] = {
            k: v for k, v in monitor.counters.items()
            if k in ("frames", "truth_published", "parse_errors", "kick_offs", "drop_balls", "ball_rolls")
        }
        proc = sup.children.get("rcssservermj")
        if proc is not None:
            # still running at the end (the deploy stops it afterwards), and its exits before that
            summary["rcssservermj"]["running_at_end"] = sup.running("rcssservermj")
            summary["rcssservermj"]["exits"] = list(proc.exits)
    sim = mon.status.get(keys.game_status("simulator"))
    if sim is not None:
        summary["simulator"] = {
            k: v for k, v in sim.counters.items() if k in ("kicks", "bad_frames", "bad_effectors", "syn_timeouts", "late_cycles")
        }
    return summary


@dataclass
class GameNetwork:
    """Where the processes of a game run and how they join Zenoh (hosts, routers, credentials).

    ``local``: the hosts whose share this deploy runs (every host, or the one
    ``plan.host`` names); each gets its own router. The deploy's own session
    is a client of ``router`` (its host's) with the ``deploy`` credentials.
    """

    placement: Placement
    local: list[HostPlan]
    access: AccessFiles | None
    #: the embedded server's (agent, monitor) ports and address; None with an external server
    server_ports: tuple[int, int] | None
    server_address: str

    @classmethod
    def for_plan(cls, plan: GamePlan, run_dir: Path) -> "GameNetwork":
        embedded = plan.embedded
        teams = [(t.name, t.players) for t in plan.teams]
        if plan.hosts:
            placement = validate_hosts(plan.hosts, teams, embedded)
        elif plan.host:
            raise ConfigError(f"--host {plan.host}: the configuration describes no [[hosts]]")
        else:
            placement = single_host(teams, f"tcp/127.0.0.1:{free_port()}", embedded)
        local = [placement.host(plan.host)] if plan.host else list(placement.hosts)
        server = placement.server_host
        ports = None
        if embedded and server is not None:
            # Several hosts agree on the server's ports beforehand; alone, any free pair will do.
            ports = (server.server_port, server.monitor_port) if plan.hosts else (
                free_port(), plan.monitor_port or free_port())
        access = None
        if plan.access_control:
            access = ensure_access(
                plan, plan.secrets_dir or run_dir / "secrets", routers=[h.listen for h in placement.hosts]
            )
        return cls(placement, local, access, ports, server.address if server else "127.0.0.1")

    @property
    def router(self) -> str:
        """The router of this deploy's own session."""
        names = [h.name for h in self.local]
        deploy = self.placement.deploy_host
        return (deploy if deploy.name in names else self.local[0]).listen

    def join(self, team: str | None, unum: int | None, service: str) -> list[str]:
        """A process's Zenoh arguments: its host's router and its credentials (file paths only)."""
        argv = ["--router", self.placement.host_of(team, unum, service).listen]
        if self.access is not None:
            argv += self.access.zenoh_sets(principal_of(team, unum, service))
        return argv

    def runs_here(self, spec: ProcessSpec) -> bool:
        if not spec.alive_keys:  # a server process of ours (rcssservermj) runs with its monitor link
            team, unum, service = None, None, "mujoco_monitor"
        else:
            team, unum, service = process_of_alive_key(spec.alive_keys[0])
        return self.placement.host_of(team, unum, service).name in {h.name for h in self.local}

    @property
    def runs_server(self) -> bool:
        server = self.placement.server_host
        return server is not None and server.name in {h.name for h in self.local}

    def router_specs(self) -> list[ProcessSpec]:
        specs = []
        for h in self.local:
            argv = _cli("router", "--listen", h.listen, *[a for e in h.connect for a in ("--connect", e)])
            if self.access is not None:
                argv += ["--access", str(self.access.access_file)]
            specs.append(ProcessSpec("router" if len(self.placement.hosts) == 1 else f"router-{h.name}", argv))
        return specs

    def deploy_settings(self) -> ZenohSettings:
        if self.access is None:
            return ZenohSettings(connect=[self.router])
        from deploy.access import DEPLOY

        return ZenohSettings(
            connect=[self.router], user=DEPLOY, password_file=str(self.access.password_file(DEPLOY))
        )


@dataclass
class GameContext:
    """What a :data:`GameHook` gets while the game plays: the plan, the processes, the deploy's view."""

    plan: GamePlan
    supervisor: Supervisor
    monitor: GameMonitor
    session: Any
    watch: LivenessWatch
    #: set it to end the game now (a normal end, not an interruption)
    finish: asyncio.Event = field(default_factory=asyncio.Event)


#: run_game's extension point (chaos, soak): a coroutine run from "every service alive" to the
#: end of the game, then cancelled; an exception it raises ends the game and is raised.
GameHook = Callable[[GameContext], Awaitable[None]]


async def run_game(plan: GamePlan, during: GameHook | None = None) -> dict[str, Any]:
    """Play the game the plan describes (running ``during`` alongside); returns (and writes) the summary."""
    import zenoh

    if plan.server_url:
        # Someone else's server: fail in seconds with what to do, not after the start timeout.
        probe_server(plan.server_url)
    run_dir = Path(plan.run_dir or f"runs/{time.strftime('%Y%m%d-%H%M%S')}-seed{plan.seed}")
    run_dir.mkdir(parents=True, exist_ok=True)
    # First, as it may refuse the plan (a trace file it cannot write) before anything starts.
    trace_path = run_dir / plan.hero_trace if plan.hero_trace else None
    mon = GameMonitor(field_by_name(plan.field_name), trace_path, {t.name: t.side for t in plan.teams},
                      hero_rule_for(plan.platform))
    if plan.server_url:
        # Someone else's server: we do not referee it, and it may never leave BeforeKickOff.
        mon.evaluator.estimate_modes = None
    # Two standby interpreters serve restarts in a fraction of a second (deploy.standby).
    sup = Supervisor(run_dir, standbys=2)
    net = GameNetwork.for_plan(plan, run_dir)
    router = net.router
    embedded = plan.embedded
    ports = net.server_ports
    mujoco_ports = (free_port(), free_port()) if plan.starts_rcssservermj else None
    if mujoco_ports is not None:
        plan = replace(plan, run_dir=str(run_dir))
        server_url = f"mujoco://127.0.0.1:{mujoco_ports[0]}"
    else:
        server_url = plan.server_url or f"simspark://{net.server_address}:{ports[0]}"
    if plan.hosts and embedded:
        # The server listens where the other hosts' agents can reach it.
        plan = replace(plan, simulator_settings={"host": net.server_address, **plan.simulator_settings})
    expected = expected_alive(plan, embedded)
    expected_total = sum(len(v) for v in expected.values())
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    (run_dir / "plan.json").write_text(json.dumps(asdict(plan), indent=2))
    session = None
    interactive = sys.stderr.isatty()
    wall0 = time.monotonic()
    first_clock: GameClock | None = None
    interrupted = False
    side_tasks: list[asyncio.Task] = []
    watch: LivenessWatch | None = None
    cpu = CpuMeter([t.name for t in plan.teams])
    try:
        for spec in net.router_specs():
            await sup.start(spec)
        for host in net.local:
            await wait_for_router(host.listen)
        session = zenoh.open(zenoh_config(net.deploy_settings()))
        mon.start(session)
        for spec in process_specs(plan, router, server_url, ports, join=net.join, mujoco_ports=mujoco_ports):
            if net.runs_here(spec):
                await sup.start(spec)
                if spec.gate:
                    await _wait_alive(mon, sup, spec, stop, plan.start_timeout_s)
        # Every service up (liveliness) before the clock matters.
        deadline = time.monotonic() + plan.start_timeout_s
        all_keys = [k for v in expected.values() for k in v]
        while not stop.is_set():
            missing = [k for k in all_keys if k not in mon.alive]
            if not missing:
                break
            if time.monotonic() > deadline:
                raise RuntimeError(f"{len(missing)} services did not come up, e.g. {missing[:3]}")
            await asyncio.sleep(0.1)
        log.info("all services alive", extra={"fields": {"services": expected_total}})
        # From here on a frozen process is restarted and every outage timed (deploy.faults).
        watch = LivenessWatch(sup, mon, session)
        side_tasks.append(loop.create_task(watch.run(), name="liveness-watch"))
        context = GameContext(plan, sup, mon, session, watch)
        if during is not None:
            side_tasks.append(loop.create_task(during(context), name="game-hook"))
        last_print = 0.0
        while not stop.is_set() and not context.finish.is_set():
            if any(t.done() and not t.cancelled() and t.exception() is not None for t in side_tasks):
                break
            clock = mon.clock
            if clock is not None and first_clock is None:
                first_clock = clock
                wall0 = time.monotonic()
                cpu.start(sup.pids(), clock.cycle)
            if clock is not None and first_clock is not None and (clock.cycle - first_clock.cycle) * 0.02 >= plan.seconds:
                break
            now = time.monotonic()
            if now - last_print >= (0.5 if interactive else 5.0):
                line = _status_line(mon, plan, expected_total, wall0, first_clock)
                print(("\r" + line) if interactive else line, end="" if interactive else "\n", file=sys.stderr, flush=True)
                last_print = now
            await asyncio.sleep(0.05)
        interrupted = stop.is_set()
        wall_seconds = time.monotonic() - wall0
        if mon.clock is not None:
            cpu.stop(sup.pids(), mon.clock.cycle)
        # Who was alive at the end: another host's team stops its services on the same clock, possibly
        # before the final counters below are in.
        alive_at_end = set(mon.alive)
        await _end_side_tasks(side_tasks)
        if interactive:
            print(file=sys.stderr)
        # Freeze the game, then give every service one status period to report its final counters.
        if embedded and ports is not None and net.runs_server:
            with contextlib.suppress(OSError):
                await send_trainer(net.server_address, ports[1], "(killsim)")
        final_clock = mon.clock
        await asyncio.sleep(1.3)
        if final_clock is not None:
            mon.clock = final_clock
        summary = build_summary(plan, mon, sup, expected, wall_seconds, first_clock, alive_at_end)
        summary["interrupted"] = interrupted
        summary["cpu"] = cpu.summary()
        summary["faults"] = watch.summary()
        summary["access_control"] = net.access is not None
        summary["hosts"] = {h.name: h.listen for h in net.local}
    finally:
        for task in side_tasks:
            task.cancel()
        mon.close()
        if session is not None:
            session.close()
        await sup.stop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(Exception):
                loop.remove_signal_handler(sig)
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


class GameStartError(RuntimeError):
    """The game could not start (a server that does not answer, a service that never came up); the
    message says what to do. The command line prints it without a traceback."""


def probe_server(url: str, timeout_s: float = 5.0) -> None:
    """Connect once to the server at ``url`` (``simspark://host:port``, ``mujoco://host:port``), retrying
    for ``timeout_s``; :class:`GameStartError` naming what to do when nothing answers."""
    scheme, host, port = parse_server_url(url)
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with socket.create_connection((host, port), timeout=min(2.0, timeout_s)):
                return
        except OSError as exc:
            if time.monotonic() >= deadline:
                start = {"simspark": "rcssserver3d (or apollo3d server)", "mujoco": "python -m rcsssmj"}.get(scheme, "it")
                raise GameStartError(
                    f"no server answers at {url} ({exc.strerror or exc}); start {start} there first, "
                    "or check the host and the agent port"
                ) from None
            time.sleep(0.2)


async def _wait_alive(mon: GameMonitor, sup: Supervisor, spec: ProcessSpec, stop: asyncio.Event, timeout_s: float) -> None:
    """Wait for ``spec``'s liveliness tokens (a gate: the processes after it need it up)."""
    deadline = time.monotonic() + timeout_s
    while not stop.is_set() and not all(k in mon.alive for k in spec.alive_keys):
        if time.monotonic() > deadline:
            raise GameStartError(f"{spec.name} did not come up within {timeout_s:.0f} s (see {sup.run_dir}/logs/{spec.name}.log)")
        for name, child in sup.children.items():
            if child.spec.restart is False and child.exits:
                raise GameStartError(f"{name} exited with {child.exits[-1]} at start (see {sup.run_dir}/logs/{name}.log)")
        await asyncio.sleep(0.05)


async def _end_side_tasks(tasks: list[asyncio.Task]) -> None:
    """Cancel the watch and the hook at the end of the game; an exception of theirs is raised here."""
    for task in tasks:
        task.cancel()
    for task in tasks:
        with contextlib.suppress(asyncio.CancelledError):
            await task


def print_summary(summary: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(summary))
        return
    print(f"game over after {summary['sim_seconds']:.1f} s simulated in {summary['wall_seconds']:.1f} s "
          f"(x{summary['realtime_factor']:.2f} real time, {summary['mode']}), "
          f"{summary['cycles']} cycles, {summary['late_cycles']} late")
    for side in ("left", "right"):
        t = summary["teams"].get(side)
        if not t:
            continue
        sv = t["services"]
        print(
            f"  {side:5} {t['name']:<12} goals {t['goals']}  players {t['players_connected']}  "
            f"services {sv['alive']}/{sv['expected']} alive, {sv['restarts']} restarts  "
            f"percepts {t['percepts']['published']} ({t['percepts']['parse_errors']} parse errors)"
        )
        hero, play = t.get("hero") or {}, t.get("play") or {}
        if hero.get("single_hero_fraction") is not None:
            print(f"        {t['profile']}: one Hero in {hero['single_hero_fraction']:.3f} of PlayOn cycles, "
                  f"{hero['mean_players_near_ball']:.2f} players within 1 m of the ball, "
                  f"{hero.get('role_conflicts')} role conflicts")
        if play.get("attacking_third_fraction") is not None:
            print(f"        {play['kicks']} kicks, {play['shots']} shots ({play['on_target']} on target), "
                  f"the ball in its attacking third {play['attacking_third_fraction']:.0%} of PlayOn")
    faults = summary.get("faults")
    if faults and (faults["restarts"] or faults["router_restarts"] or faults["router_gaps"]):
        rec = faults["recovery_s"]
        print(f"  faults: {faults['restarts']} restarts ({faults['frozen_restarts']} frozen), "
              f"{faults['router_restarts']} router restarts, {len(faults['router_gaps'])} router gaps, "
              f"recovery median {rec['median']} s max {rec['max']} s of game time")
    cpu = summary.get("cpu") or {}
    if cpu.get("per_agent_cycle_ms"):
        print(f"  cpu: {cpu['per_agent_cycle_ms']['mean']:.2f} ms per agent and cycle (max "
              f"{cpu['per_agent_cycle_ms']['max']:.2f}), {cpu['total_cores']:.2f} cores busy on average")
    print(f"  summary: {summary['run_dir']}/summary.json")
