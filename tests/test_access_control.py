"""Zenoh's own access control as the deploy generates it: a real router process, real client sessions.

Every negative check has a positive control on the same key (the rightful
principal's message does arrive), so a broken set-up cannot pass as "denied".
"""

from __future__ import annotations

import stat
import threading
import time

import pytest

from shared import keys
from shared.config import ConfigError, ZenohSettings, zenoh_config

from deploy.access import DEPLOY, acl_block, ensure_access, game_grants, load_access
from deploy.game import GamePlan, TeamPlan, run_game

from conftest import cli, free_port, spawn, stop, wait_port

pytestmark = pytest.mark.integration

TEAM, OPP = "Alpha", "Beta"
SETTLE_S = 0.4  # declarations propagate in ~10 ms here; a denied message gets this long to show up anyway


def _plan(**kw) -> GamePlan:
    return GamePlan(teams=[TeamPlan(TEAM, "left", players=5), TeamPlan(OPP, "right", players=5)], **kw)


@pytest.fixture(scope="module")
def secured(tmp_path_factory):
    """A router enforcing a 5-v-5 game's rules; yields (endpoint, AccessFiles)."""
    tmp = tmp_path_factory.mktemp("acl")
    files = ensure_access(_plan(), tmp / "secrets")
    port = free_port()
    proc = spawn(
        cli("router", "--listen", f"tcp/127.0.0.1:{port}", "--access", str(files.access_file)), tmp / "router.log"
    )
    try:
        wait_port(port)
        yield f"tcp/127.0.0.1:{port}", files
    finally:
        stop(proc)


class Recorder:
    """Samples of one subscription, appended from Zenoh's thread."""

    def __init__(self) -> None:
        self.payloads: list[bytes] = []
        self._lock = threading.Lock()

    def __call__(self, sample) -> None:
        with self._lock:
            self.payloads.append(sample.payload.to_bytes())

    def has(self, payload: bytes) -> bool:
        with self._lock:
            return payload in self.payloads


@pytest.fixture
def sessions(secured):
    """open(principal) -> a client session with that principal's credentials; all closed afterwards."""
    import zenoh

    endpoint, files = secured
    opened, entities = [], []

    def open_as(principal: str):
        settings = ZenohSettings(
            connect=[endpoint], user=principal, password_file=str(files.password_file(principal)),
            connect_timeout_ms=3000,
        )
        s = zenoh.open(zenoh_config(settings))
        opened.append(s)
        return s

    open_as.entities = entities
    try:
        yield open_as
    finally:
        for e in entities:
            e.undeclare()
        for s in opened:
            s.close()


def subscribe(open_as, session, key: str) -> Recorder:
    rec = Recorder()
    open_as.entities.append(session.declare_subscriber(key, rec))
    return rec


def deliver(session, key: str, rec: Recorder, payload: bytes, timeout_s: float = 5.0) -> None:
    """Put ``payload`` on ``key`` until ``rec`` has it (the positive control); fails after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not rec.has(payload):
        assert time.monotonic() < deadline, f"the rightful message on {key} never arrived"
        session.put(key, payload)
        time.sleep(0.05)


def test_secret_files_are_private_and_never_in_arguments(secured):
    _, files = secured
    assert stat.S_IMODE(files.secrets_dir.stat().st_mode) == 0o700
    for path in files.secrets_dir.iterdir():
        assert stat.S_IMODE(path.stat().st_mode) == 0o600, path
    password = files.password_file(f"{TEAM}-3").read_text().strip()
    assert len(password) >= 24
    argv = " ".join(files.zenoh_sets(f"{TEAM}-3"))
    assert password not in argv and f"zenoh.user={TEAM}-3" in argv
    assert password not in files.access_file.read_text()


def test_access_file_readable_by_others_is_refused(tmp_path):
    files = ensure_access(_plan(), tmp_path / "s")
    files.access_file.chmod(0o644)
    with pytest.raises(ConfigError, match="readable by others"):
        load_access(files.access_file)


def test_existing_secrets_are_reused_and_must_fit_the_game(tmp_path):
    first = ensure_access(_plan(), tmp_path / "s")
    pw = first.password_file(f"{TEAM}-1").read_text()
    again = ensure_access(_plan(), tmp_path / "s")
    assert again.password_file(f"{TEAM}-1").read_text() == pw
    bigger = GamePlan(teams=[TeamPlan(TEAM, "left", players=7), TeamPlan(OPP, "right", players=5)])
    with pytest.raises(ConfigError, match="another game"):
        ensure_access(bigger, tmp_path / "s")


def test_rules_deny_by_default_and_name_every_principal():
    block = acl_block(game_grants(_plan()))
    assert block["default_permission"] == "deny" and block["enabled"] is True
    subjects = {s["id"] for s in block["subjects"]}
    assert {f"{TEAM}-3", f"{TEAM}-channel", f"{OPP}-observer", "simulator", DEPLOY, "router"} <= subjects
    rules = {r["id"]: r for r in block["rules"]}
    # agent 3's own data only, never another agent's
    assert rules[f"{TEAM}-3:subscribe"]["key_exprs"] == sorted(
        [keys.agent_subtree(TEAM, 3), keys.say(TEAM, 3), keys.hear(TEAM, 3)]
    )
    assert not any("truth" in k for k in rules[f"{TEAM}-3:subscribe"]["key_exprs"])


def test_a_team_called_game_is_refused():
    with pytest.raises(ConfigError, match="game"):
        game_grants(GamePlan(teams=[TeamPlan("game", "left", players=1)]))


def test_agent_cannot_receive_another_agents_percepts(sessions):
    a5, a5_tracker, a3 = sessions(f"{TEAM}-5"), sessions(f"{TEAM}-5"), sessions(f"{TEAM}-3")
    key = keys.percept(TEAM, 5)
    rightful = subscribe(sessions, a5_tracker, key)
    spy = subscribe(sessions, a3, key)
    spy_wild = subscribe(sessions, a3, f"{keys.ROOT}/{TEAM}/agent/*/percept")
    time.sleep(SETTLE_S)  # the spies' declarations (had they been allowed) are in place before any put
    deliver(a5, key, rightful, b"percept-5")
    time.sleep(SETTLE_S)
    assert spy.payloads == [] and spy_wild.payloads == []


def test_agent_cannot_publish_into_another_agents_action(sessions):
    a5_io, a5_coord, a3 = sessions(f"{TEAM}-5"), sessions(f"{TEAM}-5"), sessions(f"{TEAM}-3")
    key = keys.action(TEAM, 5)
    inbox = subscribe(sessions, a5_io, key)
    deliver(a5_coord, key, inbox, b"genuine")  # the subscription is live: a forged action would arrive
    for _ in range(5):
        a3.put(key, b"forged")
    deliver(a5_coord, key, inbox, b"genuine-2")
    time.sleep(SETTLE_S)
    assert b"forged" not in inbox.payloads


def test_agent_cannot_read_the_truth(sessions):
    sim, deploy, a3_io, a3 = sessions("simulator"), sessions(DEPLOY), sessions(f"{TEAM}-3"), sessions(f"{TEAM}-3")
    tool = subscribe(sessions, deploy, keys.TRUTH)
    tool_agents = subscribe(sessions, deploy, f"{keys.TRUTH}/**")
    # (a session delivers its own puts to itself without the router: the spies use another one)
    spies = [subscribe(sessions, a3, k) for k in (keys.TRUTH, f"{keys.TRUTH}/**", keys.agent_truth(TEAM, 3))]
    time.sleep(SETTLE_S)
    deliver(sim, keys.TRUTH, tool, b"truth")
    # agent 3 may report its own ground truth (agent_io under rcssservermj) but not read it back
    deliver(a3_io, keys.agent_truth(TEAM, 3), tool_agents, b"truth-3")
    time.sleep(SETTLE_S)
    assert all(s.payloads == [] for s in spies)


def test_agent_cannot_say_for_another_agent(sessions):
    emulator, a3 = sessions(f"{TEAM}-channel"), sessions(f"{TEAM}-3")
    says = subscribe(sessions, emulator, keys.say_all(TEAM))
    deliver(a3, keys.say(TEAM, 3), says, b"own-say")
    for _ in range(5):
        a3.put(keys.say(TEAM, 5), b"impostor")
    deliver(a3, keys.say(TEAM, 3), says, b"own-say-2")
    time.sleep(SETTLE_S)
    assert b"impostor" not in says.payloads


def test_agent_uses_its_own_subtree_across_processes(sessions):
    localizer, coordinator = sessions(f"{TEAM}-3"), sessions(f"{TEAM}-3")
    poses = subscribe(sessions, coordinator, keys.pose(TEAM, 3))
    deliver(localizer, keys.pose(TEAM, 3), poses, b"pose")
    hears = subscribe(sessions, coordinator, keys.hear(TEAM, 3))
    deliver(sessions(f"{TEAM}-channel"), keys.hear(TEAM, 3), hears, b"heard")


def test_observer_reads_the_channel_but_cannot_publish_into_it(sessions):
    observer, emulator, a3 = sessions(f"{TEAM}-observer"), sessions(f"{TEAM}-channel"), sessions(f"{TEAM}-3")
    heard_by_agent = subscribe(sessions, a3, keys.hear(TEAM, 3))
    heard_by_observer = subscribe(sessions, observer, keys.hear_all(TEAM))
    says = subscribe(sessions, emulator, keys.say_all(TEAM))
    deliver(emulator, keys.hear(TEAM, 3), heard_by_agent, b"emulator-hear")
    deliver(emulator, keys.hear(TEAM, 3), heard_by_observer, b"emulator-hear-2")  # the observer may read it
    deliver(a3, keys.say(TEAM, 3), says, b"agent-say")
    for _ in range(5):
        observer.put(keys.hear(TEAM, 3), b"observer-hear")
        observer.put(keys.say(TEAM, 3), b"observer-say")
    deliver(emulator, keys.hear(TEAM, 3), heard_by_agent, b"emulator-hear-3")
    deliver(a3, keys.say(TEAM, 3), says, b"agent-say-2")
    time.sleep(SETTLE_S)
    assert b"observer-hear" not in heard_by_agent.payloads
    assert b"observer-say" not in says.payloads


def test_wrong_password_and_unknown_user_are_refused(secured, tmp_path):
    """Measured with eclipse-zenoh 1.10: the router refuses the handshake, so ``open`` fails (no session)."""
    import zenoh

    endpoint, _ = secured
    wrong = tmp_path / "wrong.password"
    wrong.write_text("not-the-password\n")
    for user in (f"{TEAM}-3", "nobody"):
        settings = ZenohSettings(connect=[endpoint], user=user, password_file=str(wrong), connect_timeout_ms=1000)
        with pytest.raises(zenoh.ZError):
            zenoh.open(zenoh_config(settings))
    with pytest.raises(zenoh.ZError):  # no credentials at all
        zenoh.open(zenoh_config(ZenohSettings(connect=[endpoint], connect_timeout_ms=1000)))


async def test_a_short_game_plays_with_access_control_on(tmp_path):
    plan = GamePlan(
        seconds=6.0, fast=True, teams=[TeamPlan(TEAM, "left", players=2), TeamPlan(OPP, "right", players=2)],
        run_dir=str(tmp_path / "run"), start_timeout_s=90.0,
    )
    assert plan.access_control  # on by default
    summary = await run_game(plan)
    assert summary["access_control"] is True
    assert summary["cycles"] >= 300
    for side in ("left", "right"):
        team = summary["teams"][side]
        assert team["players_connected"] == 2
        assert team["services"]["alive"] == team["services"]["expected"]
        assert team["percepts"]["published"] > 0
        assert team["channel"]["delivered"] > 0  # say -> emulator -> hear crossed the rules
    passwords = [p.read_text().strip() for p in (tmp_path / "run" / "secrets").glob("*.password")]
    written = [p for p in (tmp_path / "run").rglob("*") if p.is_file() and "secrets" not in p.parts]
    assert passwords and written
    for path in written:
        text = path.read_text(errors="replace")
        assert not any(pw in text for pw in passwords), f"a password leaked into {path}"


def test_agent_queries_only_its_own_last_pose(sessions):
    """The warm restart: a localizer asks its own coordinator's ``pose_last``; no other agent may ask or answer."""
    coordinator, localizer = sessions(f"{TEAM}-3"), sessions(f"{TEAM}-3")
    other = sessions(f"{TEAM}-5")
    key = keys.pose_last(TEAM, 3)

    def answer(query) -> None:
        query.reply(key, b"last-pose-3")

    sessions.entities.append(coordinator.declare_queryable(key, answer))
    # a forged answer for agent 5's key, declared by agent 3
    sessions.entities.append(coordinator.declare_queryable(keys.pose_last(TEAM, 5), lambda q: q.reply(q.key_expr, b"forged")))
    sessions.entities.append(other.declare_queryable(keys.pose_last(TEAM, 5), lambda q: q.reply(q.key_expr, b"own-5")))

    def replies(session, k) -> list[bytes]:
        return [r.ok.payload.to_bytes() for r in session.get(k, timeout=1.0) if r.ok is not None]

    deadline = time.monotonic() + 5.0
    while replies(localizer, key) != [b"last-pose-3"]:
        assert time.monotonic() < deadline, "the agent's own query was never answered"
    assert replies(other, key) == []  # agent 5 cannot ask agent 3's
    assert replies(sessions(f"{TEAM}-5"), keys.pose_last(TEAM, 5)) == [b"own-5"]  # and gets only its own answer
