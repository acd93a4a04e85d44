"""Integration: the offline T1 (:mod:`services.motion.offline`) is faithful
to the live rcssservermj.

One T1 walks on the real server (``python -m rcsssmj --no-render
--no-realtime``, sync mode, started by :func:`services.motion.live.walk_live`)
with the tuned walk, closed-loop on the
server's gyro and accelerometer; every joint command it sent is recorded
exactly as the server parses it (the text's numbers, degrees → radians).
The same commands are then replayed open-loop on the offline model from the
same beam, and the two torso paths (the server's ground-truth ``pos``
against the offline model's torso site) must stay within
:data:`PATH_BOUND_M` of each other, the heading within
:data:`YAW_BOUND_DEG`. The agent joins after the monitor's first frame, as
``tests/test_mujoco_server.py`` does (an rcsssmj 0.2.1 bug crashes an
agent that joins before the first physics step).

Alignment: the beam and the first joint command travel in one message;
the server performs both before the physics step that follows, so the
offline replay starts from the beam with that command already pending, and
offline row ``j`` is the server's ``j``-th perception after the beam's.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("rcsssmj", reason="rcssservermj is not installed (pip install -e '.[mujoco]')")
pytest.importorskip("scipy")

from shared.geometry import yaw_of_quaternion  # noqa: E402
from services.motion.live import walk_live  # noqa: E402
from services.motion.offline import OfflineT1  # noqa: E402
from services.motion.walk import Walk, load_params  # noqa: E402

pytestmark = pytest.mark.integration

BEAM = (-5.0, 1.0, 0.0)           # team frame of the left team: x, y, theta (rad)
STAND_S, WALK_S, CYCLES = 1.0, 4.0, 300
COMMAND = (0.5, 0.0, 0.3)         # m/s, m/s, rad/s: a forward arc
PATH_BOUND_M = 0.05
YAW_BOUND_DEG = 5.0


def _schedule(t: float):
    return COMMAND if STAND_S <= t < STAND_S + WALK_S else (0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def live_and_offline(tmp_path_factory):
    workdir = tmp_path_factory.mktemp("rcssservermj-fidelity")
    live = walk_live(_schedule, CYCLES * 0.02, Walk(load_params()), beam=BEAM, workdir=workdir)
    sim = OfflineT1()
    sim.reset(BEAM[0], BEAM[1], BEAM[2])
    sim._pending = np.asarray(live["sent"][0])  # beam and first command act in the same step
    pos, quat = [], []
    for cmd in live["sent"][1:]:
        sim.cycle(cmd)
        p, q = sim.torso_pose()
        pos.append(p)
        quat.append(q)
    return live, {"pos": np.array(pos), "quat": np.array(quat)}


def test_offline_replay_follows_the_live_server(live_and_offline):
    live, off = live_and_offline
    n = min(len(live["pos"]), len(off["pos"]))
    assert n >= CYCLES - 1
    lp, op = live["pos"][1:n], off["pos"][: n - 1]
    # the live robot really walked, upright (so the bound says something)
    assert np.linalg.norm(lp[-1, :2] - lp[0, :2]) > 0.8
    assert lp[:, 2].min() > 0.45
    err = np.linalg.norm(lp[:, :2] - op[:, :2], axis=1)
    dyaw = np.array([math.degrees(math.remainder(yaw_of_quaternion(a) - yaw_of_quaternion(b), 2 * math.pi))
                     for a, b in zip(live["quat"][1:n], off["quat"][: n - 1])])
    print(json.dumps({"fidelity": {"cycles": int(n - 1), "max_path_m": round(float(err.max()), 4),
                                   "final_path_m": round(float(err[-1]), 4),
                                   "max_height_m": round(float(np.abs(lp[:, 2] - op[:, 2]).max()), 4),
                                   "max_yaw_deg": round(float(np.abs(dyaw).max()), 2),
                                   "walked_m": round(float(np.linalg.norm(lp[-1, :2] - lp[0, :2])), 3)}}))
    assert err.max() < PATH_BOUND_M
    assert np.abs(dyaw).max() < YAW_BOUND_DEG
