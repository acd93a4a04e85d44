"""A game across two network namespaces joined by a veth pair: two hosts, two routers, access control on.

Host ``a`` (namespace A, 10.X.Y.1) runs the embedded server, the deploy
that reports, team Alpha's agents and team services; host ``b`` (namespace
B, 10.X.Y.2) runs team Beta's. Each side is its own ``apollo3d game --host``
deploy started with ``ip netns exec``, as it would be on its own machine;
they share the secrets directory (on two machines it would be copied).

Skipped, with the reason, where namespaces cannot be made (not root, no
iproute2, a container without the capability). The test creates and
removes its namespaces itself.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import time
from pathlib import Path

import pytest

from conftest import REPO, cli, processes_with_env

pytestmark = pytest.mark.integration

GAME_TIMEOUT_S = 150.0


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)


@pytest.fixture
def namespaces():
    """Two namespaces A and B with a veth pair on 10.X.Y.1/24 and 10.X.Y.2/24; yields (ns_a, ns_b, ip_a, ip_b)."""
    if shutil.which("ip") is None:
        pytest.skip("iproute2's `ip` is not installed")
    if os.geteuid() != 0:
        pytest.skip("creating network namespaces needs root (CAP_NET_ADMIN)")
    tag = f"{os.getpid() % 100000}"
    ns_a, ns_b = f"apo-a-{tag}", f"apo-b-{tag}"
    veth_a, veth_b = f"apova{tag}", f"apovb{tag}"
    subnet = f"10.{200 + os.getpid() % 50}.{os.getpid() % 250}"
    ip_a, ip_b = f"{subnet}.1", f"{subnet}.2"
    made: list[str] = []
    try:
        for ns in (ns_a, ns_b):
            r = _ip("netns", "add", ns)
            if r.returncode != 0:
                pytest.skip(f"`ip netns add` is not allowed here: {r.stderr.strip()}")
            made.append(ns)
        steps = [
            ("link", "add", veth_a, "type", "veth", "peer", "name", veth_b),
            ("link", "set", veth_a, "netns", ns_a),
            ("link", "set", veth_b, "netns", ns_b),
            ("-n", ns_a, "addr", "add", f"{ip_a}/24", "dev", veth_a),
            ("-n", ns_b, "addr", "add", f"{ip_b}/24", "dev", veth_b),
            ("-n", ns_a, "link", "set", veth_a, "up"),
            ("-n", ns_b, "link", "set", veth_b, "up"),
            ("-n", ns_a, "link", "set", "lo", "up"),
            ("-n", ns_b, "link", "set", "lo", "up"),
        ]
        for step in steps:
            r = _ip(*step)
            if r.returncode != 0:
                pytest.skip(f"`ip {' '.join(step)}` failed: {r.stderr.strip()}")
        yield ns_a, ns_b, ip_a, ip_b, veth_a
    finally:
        for ns in made:  # deleting a namespace deletes its end of the veth, and so the pair
            _ip("netns", "del", ns)


def _write_config(path: Path, ip_a: str, ip_b: str, secrets: Path) -> None:
    path.write_text(
        f"""
[game]
secrets_dir = "{secrets}"

[[hosts]]
name = "a"
listen = "tcp/{ip_a}:7447"
services = ["simulator", "deploy", "Alpha/channel_emulator", "Alpha/observer"]
agents = [{{ team = "Alpha" }}]

[[hosts]]
name = "b"
listen = "tcp/{ip_b}:7447"
connect = ["tcp/{ip_a}:7447"]
services = ["Beta/channel_emulator", "Beta/observer"]
agents = [{{ team = "Beta" }}]
"""
    )


def _listening(pid: int) -> set[tuple[str, int]]:
    """The listening TCP (IPv4) sockets of the network namespace process ``pid`` is in."""
    out = set()
    try:
        lines = Path(f"/proc/{pid}/net/tcp").read_text().splitlines()[1:]
    except OSError:
        return out
    for line in lines:
        fields = line.split()
        if fields[3] != "0A":  # LISTEN
            continue
        addr, port = fields[1].split(":")
        out.add((socket.inet_ntoa(bytes.fromhex(addr)[::-1]), int(port, 16)))
    return out


def _veth_bytes(ns: str, dev: str) -> int:
    """Bytes received plus sent on ``dev`` in namespace ``ns``."""
    r = subprocess.run(["ip", "-n", ns, "-j", "-s", "link", "show", dev], capture_output=True, text=True, timeout=10)
    info = json.loads(r.stdout)[0]["stats64"]
    return int(info["rx"]["bytes"]) + int(info["tx"]["bytes"])


def test_two_namespace_game(namespaces, tmp_path):
    ns_a, ns_b, ip_a, ip_b, veth_a = namespaces
    config = tmp_path / "hosts.toml"
    _write_config(config, ip_a, ip_b, tmp_path / "secrets")
    runs = {"a": tmp_path / "run-a", "b": tmp_path / "run-b"}
    procs = {}
    for host, ns in (("a", ns_a), ("b", ns_b)):
        argv = ["ip", "netns", "exec", ns, *cli(
            "game", "--config", str(config), "--host", host, "--team", "Alpha", "--opponent", "Beta",
            "--players", "2", "--seconds", "6", "--fast", "--json", "--run-dir", str(runs[host]),
        )]
        procs[host] = subprocess.Popen(
            argv, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, text=True
        )
    root_ns = os.stat("/proc/self/ns/net").st_ino
    namespaces_seen: dict[str, set[int]] = {"a": set(), "b": set()}
    listening: dict[str, set[tuple[str, int]]] = {"a": set(), "b": set()}
    deadline = time.monotonic() + GAME_TIMEOUT_S
    try:
        while any(p.poll() is None for p in procs.values()):
            assert time.monotonic() < deadline, "the two-host game did not finish"
            for host, run in runs.items():
                for pid in processes_with_env("APOLLO3D_RUN_DIR", str(run.resolve())):
                    try:
                        namespaces_seen[host].add(os.stat(f"/proc/{pid}/ns/net").st_ino)
                    except OSError:
                        continue
                    listening[host] |= _listening(pid)
            time.sleep(0.5)
        out = {h: p.stdout.read() for h, p in procs.items()}
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    assert all(p.returncode == 0 for p in procs.values()), {h: (p.returncode, out.get(h, "")[-500:]) for h, p in procs.items()}
    summary = json.loads(out["a"].strip().splitlines()[-1])

    # The game: both teams' players connected to the one server, like a one-host game.
    assert summary["access_control"] is True
    assert summary["hosts"] == {"a": f"tcp/{ip_a}:7447"}
    assert summary["cycles"] >= 6 / 0.02 - 1
    for side, name in (("left", "Alpha"), ("right", "Beta")):
        team = summary["teams"][side]
        assert team["name"] == name
        assert team["players_connected"] == 2
        assert team["services"]["alive"] == team["services"]["expected"]
        assert team["percepts"]["published"] > 0
        assert team["channel"]["delivered"] > 0
    assert summary["localization"]["samples"] > 0
    assert summary["localization"]["median_m"] is not None
    assert "single_hero_fraction" in summary["hero"] and summary["hero"]["role_conflicts"] is not None

    # Where it ran: every process in its host's namespace, every listener on the namespace's own address.
    for host in ("a", "b"):
        assert namespaces_seen[host] and root_ns not in namespaces_seen[host], host
    assert namespaces_seen["a"].isdisjoint(namespaces_seen["b"])
    assert (ip_a, 7447) in listening["a"] and (ip_a, 3100) in listening["a"]
    assert (ip_b, 7447) in listening["b"]
    own = {"a": ip_a, "b": ip_b}
    for host, sockets in listening.items():
        assert all(addr == own[host] for addr, _ in sockets), (host, sockets)
    # and host b's traffic really crossed the veth pair (percepts, actions, says for two agents)
    assert _veth_bytes(ns_a, veth_a) > 100_000
