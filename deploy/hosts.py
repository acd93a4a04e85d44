"""Several hosts: which processes run where, each host's router, and how the routers connect.

The TOML's ``[[hosts]]`` array, one table per host::

    [[hosts]]
    name = "pc1"
    listen = "tcp/10.0.0.1:7447"        # this host's router
    services = ["simulator", "deploy", "Apollo3D/channel_emulator", "Apollo3D/observer"]
    agents = [{ team = "Apollo3D" }]     # every player of the team
    [[hosts]]
    name = "pc2"
    listen = "tcp/10.0.0.2:7447"
    connect = ["tcp/10.0.0.1:7447"]      # the other routers (one side of each link is enough)
    services = ["Opponent/channel_emulator", "Opponent/observer"]
    agents = [{ team = "Opponent", unums = [1, 2, 3] }, { team = "Opponent", unums = [4, 5] }]

Every agent, every team service (``<team>/channel_emulator``,
``<team>/observer``) and, with the embedded server, ``simulator`` runs on
exactly one host; ``deploy`` names the host whose deploy reports the game
(default: the simulator's host). Each process is a client of its own
host's router; the routers link the hosts. The embedded server listens on
its host's router address (the IP of ``listen``) on ``server_port`` /
``monitor_port``, so that every host's agents can reach it.

``apollo3d game --config X --host pc2`` runs pc2's share (on pc2); without
``--host`` one deploy runs every host's share here (their routers on their
own addresses: 127.0.0.x works on any Linux machine).
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass, field
from typing import Any, Mapping

from shared import keys
from shared.config import ConfigError, load

__all__ = [
    "AgentPlacement",
    "HostPlan",
    "Placement",
    "load_hosts",
    "endpoint_address",
    "validate_hosts",
    "single_host",
    "process_of_alive_key",
]

TEAM_SERVICES = ("channel_emulator", "observer")
GAME_PLACEABLE = ("simulator", "deploy")


@dataclass
class AgentPlacement:
    """Players of one team on one host; ``unums`` empty: all of them."""

    team: str
    unums: list[int] = field(default_factory=list)


@dataclass
class HostPlan:
    name: str
    #: this host's router endpoint, e.g. tcp/10.0.0.1:7447 (its IP is the host's address)
    listen: str
    #: other hosts' router endpoints this router connects to
    connect: list[str] = field(default_factory=list)
    agents: list[AgentPlacement] = field(default_factory=list)
    #: "simulator", "deploy", "<team>/channel_emulator", "<team>/observer"
    services: list[str] = field(default_factory=list)
    #: the embedded server's ports, when it runs here
    server_port: int = 3100
    monitor_port: int = 3200

    def __post_init__(self) -> None:
        keys.check_team_name(self.name)  # a host name is a process-name and log-file prefix
        endpoint_address(self.listen)
        for e in self.connect:
            endpoint_address(e)
        for s in self.services:
            if s in GAME_PLACEABLE:
                continue
            team, _, svc = s.partition("/")
            if svc not in TEAM_SERVICES:
                raise ConfigError(
                    f"host {self.name}: unknown service {s!r} (simulator, deploy, <team>/channel_emulator, "
                    "<team>/observer)"
                )
            keys.check_team_name(team)

    @property
    def address(self) -> str:
        """The IP address of this host's router (and of the embedded server when it runs here)."""
        return endpoint_address(self.listen)[0]


def endpoint_address(endpoint: str) -> tuple[str, int]:
    """(ip, port) of a ``tcp/<ip>:<port>`` endpoint; ConfigError for anything else."""
    proto, _, rest = endpoint.partition("/")
    host, _, port = rest.rpartition(":")
    try:
        if proto != "tcp" or not port.isdigit() or not 0 < int(port) < 65536:
            raise ValueError
        ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        raise ConfigError(f"router endpoint {endpoint!r} must look like tcp/<ip address>:<port>") from None
    return host, int(port)


def load_hosts(values: list[Mapping[str, Any]] | None) -> list[HostPlan]:
    """The ``[[hosts]]`` tables as :class:`HostPlan` objects (types checked)."""
    out = []
    for i, v in enumerate(values or []):
        if not isinstance(v, Mapping):
            raise ConfigError(f"hosts[{i}]: expected a table")
        out.append(load(HostPlan, v, prefix=f"hosts[{i}]."))
    return out


@dataclass(frozen=True)
class Placement:
    """Which host runs each process of a game (``validate_hosts`` builds it)."""

    hosts: tuple[HostPlan, ...]
    #: (team, unum) -> host name
    agents: dict[tuple[str, int], str]
    #: "simulator", "deploy", "<team>/<service>" -> host name
    services: dict[str, str]

    def host(self, name: str) -> HostPlan:
        for h in self.hosts:
            if h.name == name:
                return h
        raise ConfigError(f"no host {name!r}; hosts: {', '.join(h.name for h in self.hosts)}")

    def host_of(self, team: str | None, unum: int | None, service: str) -> HostPlan:
        """The host of a process: an agent's, a team service's or a game-level service's."""
        if team is not None and unum is not None:
            return self.host(self.agents[(team, unum)])
        if team is not None:
            return self.host(self.services[f"{team}/{service}"])
        # A game-level service not placed by name (the rcssservermj monitor) runs with the server, or the deploy.
        return self.host(self.services.get(service) or self.services.get("simulator") or self.services["deploy"])

    @property
    def deploy_host(self) -> HostPlan:
        return self.host(self.services["deploy"])

    @property
    def server_host(self) -> HostPlan | None:
        name = self.services.get("simulator")
        return self.host(name) if name else None


def validate_hosts(hosts: list[HostPlan], teams: list[tuple[str, int]], embedded: bool) -> Placement:
    """Check that every process of the game is placed exactly once; ``teams``: (name, players).

    Raises ConfigError naming what is unplaced, placed twice, or unknown.
    """
    if not hosts:
        raise ConfigError("hosts: at least one host is needed")
    names = [h.name for h in hosts]
    if len(set(names)) != len(names):
        raise ConfigError(f"hosts: two hosts share a name ({', '.join(names)})")
    listens = [h.listen for h in hosts]
    if len(set(listens)) != len(listens):
        raise ConfigError("hosts: two hosts' routers listen on the same endpoint")
    known_listens = set(listens)
    for h in hosts:
        for e in h.connect:
            if e not in known_listens:
                raise ConfigError(f"host {h.name}: connect {e!r} is no host's listen endpoint")
            if e == h.listen:
                raise ConfigError(f"host {h.name}: its router cannot connect to itself")
    players = dict(teams)
    agents: dict[tuple[str, int], str] = {}
    for h in hosts:
        for group in h.agents:
            if group.team not in players:
                raise ConfigError(f"host {h.name}: no team {group.team!r} in the game ({', '.join(players)})")
            unums = group.unums or list(range(1, players[group.team] + 1))
            for u in unums:
                if not 1 <= u <= players[group.team]:
                    raise ConfigError(f"host {h.name}: team {group.team} has no player {u}")
                if (group.team, u) in agents:
                    raise ConfigError(
                        f"agent {group.team} {u} is placed on both {agents[(group.team, u)]} and {h.name}"
                    )
                agents[(group.team, u)] = h.name
    missing = [f"{t} {u}" for t, n in teams for u in range(1, n + 1) if (t, u) not in agents]
    if missing:
        raise ConfigError(f"hosts: no host runs agent(s) {', '.join(missing[:6])}")
    services: dict[str, str] = {}
    for h in hosts:
        for s in h.services:
            if s in services:
                raise ConfigError(f"service {s} is placed on both {services[s]} and {h.name}")
            team = s.partition("/")[0]
            if s not in GAME_PLACEABLE and team not in players:
                raise ConfigError(f"host {h.name}: service {s!r} names no team of the game")
            services[s] = h.name
    needed = [f"{t}/{svc}" for t, _ in teams for svc in TEAM_SERVICES] + (["simulator"] if embedded else [])
    missing = [s for s in needed if s not in services]
    if missing:
        raise ConfigError(f"hosts: no host runs {', '.join(missing)}")
    if "simulator" in services and not embedded:
        raise ConfigError("hosts: 'simulator' is placed but the game uses an external server")
    if "deploy" not in services:
        services["deploy"] = services.get("simulator", hosts[0].name)
    return Placement(tuple(hosts), agents, services)


def single_host(teams: list[tuple[str, int]], listen: str, embedded: bool) -> Placement:
    """Every process of the game on one host (the default deploy), its router on ``listen``."""
    host = HostPlan(
        "local",
        listen,
        agents=[AgentPlacement(t) for t, _ in teams],
        services=(["simulator"] if embedded else []) + ["deploy"] + [f"{t}/{s}" for t, _ in teams for s in TEAM_SERVICES],
    )
    return validate_hosts([host], teams, embedded)


def process_of_alive_key(key: str) -> tuple[str | None, int | None, str]:
    """(team, unum, service) of the process that declares liveliness token ``key``."""
    parts = key.split("/")
    if len(parts) == 4 and parts[:3] == [keys.ROOT, "game", "alive"]:
        return None, None, parts[3]
    if len(parts) == 5 and parts[0] == keys.ROOT and parts[2:4] == ["team", "alive"]:
        return parts[1], None, parts[4]
    unum = keys.agent_unum(key)
    if len(parts) == 6 and unum is not None and parts[4] == "alive":
        return parts[1], unum, parts[5]
    raise ValueError(f"{key!r} is not a service's liveliness key")
