"""Zenoh's own access control for a game: one principal per process role, rules generated from the plan.

Every process authenticates to its host's router with Zenoh ``usrpwd``
(``zenoh.user`` + ``zenoh.password_file``); the router holds the dictionary
of every principal and an ``access_control`` block with
``default_permission: "deny"``. What each principal may do is a
:class:`Grant` — four sets of key expressions:

``publishes``
    keys it puts on: ``put`` ingress (client -> router). It also gets
    ``declare_subscriber`` egress for those keys *and for every other
    principal's subscription selector that intersects them*: a Zenoh client
    only sends a put when it knows of a matching subscriber, and the router
    checks a forwarded subscription by inclusion of the subscriber's own
    selector (``.../say/*`` is not included in ``.../say/3``). Measured with
    eclipse-zenoh 1.10: without it the agent's say never left its process.
    This reveals which selectors are subscribed, never any data.
``subscribes``
    selectors it subscribes to: ``declare_subscriber`` ingress, ``put``
    egress (router -> client).
``tokens``
    liveliness tokens it declares: ``liveliness_token`` ingress.
``watches``
    liveliness selectors it follows: ``declare_liveliness_subscriber``
    ingress, ``liveliness_token`` egress (history included: no
    ``liveliness_query`` is needed, measured).
``queries`` / ``answers``
    selectors it sends Zenoh queries on (``query`` ingress, ``reply``
    egress, ``declare_queryable`` egress) / keys it declares queryables on
    (``declare_queryable`` ingress, ``query`` egress, ``reply`` ingress):
    an agent's warm restart asks its own ``pose_last``.

Principals (the usernames):

* ``<team>-<unum>``: one agent, whether its four services share a process
  or not. Its own subtree ``apollo3d/<team>/agent/<unum>/**`` (read and
  write), its own ``say`` (write, and read: agent_io carries it to a real
  server), its own ``hear`` (read), its ground-truth key
  ``game/truth/agent/<team>/<unum>`` (write only: agent_io reports what
  the rcssservermj server says, never reads it). Against a server that is
  not ours, agent_io also writes its own ``hear``/``rejected`` (the
  server carries the channel) and one agent (the first of the first team)
  the game clock.
* ``<team>-channel``: the team's channel emulator. It stands in for the
  server's say/hear, so it has what the server has: every ``say`` of its
  team (read), every ``hear``/``rejected`` (write; read in shadow mode),
  its team's ``game/channel/<team>/said`` (write) and the opponent's
  (read), the clock, the game truth (``game/truth``: the speakers' and
  listeners' positions for the range rule, as the real server knows
  them), and the team's agent_io liveliness tokens (who listens).
* ``<team>-observer``: reads the team's ``hear`` keys and the clock,
  writes ``team/observer``; it may not put on the channel.
* one per game-level service (``simulator``, ``mujoco_monitor``): the
  clock and the truth (``game/truth`` and ``game/truth/**``, write), the
  agents' truth reports and the trainer commands (read).
* ``deploy``: the deploy and evaluation tools: read everything
  (``apollo3d/**``, liveliness included), write only the trainer key.
* ``router``: other hosts' routers; everything (the rules are enforced at
  the router each process is a client of). A router authenticates to the
  routers it connects to as ``router``, but Zenoh's usrpwd is one-way: on
  the connecting side the link carries no username. So the router subject
  is matched by Zenoh ID instead: the deploy draws one random ID per router
  endpoint (``router_zids`` in the access file, as private as the
  passwords) and every router of the game runs with its own.

Every service also writes its own status key and declares its own
liveliness token under its scope (agent, team or game).

Files (``secrets_dir``, mode 0700; every file 0600): ``<principal>.password``,
``usrpwd.txt`` (the router's ``user:password`` dictionary) and
``access.json`` (what ``apollo3d router --access`` reads: the dictionary's
path, the router's own credentials and the ``access_control`` block).
Passwords come from :mod:`secrets` and never appear on a command line or
in a log: processes get ``--set zenoh.user=<name>`` and
``--set zenoh.password_file=<path>``.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable

from shared import keys
from shared.config import ConfigError

if TYPE_CHECKING:  # pragma: no cover
    from deploy.game import GamePlan

__all__ = [
    "Grant",
    "AccessFiles",
    "GAME_SERVICES",
    "DEPLOY",
    "ROUTER",
    "principal_of",
    "game_grants",
    "acl_block",
    "ensure_access",
    "load_access",
    "router_auth",
]

#: the game-level services (one principal each): the embedded server and the rcssservermj monitor
GAME_SERVICES = ("simulator", "mujoco_monitor")
DEPLOY = "deploy"
ROUTER = "router"
#: bytes of randomness per password (URL-safe base64: never ':' nor a newline)
PASSWORD_BYTES = 24

_ALL = f"{keys.ROOT}/**"


@dataclass(frozen=True)
class Grant:
    """What one principal (a Zenoh username) may do; every entry is a key expression."""

    principal: str
    publishes: tuple[str, ...] = ()
    subscribes: tuple[str, ...] = ()
    tokens: tuple[str, ...] = ()
    watches: tuple[str, ...] = ()
    queries: tuple[str, ...] = ()
    answers: tuple[str, ...] = ()


def principal_of(team: str | None, unum: int | None, service: str) -> str:
    """The username of a process: ``<team>-<unum>`` (an agent), ``<team>-channel`` /
    ``<team>-observer`` (team services) or the game-level service's name."""
    if team is None:
        if service not in GAME_SERVICES:
            raise ConfigError(f"no access-control principal for game-level service {service!r}")
        return service
    keys.check_team_name(team)
    if unum is not None:
        return f"{team}-{unum}"
    if service == "channel_emulator":
        return f"{team}-channel"
    if service == "observer":
        return f"{team}-observer"
    raise ConfigError(f"no access-control principal for team service {service!r}")


def _agent_grant(team: str, unum: int, server_carries_channel: bool, publishes_clock: bool) -> Grant:
    own = keys.agent_subtree(team, unum)
    publishes = [own, keys.say(team, unum), keys.agent_truth(team, unum)]
    if server_carries_channel:
        publishes += [keys.hear(team, unum), keys.rejected(team, unum)]
    if publishes_clock:
        publishes.append(keys.CLOCK)
    return Grant(
        principal_of(team, unum, "agent_io"),
        publishes=tuple(publishes),
        subscribes=(own, keys.say(team, unum), keys.hear(team, unum)),
        tokens=(f"{keys.agent_root(team, unum)}/alive/*",),
        queries=(own,),
        answers=(own,),
    )


def _channel_grant(team: str, opponent: str | None) -> Grant:
    subscribes = [keys.say_all(team), keys.hear_all(team), keys.CLOCK, keys.TRUTH]
    if opponent:
        subscribes.append(keys.channel_said(opponent))
    return Grant(
        principal_of(team, None, "channel_emulator"),
        publishes=(
            keys.hear_all(team),
            f"{keys.channel_root(team)}/rejected/*",
            keys.channel_said(team),
            keys.team_status(team, "channel_emulator"),
        ),
        subscribes=tuple(subscribes),
        tokens=(keys.team_alive(team, "channel_emulator"),),
        watches=(keys.agent_alive_all(team, "agent_io"),),
    )


def _observer_grant(team: str) -> Grant:
    return Grant(
        principal_of(team, None, "observer"),
        publishes=(keys.observer_view(team), keys.team_status(team, "observer")),
        subscribes=(keys.hear_all(team), keys.CLOCK),
        tokens=(keys.team_alive(team, "observer"),),
    )


def _game_grant(service: str) -> Grant:
    # The server's side: it makes the clock and the truth, takes the agents' truth reports
    # (rcssservermj) and the deploy's trainer commands.
    return Grant(
        principal_of(None, None, service),
        publishes=(keys.CLOCK, keys.TRUTH, f"{keys.TRUTH}/**", keys.game_status(service)),
        subscribes=(keys.AGENT_TRUTH_ALL, keys.TRAINER),
        tokens=(keys.game_alive(service),),
    )


def game_grants(plan: "GamePlan") -> list[Grant]:
    """Every principal's grant for ``plan`` (deploy and router included)."""
    # With the embedded server the channel emulator carries say/hear; any other server carries them itself.
    embedded = plan.embedded
    names = [t.name for t in plan.teams]
    if "game" in names:
        raise ConfigError("a team may not be called 'game': its keys would be the game-level keys")
    grants: list[Grant] = []
    for index, team in enumerate(plan.teams):
        others = [n for n in names if n != team.name]
        for unum in range(1, team.players + 1):
            # The same condition as process_specs: against a server that is not ours one agent publishes the clock.
            clock = not embedded and index == 0 and unum == 1
            grants.append(_agent_grant(team.name, unum, server_carries_channel=not embedded, publishes_clock=clock))
        grants.append(_channel_grant(team.name, others[0] if others else None))
        grants.append(_observer_grant(team.name))
    grants += [_game_grant(s) for s in GAME_SERVICES]
    grants.append(Grant(DEPLOY, publishes=(keys.TRAINER,), subscribes=(_ALL,), watches=(_ALL,)))
    principals = [g.principal for g in grants] + [ROUTER]
    if len(set(principals)) != len(principals):
        raise ConfigError(f"two processes would share an access-control name: {sorted(principals)}")
    return grants


def _intersects(a: str, b: str) -> bool:
    import zenoh

    return zenoh.KeyExpr(a).intersects(zenoh.KeyExpr(b))


def _rule(rule_id: str, flow: str, messages: list[str], key_exprs: Iterable[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": [flow],
        "messages": messages,
        "key_exprs": sorted(set(key_exprs)),
    }


def acl_block(grants: list[Grant], router_zids: Iterable[str] = ()) -> dict[str, Any]:
    """Zenoh 1.x's ``access_control`` block for ``grants``: default deny, one subject per principal.

    ``router_zids``: the Zenoh IDs of the game's routers (their links may carry everything).
    """
    selectors = {s for g in grants for s in g.subscribes}
    rules: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    for g in grants:
        p = g.principal
        ids: list[str] = []

        def add(kind: str, flow: str, messages: list[str], key_exprs: Iterable[str]) -> None:
            key_exprs = list(key_exprs)
            if key_exprs:
                rules.append(_rule(f"{p}:{kind}", flow, messages, key_exprs))
                ids.append(f"{p}:{kind}")

        add("put", "ingress", ["put"], g.publishes)
        # See the module docstring: a publisher must learn of the subscriptions that match its keys.
        seen = set(g.publishes) | {s for s in selectors for k in g.publishes if _intersects(s, k)}
        add("see-subscribers", "egress", ["declare_subscriber"], seen)
        add("subscribe", "ingress", ["declare_subscriber"], g.subscribes)
        add("receive", "egress", ["put"], g.subscribes)
        add("token", "ingress", ["liveliness_token"], g.tokens)
        add("watch", "ingress", ["declare_liveliness_subscriber"], g.watches)
        add("see-tokens", "egress", ["liveliness_token"], g.watches)
        add("query", "ingress", ["query"], g.queries)
        add("replies", "egress", ["reply", "declare_queryable"], g.queries)
        add("queryable", "ingress", ["declare_queryable", "reply"], g.answers)
        add("queried", "egress", ["query"], g.answers)
        subjects.append({"id": p, "usernames": [p]})
        policies.append({"id": p, "subjects": [p], "rules": ids})
    everything = ["put", "delete", "declare_subscriber", "liveliness_token", "declare_liveliness_subscriber",
                  "liveliness_query", "query", "declare_queryable", "reply"]
    for flow in ("ingress", "egress"):
        rules.append(_rule(f"{ROUTER}:{flow}", flow, everything, ["**"]))
    zids = sorted(router_zids)
    subjects.append({"id": ROUTER, "zids": zids} if zids else {"id": ROUTER, "usernames": [ROUTER]})
    policies.append({"id": ROUTER, "subjects": [ROUTER], "rules": [f"{ROUTER}:ingress", f"{ROUTER}:egress"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


@dataclass
class AccessFiles:
    """Where a game's credentials and rules are (every path absolute)."""

    secrets_dir: Path
    principals: list[str] = field(default_factory=list)

    @property
    def access_file(self) -> Path:
        return self.secrets_dir / "access.json"

    @property
    def dictionary_file(self) -> Path:
        return self.secrets_dir / "usrpwd.txt"

    def password_file(self, principal: str) -> Path:
        if principal not in self.principals:
            raise ConfigError(f"no credentials for {principal!r} in {self.secrets_dir}")
        return self.secrets_dir / f"{principal}.password"

    def zenoh_sets(self, principal: str) -> list[str]:
        """The ``--set`` arguments that give a process ``principal``'s credentials (no secret in them)."""
        return ["--set", f"zenoh.user={principal}", "--set", f"zenoh.password_file={self.password_file(principal)}"]


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(text)


def ensure_access(plan: "GamePlan", secrets_dir: str | Path, routers: Iterable[str] = ()) -> AccessFiles:
    """The credentials and rules for ``plan`` in ``secrets_dir``: generated once, then reused.

    Several hosts' deploys of one game share the directory (copied, or on a
    shared file system), so an existing one is loaded, not replaced; two
    deploys generating at once cannot mix their files (the directory is
    written aside and renamed into place). ``routers``: the endpoints the
    game's routers listen on (each gets its Zenoh ID).
    """
    target = Path(secrets_dir).resolve()
    grants = game_grants(plan)
    wanted = [g.principal for g in grants] + [ROUTER]
    if not target.exists():
        target.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=".secrets-", dir=target.parent))  # mode 0700
        try:
            passwords = {p: secrets.token_urlsafe(PASSWORD_BYTES) for p in wanted}
            # 128 random bits with the top one set: Zenoh refuses an ID written with a leading 0.
            router_zids = {endpoint: format(secrets.randbits(128) | 1 << 127, "032x") for endpoint in routers}
            for p, pw in passwords.items():
                _write_private(staging / f"{p}.password", pw + "\n")
            _write_private(staging / "usrpwd.txt", "".join(f"{p}:{pw}\n" for p, pw in passwords.items()))
            access = {
                "dictionary_file": str(target / "usrpwd.txt"),
                "router_user": ROUTER,
                "router_password_file": str(target / f"{ROUTER}.password"),
                "router_zids": router_zids,
                "access_control": acl_block(grants, router_zids.values()),
            }
            _write_private(staging / "access.json", json.dumps(access, indent=1))
            try:
                os.rename(staging, target)
            except OSError:  # another host's deploy was first: use its files
                pass
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    files = AccessFiles(target, wanted)
    have = load_access(files.access_file)
    known = {s["id"] for s in have["access_control"]["subjects"]}
    missing = sorted(set(wanted) - known) + sorted(set(routers) - set(have.get("router_zids", {})))
    if missing:
        raise ConfigError(
            f"{files.access_file} was made for another game: no rules for {', '.join(missing[:5])}; "
            "remove the directory to generate new credentials"
        )
    return files


def load_access(path: str | Path) -> dict[str, Any]:
    """An access file written by :func:`ensure_access`; ConfigError when unreadable or not private."""
    path = Path(path)
    try:
        mode = path.stat().st_mode & 0o777
        data = json.loads(path.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read access file {path}: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"access file {path} is not JSON: {exc}") from None
    if mode & 0o077:
        raise ConfigError(f"access file {path} is readable by others (mode {mode:o}); it must be 0600")
    for name in ("dictionary_file", "router_user", "router_password_file", "access_control"):
        if name not in data:
            raise ConfigError(f"access file {path} has no {name!r}")
    return data


def router_auth(access: dict[str, Any], listen: Iterable[str] = ()) -> dict[str, Any]:
    """The router-side Zenoh config entries (JSON paths -> values) of an access file.

    The router listening on an endpoint of ``router_zids`` gets that Zenoh
    ID (so the other routers' rules know it); another one keeps a random ID
    and can serve clients but not link to the game's other routers.
    """
    password = Path(access["router_password_file"]).read_text().strip()
    known = access.get("router_zids", {})
    zid = next((known[e] for e in listen if e in known), None)
    out: dict[str, Any] = {"id": zid} if zid else {}
    return out | {
        "transport/auth/usrpwd": {
            "user": access["router_user"],
            "password": password,
            "dictionary_file": access["dictionary_file"],
        },
        "access_control": access["access_control"],
    }
