"""``apollo3d``: the one command line of the project.

Subcommands: ``game`` (a full game on the embedded server), ``server`` (the
embedded server alone), ``team`` (one team against a server someone else
started), ``service <name>`` (one service, or ``agent`` for all of one agent
in one process), ``router`` (a Zenoh router), ``bench <name>``, ``replay``, ``experiment hero``
(seeded games of the coordinator's profiles), ``chaos`` (a game with seeded kills, next to one
without) and ``soak`` (a long game's memory and lag).
"""

from __future__ import annotations

import argparse
import asyncio
import importlib
import signal
import sys
from typing import Any

from shared.config import ConfigError, ZenohSettings, apply_overrides, load, load_toml

BENCHES = {
    "parser": "bench.parser",
    "channel": "bench.channel",
    "channel_codec": "bench.channel_codec",
    "localization": "bench.localization",
    "tracking": "bench.tracking",
    "hero": "bench.hero",
    "hero_replay": "bench.hero_replay",
    "shootout": "bench.shootout",
    "scenarios": "bench.scenarios",
    "agent": "bench.agent",
    "walk": "bench.walk",
}


def _zenoh_overrides(sets: list[str]) -> tuple[list[str], list[str]]:
    """``--set`` values split into the ``zenoh.*`` ones (without the prefix) and the others."""
    ours = [s.split(".", 1)[1] for s in sets if s.startswith("zenoh.")]
    return ours, [s for s in sets if not s.startswith("zenoh.")]


def _zenoh_settings(
    args: argparse.Namespace, file_values: dict[str, Any], standalone_ok: bool = False
) -> ZenohSettings:
    values = dict(file_values.get("zenoh", {}))
    if getattr(args, "router", None):
        values["connect"] = [args.router]
    elif standalone_ok and not values:
        # No router named: run as an isolated peer (scouting is off), e.g. a server on its own.
        values = {"mode": "peer", "connect": []}
    # zenoh.user / zenoh.password_file: the deploy's credentials (a file path, never the secret itself)
    apply_overrides(values, _zenoh_overrides(getattr(args, "set", []) or [])[0])
    return load(ZenohSettings, values, prefix="zenoh.")


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="TOML file with [zenoh], [services.<name>] ... tables")
    p.add_argument("--router", help="Zenoh router endpoint to connect to, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override one setting (repeatable)")
    p.add_argument("--log-level", default="info")


def cmd_service(args: argparse.Namespace) -> int:
    from deploy.registry import AGENT_SERVICES, SERVICES, build
    from shared.service import run_services, setup_logging

    setup_logging(args.log_level)
    file_values = load_toml(args.config) if args.config else {}
    zsettings = _zenoh_settings(args, file_values)
    section = file_values.get("services", {})
    service_sets = _zenoh_overrides(args.set)[1]
    names = list(AGENT_SERVICES) if args.name == "agent" else [args.name]
    if args.name != "agent" and args.name not in SERVICES:
        raise ConfigError(f"unknown service {args.name!r}; known: agent, {', '.join(SERVICES)}")
    services = []
    for name in names:
        values = dict(section.get(name, {}))
        scope = SERVICES[name].scope
        if scope in ("agent", "team") and args.team:
            values["team"] = args.team
        if scope == "agent" and args.unum:
            values["unum"] = args.unum
        if args.name == "agent":
            overrides = [s.split(".", 1)[1] for s in service_sets if s.startswith(name + ".")]
        else:
            overrides = service_sets
        apply_overrides(values, overrides)
        services.append(build(name, values))
    asyncio.run(run_services(services, zsettings))
    return 0


def cmd_router(args: argparse.Namespace) -> int:
    from deploy.router import run_router
    from shared.service import setup_logging

    setup_logging(args.log_level)
    asyncio.run(run_router(args.listen, args.connect, args.access))
    return 0


def cmd_server(args: argparse.Namespace) -> int:
    from services.simulator.server import SimulatorService, SimulatorSettings
    from shared.service import run_services, setup_logging

    setup_logging(args.log_level)
    file_values = load_toml(args.config) if args.config else {}
    values = dict(file_values.get("simulator", {}))
    values.update({"agent_port": args.port, "monitor_port": args.monitor_port, "seed": args.seed})
    if args.fast:
        values["mode"] = "fast"
    apply_overrides(values, _zenoh_overrides(args.set)[1])
    settings = load(SimulatorSettings, values, prefix="simulator.")
    asyncio.run(run_services([SimulatorService(settings)], _zenoh_settings(args, file_values, standalone_ok=True)))
    return 0


def _plan_from_args(args: argparse.Namespace, teams) -> "Any":
    from deploy.game import GamePlan, TeamPlan
    from deploy.hosts import load_hosts

    file_values = load_toml(args.config) if args.config else {}
    game = dict(file_values.get("game", {}))
    plan_values: dict[str, Any] = {
        "seconds": args.seconds if args.seconds is not None else game.get("seconds", 60.0),
        "fast": args.fast or bool(game.get("fast", False)),
        "seed": args.seed if args.seed is not None else game.get("seed", 0),
        "layout": args.layout or game.get("layout", "process-per-agent"),
        "run_dir": args.run_dir or "",
        "json_output": args.json,
        "service_settings": file_values.get("services", {}),
        "simulator_settings": file_values.get("simulator", {}),
        "access_control": bool(game.get("access_control", True)) and not args.no_access_control,
        "secrets_dir": game.get("secrets_dir", ""),
        "hosts": load_hosts(file_values.get("hosts")),
        "host": args.host or "",
        "hero_trace": getattr(args, "hero_trace", None) or game.get("hero_trace", ""),
    }
    plan_values["teams"] = [TeamPlan(**t) for t in teams]
    if getattr(args, "server", None):
        plan_values["server_url"] = args.server
    plan_values["server"] = getattr(args, "server_kind", None) or game.get("server", "embedded")
    if "roll_ball_every_s" in game:
        plan_values["roll_ball_every_s"] = float(game["roll_ball_every_s"])
    if getattr(args, "monitor_port", None):
        plan_values["monitor_port"] = args.monitor_port
    return GamePlan(**plan_values)


def tactic_overrides(overrides: list[str], what: str = "--tactic") -> dict[str, Any]:
    """``["formation.forward_lead_m=3.5", ...]`` -> a team's coordinator settings ``{"tactics": {...}}``.

    Checked here against :class:`~services.coordinator.tactics.TacticsParams`
    (ConfigError naming the key), so that a typo stops the deploy before any
    agent starts instead of every coordinator failing to.
    """
    from services.coordinator.tactics import TacticsParams

    if not overrides:
        return {}
    values = apply_overrides({}, [f"tactics.{o}" for o in overrides])
    try:
        load(TacticsParams, values["tactics"], prefix="tactics.")
    except ConfigError as exc:
        raise ConfigError(f"{what}: {exc}") from None
    return values


def cmd_game(args: argparse.Namespace) -> int:
    from deploy.game import print_summary, run_game
    from shared.service import setup_logging

    setup_logging("warning")
    teams = [
        {"name": args.team, "side": "left", "players": args.players, "profile": args.profile,
         "coordinator": tactic_overrides(args.tactic)},
        {"name": args.opponent, "side": "right", "players": args.players, "profile": args.opponent_profile,
         "coordinator": tactic_overrides(args.opponent_tactic, "--opponent-tactic")},
    ]
    plan = _plan_from_args(args, teams)
    summary = asyncio.run(run_game(plan))
    print_summary(summary, args.json)
    return 130 if summary.get("interrupted") else 0


def cmd_team(args: argparse.Namespace) -> int:
    from deploy.game import print_summary, run_game
    from shared.service import setup_logging

    setup_logging("warning")
    plan = _plan_from_args(args, [{"name": args.team, "side": "left", "players": args.players, "profile": args.profile,
                                   "coordinator": tactic_overrides(args.tactic)}])
    summary = asyncio.run(run_game(plan))
    print_summary(summary, args.json)
    return 130 if summary.get("interrupted") else 0


def cmd_bench(args: argparse.Namespace, rest: list[str]) -> int:
    if args.name not in BENCHES:
        raise ConfigError(f"unknown benchmark {args.name!r}; known: {', '.join(BENCHES)}")
    try:
        module = importlib.import_module(BENCHES[args.name])
    except ModuleNotFoundError as exc:
        raise ConfigError(f"benchmark {args.name!r} is not available in this build ({exc})") from None
    module.run(rest)
    return 0


def cmd_replay(args: argparse.Namespace, rest: list[str]) -> int:
    modules = {"localization": "services.localizer.replay", "tracking": "services.tracker.replay"}
    try:
        module = importlib.import_module(modules[args.what])
    except ModuleNotFoundError as exc:
        raise ConfigError(f"replay {args.what!r} is not available in this build ({exc})") from None
    return int(module.main(rest) or 0)


def cmd_chaos(args: argparse.Namespace, rest: list[str]) -> int:
    from deploy.chaos import main as chaos_main

    return int(chaos_main(rest) or 0)


def cmd_soak(args: argparse.Namespace, rest: list[str]) -> int:
    from deploy.soak import main as soak_main

    return int(soak_main(rest) or 0)


def cmd_experiment(args: argparse.Namespace, rest: list[str]) -> int:
    from deploy.experiment import main as experiment_main

    return int(experiment_main([args.which, *rest]) or 0)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="apollo3d", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    def game_args(p: argparse.ArgumentParser) -> None:
        p.add_argument("--seconds", type=float, default=None, help="simulated seconds to play (default 60)")
        p.add_argument("--fast", action="store_true", help="run as fast as the agents answer instead of real time")
        p.add_argument("--seed", type=int, default=None, help="seed of every random source (default 0)")
        p.add_argument("--players", type=int, default=11, help="players per team (default 11)")
        p.add_argument("--team", default="Apollo3D", help="our team's name")
        p.add_argument("--layout", choices=["process-per-service", "process-per-agent"], default=None)
        p.add_argument("--run-dir", help="where logs and summary.json go (default runs/<time>-seed<seed>)")
        p.add_argument("--json", action="store_true", help="print the summary as JSON on the last line of stdout")
        p.add_argument("--config", help="TOML file with [game], [simulator], [services.<name>] tables")
        p.add_argument("--profile", default="voting", choices=["voting", "nearest", "no-comm", "skeleton"],
                       help="our coordinator's profile (default voting: the paper's Hero vote)")
        p.add_argument("--tactic", action="append", default=[], metavar="KEY=VALUE",
                       help="one of our coordinators' tactic parameters (TacticsParams), e.g. "
                            "formation.forward_lead_m=3.5 or hero.pass_max_m=0 (repeatable)")
        p.add_argument("--no-access-control", action="store_true",
                       help="no Zenoh authentication nor access-control rules (they are on by default)")
        p.add_argument("--host", help="run only this [[hosts]] entry's share of the game (the TOML's hosts)")
        p.add_argument("--hero-trace", metavar="FILE",
                       help="write the Hero trace (a JSON line per PlayOn cycle and side: the ball, every player, "
                            "the acting Heroes, whom the team elected; and the agents' pose and ball estimates) to "
                            "FILE, relative to the run directory; apollo3d bench hero --rescore FILE scores it again")

    p = sub.add_parser("game", help="a full game on the embedded server (or rcssservermj), with its report")
    game_args(p)
    p.add_argument("--server", dest="server_kind", choices=["embedded", "rcssservermj"], default=None,
                   help="the server to start: embedded (default; SimSpark protocol) or rcssservermj "
                        "(the league's MuJoCo server, pip install rcsssmj)")
    p.add_argument("--opponent", default="Opponent", help="the other team's name (same code)")
    p.add_argument("--opponent-profile", default="voting", choices=["voting", "nearest", "no-comm", "skeleton"])
    p.add_argument("--opponent-tactic", action="append", default=[], metavar="KEY=VALUE",
                   help="the same for the other team's coordinators (repeatable)")
    p.set_defaults(func=cmd_game)

    p = sub.add_parser("team", help="one team against a server someone else started")
    game_args(p)
    p.add_argument("--server", required=True,
                   help="server URL: simspark://HOST:PORT (rcssserver3d, 3100) or mujoco://HOST:PORT (rcssservermj, 60000)")
    p.add_argument("--monitor-port", type=int, default=None,
                   help="rcssservermj's monitor port for the ground truth (default: the agent port + 1)")
    p.set_defaults(func=cmd_team)

    p = sub.add_parser("server", help="the embedded SimSpark-compatible server")
    _add_common(p)
    p.add_argument("--port", type=int, default=3100, help="agent port (default 3100)")
    p.add_argument("--monitor-port", type=int, default=3200, help="monitor/trainer port (default 3200)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--fast", action="store_true", help="advance as soon as every agent answered")
    p.set_defaults(func=cmd_server)

    p = sub.add_parser("service", help="run one service (or 'agent': all of one agent in one process)")
    p.add_argument("name", help="agent_io, localizer, tracker, coordinator, simulator, channel_emulator, observer, "
                                "or agent")
    p.add_argument("--team")
    p.add_argument("--unum", type=int)
    _add_common(p)
    p.set_defaults(func=cmd_service)

    p = sub.add_parser("router", help="a Zenoh router (one per host)")
    p.add_argument("--listen", action="append", default=None, help="endpoint to listen on (default tcp/127.0.0.1:7447)")
    p.add_argument("--connect", action="append", default=[], help="another host's router to connect to")
    p.add_argument("--access", help="access file written by the deploy (<run_dir>/secrets/access.json): "
                                    "usrpwd authentication and access-control rules")
    p.add_argument("--log-level", default="info")
    p.set_defaults(func=cmd_router)

    p = sub.add_parser("bench", help="a benchmark (prints JSON): " + ", ".join(BENCHES), add_help=False)
    p.add_argument("name")
    p.set_defaults(func=None, passthrough=cmd_bench)

    p = sub.add_parser("replay", help="run a core offline over recorded perceptions", add_help=False)
    p.add_argument("what", choices=["localization", "tracking"])
    p.set_defaults(func=None, passthrough=cmd_replay)
    p = sub.add_parser("experiment", help="seeded games of the coordinator's profiles (hero: the Hero vote)",
                       add_help=False)
    p.add_argument("which", help="hero")
    p.set_defaults(func=None, passthrough=cmd_experiment)
    p = sub.add_parser("chaos", help="a game with seeded SIGKILLs of services and the router, next to one without",
                       add_help=False)
    p.set_defaults(func=None, passthrough=cmd_chaos)
    p = sub.add_parser("soak", help="a long fast game: memory, cycle lag and dropped messages over time",
                       add_help=False)
    p.set_defaults(func=None, passthrough=cmd_soak)
    return parser


def _terminate_early(signum, _frame) -> None:
    # A SIGTERM before the event loop installs its own handlers (while importing, say): a clean exit.
    raise SystemExit(128 + signum)


def main(argv: list[str] | None = None) -> int:
    signal.signal(signal.SIGTERM, _terminate_early)
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    try:
        if getattr(args, "passthrough", None):
            if args.command == "bench" and args.name in ("-h", "--help"):
                parser.parse_args(["bench", "--help"])
            return args.passthrough(args, rest)
        if rest:
            parser.error(f"unrecognized arguments: {' '.join(rest)}")
        return args.func(args)
    except ConfigError as exc:
        print(f"apollo3d: configuration error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except Exception as exc:
        from deploy.game import GameStartError

        if isinstance(exc, GameStartError):
            print(f"apollo3d: {exc}", file=sys.stderr)
            return 1
        raise


if __name__ == "__main__":
    sys.exit(main())
