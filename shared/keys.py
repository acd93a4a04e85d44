"""Every Zenoh key expression of the project, built in one place.

Layout (``<team>`` is the team name, ``<unum>`` the player number)::

    apollo3d/<team>/agent/<unum>/percept         agent_io    -> localizer, tracker, coordinator
    apollo3d/<team>/agent/<unum>/pose            localizer   -> tracker, coordinator
    apollo3d/<team>/agent/<unum>/pose_last       coordinator answers queries: the last pose (warm restart)
    apollo3d/<team>/agent/<unum>/world           tracker     -> coordinator
    apollo3d/<team>/agent/<unum>/action          coordinator -> agent_io
    apollo3d/<team>/agent/<unum>/reports         decoded teammate messages -> tracker, coordinator
    apollo3d/<team>/agent/<unum>/eval/<what>     batched estimates for evaluation tools
    apollo3d/<team>/agent/<unum>/status/<svc>    a service's counters
    apollo3d/<team>/agent/<unum>/alive/<svc>     a service's liveliness token
    apollo3d/<team>/channel/say/<unum>           coordinator -> channel emulator (or agent_io -> server)
    apollo3d/<team>/channel/hear/<unum>          channel emulator (or server via agent_io) -> agent
    apollo3d/<team>/channel/rejected/<unum>      why a say was refused
    apollo3d/game/channel/<team>/said            a team's accepted says, for the other team's emulator
    apollo3d/<team>/team/status/<svc>            team-wide services (channel emulator, observer)
    apollo3d/<team>/team/alive/<svc>
    apollo3d/<team>/team/observer                observer -> evaluation tools (TeamAgreement)
    apollo3d/game/clock                          the server's clock and score
    apollo3d/game/truth                          ground truth: evaluation tools only
    apollo3d/game/status/<svc>, game/alive/<svc> game-level services (the simulator)

Everything of one agent is under one subtree and its own two channel keys,
so one access-control rule per agent keeps it to them.
"""

from __future__ import annotations

import re

ROOT = "apollo3d"

# A key chunk may not hold '/', and '*', '$', '?', '#' are reserved by Zenoh.
_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")


def check_team_name(team: str) -> str:
    """The team name if it is usable as a key chunk (and on the servers); ValueError otherwise."""
    if not isinstance(team, str) or not _CHUNK.match(team):
        raise ValueError(
            f"team name {team!r} must be 1-64 characters of letters, digits, '_', '.' or '-'"
        )
    return team


def _unum(unum: int) -> int:
    if not isinstance(unum, int) or isinstance(unum, bool) or not 1 <= unum <= 99:
        raise ValueError(f"player number must be an integer 1..99, got {unum!r}")
    return unum


def _svc(name: str) -> str:
    if not _CHUNK.match(name):
        raise ValueError(f"service name {name!r} is not a valid key chunk")
    return name


# --- one agent ------------------------------------------------------------------


def agent_root(team: str, unum: int) -> str:
    return f"{ROOT}/{check_team_name(team)}/agent/{_unum(unum)}"


def agent_subtree(team: str, unum: int) -> str:
    """The key expression matching everything of one agent (for access control)."""
    return f"{agent_root(team, unum)}/**"


def percept(team: str, unum: int) -> str:
    return f"{agent_root(team, unum)}/percept"


def pose(team: str, unum: int) -> str:
    return f"{agent_root(team, unum)}/pose"


def pose_last(team: str, unum: int) -> str:
    """A queryable: the agent's last published pose, for a restarted localizer to start from (issue 8)."""
    return f"{agent_root(team, unum)}/pose_last"


def world(team: str, unum: int) -> str:
    return f"{agent_root(team, unum)}/world"


def action(team: str, unum: int) -> str:
    return f"{agent_root(team, unum)}/action"


def reports(team: str, unum: int) -> str:
    return f"{agent_root(team, unum)}/reports"


def eval_log(team: str, unum: int, what: str) -> str:
    """Batched estimates (``pose``, ``ball``) of one agent, for evaluation tools."""
    return f"{agent_root(team, unum)}/eval/{_svc(what)}"


ALL_EVAL = f"{ROOT}/*/agent/*/eval/*"


def agent_status(team: str, unum: int, service: str) -> str:
    return f"{agent_root(team, unum)}/status/{_svc(service)}"


def agent_alive(team: str, unum: int, service: str) -> str:
    return f"{agent_root(team, unum)}/alive/{_svc(service)}"


def agent_alive_all(team: str, service: str) -> str:
    """The liveliness keys of one service of every agent of ``team`` (a wildcard)."""
    return f"{ROOT}/{check_team_name(team)}/agent/*/alive/{_svc(service)}"


def agent_unum(key: str) -> int | None:
    """The player number in a key under ``apollo3d/<team>/agent/<unum>/...``; None for any other key."""
    parts = key.split("/")
    if len(parts) < 4 or parts[0] != ROOT or parts[2] != "agent" or not parts[3].isdigit():
        return None
    unum = int(parts[3])
    return unum if 1 <= unum <= 99 else None


# --- the team channel -------------------------------------------------------------


def channel_root(team: str) -> str:
    return f"{ROOT}/{check_team_name(team)}/channel"


def say(team: str, unum: int) -> str:
    return f"{channel_root(team)}/say/{_unum(unum)}"


def say_all(team: str) -> str:
    return f"{channel_root(team)}/say/*"


def hear(team: str, unum: int) -> str:
    return f"{channel_root(team)}/hear/{_unum(unum)}"


def hear_all(team: str) -> str:
    return f"{channel_root(team)}/hear/*"


def rejected(team: str, unum: int) -> str:
    return f"{channel_root(team)}/rejected/{_unum(unum)}"


def channel_all(team: str) -> str:
    return f"{channel_root(team)}/**"


# --- team-wide services -------------------------------------------------------------


def team_status(team: str, service: str) -> str:
    return f"{ROOT}/{check_team_name(team)}/team/status/{_svc(service)}"


def team_alive(team: str, service: str) -> str:
    return f"{ROOT}/{check_team_name(team)}/team/alive/{_svc(service)}"


def observer_view(team: str) -> str:
    """What the team's observer reconstructs each cycle (``TeamAgreement``): read by tools, never by agents."""
    return f"{ROOT}/{check_team_name(team)}/team/observer"


# --- game level -----------------------------------------------------------------------

GAME_ROOT = f"{ROOT}/game"
CLOCK = f"{GAME_ROOT}/clock"
TRUTH = f"{GAME_ROOT}/truth"

#: every agent's own truth report (``AgentTruthReport``), where the server sends one
AGENT_TRUTH_ALL = f"{TRUTH}/agent/**"
#: trainer commands for the server (``TrainerCommand``), from the deploy or a test
TRAINER = f"{GAME_ROOT}/trainer"


def agent_truth(team: str, unum: int) -> str:
    """Where agent_io puts the truth its server sent it (rcssservermj): evaluation tools read it, agents never."""
    return f"{TRUTH}/agent/{check_team_name(team)}/{_unum(unum)}"


def channel_said(team: str) -> str:
    """Where ``team``'s channel emulator republishes the says it accepted (``Say`` messages).

    The other team's emulator delivers them to its listeners on the
    opponents' capacity, as the real server does: one emulator per team, and
    this game-level key is how each sees the other's traffic.
    """
    return f"{GAME_ROOT}/channel/{check_team_name(team)}/said"


def game_status(service: str) -> str:
    return f"{GAME_ROOT}/status/{_svc(service)}"


def game_alive(service: str) -> str:
    return f"{GAME_ROOT}/alive/{_svc(service)}"


# --- wildcards used by tools ------------------------------------------------------------

ALL_STATUS = f"{ROOT}/**/status/*"
ALL_ALIVE = f"{ROOT}/**/alive/*"


def alive_key(team: str | None, unum: int | None, service: str) -> str:
    """The liveliness key of a service: per agent, per team, or game-level."""
    if team is None:
        return game_alive(service)
    if unum is None:
        return team_alive(team, service)
    return agent_alive(team, unum, service)


def status_key(team: str | None, unum: int | None, service: str) -> str:
    """The status key of a service: per agent, per team, or game-level."""
    if team is None:
        return game_status(service)
    if unum is None:
        return team_status(team, service)
    return agent_status(team, unum, service)
