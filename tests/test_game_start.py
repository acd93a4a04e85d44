"""A game against someone else's server that does not answer fails at once with what to do."""

import socket
import subprocess
import sys

import pytest

from deploy.game import GameStartError, probe_server


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_server_that_does_not_answer_names_what_to_start():
    port = _closed_port()
    with pytest.raises(GameStartError, match=r"no server answers at simspark://127.0.0.1:%d.*start rcssserver3d" % port):
        probe_server(f"simspark://127.0.0.1:{port}", timeout_s=0.3)
    with pytest.raises(GameStartError, match="python -m rcsssmj"):
        probe_server(f"mujoco://127.0.0.1:{port}", timeout_s=0.3)


def test_a_listening_server_passes():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        probe_server(f"simspark://127.0.0.1:{s.getsockname()[1]}", timeout_s=1.0)


def test_the_command_line_says_it_without_a_traceback():
    port = _closed_port()
    out = subprocess.run([sys.executable, "-m", "deploy.cli", "team", "--server", f"simspark://127.0.0.1:{port}",
                          "--players", "1", "--seconds", "1"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 1
    assert "no server answers" in out.stderr and "Traceback" not in out.stderr
