"""The T1's get-up: which side it lies on, the keyframe player, the parameter file's errors, the motion
core's fall detection, its gate (a get-up is played only if the offline model says it works), and the
server's joint reset ending a motion, in the offline model (rcsssmj's world, control law and action
delay). Success rates and times are measured by ``apollo3d bench walk`` on the live server, not
asserted here."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from services.motion.getup import BACK, FRONT, GetUp, GetUpParams, keyframe_vector, lying_side

ACTS = ("he1", "he2", "lae1", "lae2", "lae3", "lae4", "rae1", "rae2", "rae3", "rae4", "te1",
        "lle1", "lle2", "lle3", "lle4", "lle5", "lle6", "rle1", "rle2", "rle3", "rle4", "rle5", "rle6")


def _params(**over):
    data = {"kp": 200.0, "kd": 3.0, "settle_s": 0.3,
            "frames": {"front": [{"s": 0.1, "hp": -30, "sr": -75}, {"s": 0.2}], "back": [{"s": 0.1, "l_hr": 10}]}}
    data.update(over)
    return GetUpParams(data)


def test_lying_side_reads_the_up_direction_in_the_torso_frame():
    assert lying_side((0.0, 0.0, 1.0)) is None                  # upright
    assert lying_side((-0.98, 0.0, 0.2)) == FRONT              # up is out of the back: face down
    assert lying_side((0.97, 0.1, -0.2)) == BACK               # up is out of the chest: face up
    assert lying_side((0.1, 0.99, 0.0)) is None                # on its side: wait
    assert lying_side((-0.5, 0.0, math.cos(math.radians(40)))) is None  # tilted less than the lying threshold


def test_keyframes_mirror_roll_and_yaw_joints_and_set_one_side_alone():
    q = keyframe_vector(ACTS, {"s": 0.2, "sr": -75, "hp": -40, "l_hr": 12, "waist": 5}, np.zeros(len(ACTS)))
    i = ACTS.index
    assert q[i("lae2")] == -75 and q[i("rae2")] == 75          # roll mirrors
    assert q[i("lle1")] == -40 and q[i("rle1")] == -40         # pitch does not
    assert q[i("lle2")] == 12 and q[i("rle2")] == 0            # one side only
    assert q[i("te1")] == 5
    with pytest.raises(ValueError, match="unknown get-up joint 'elbow'"):
        keyframe_vector(ACTS, {"elbow": 3}, np.zeros(len(ACTS)))


def test_a_bad_parameter_file_names_what_is_wrong():
    with pytest.raises(ValueError, match="duration 's'"):
        _params(frames={"front": [{"s": 0.0}], "back": [{"s": 0.1}]})
    with pytest.raises(ValueError, match="frames.front"):
        GetUpParams({"kp": 1.0})
    with pytest.raises(ValueError, match="gains"):
        _params(kp=-1.0)
    with pytest.raises(ValueError, match="no keyframes"):
        _params(frames={"front": [], "back": [{"s": 0.1}]})


def test_the_player_blends_from_the_measured_joints_to_the_stance_in_the_files_time():
    stance = np.full(len(ACTS), 7.0)
    g = GetUp(ACTS, stance, _params(), limits_deg=(np.full(len(ACTS), -60.0), np.full(len(ACTS), 60.0)))
    q0 = np.zeros(len(ACTS))
    g.start(FRONT, q0)
    rows = []
    while (cmd := g.step()) is not None:
        rows.append(cmd[:, 0].copy())
        assert (cmd[:, 2] == 200.0).all() and (cmd[:, 3] == 3.0).all()
    assert len(rows) == 15                                      # 0.1 s + 0.2 s at 20 ms
    assert not g.active
    assert np.allclose(rows[-1], stance)                        # ends on the walk's stance
    assert rows[4][ACTS.index("lle1")] == -30.0                 # the first keyframe, reached at its end
    assert rows[4][ACTS.index("lae2")] == -60.0                 # clipped to the joint's range
    # from the back: the roll's keyframes, then the front's
    g.start(BACK, q0)
    n = 0
    while g.step() is not None:
        n += 1
    assert n == 5 + 15
    with pytest.raises(ValueError):
        g.start("side", q0)


def test_the_shipped_parameter_file_loads_and_records_how_it_was_made():
    from services.motion.getup import DEFAULT_FILE, load_getup

    p = load_getup()
    assert p.duration(FRONT) > 0 and p.duration(BACK) > p.duration(FRONT)
    data = json.loads(DEFAULT_FILE.read_text())
    assert data["history"] and all("command" in h and "seed" in h for h in data["history"])


# -- the offline model -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def offline():
    pytest.importorskip("mujoco")
    pytest.importorskip("rcsssmj")
    from services.motion.offline import OfflineT1
    from services.motion.walk import Walk

    sim, walk = OfflineT1(), Walk()
    getup = GetUp(sim.actuators, walk.stance_deg(), limits_deg=walk.t1.limits_deg(),
                  pitch_ref_deg=math.degrees(walk.p.torso_pitch))
    return sim, walk, getup


@pytest.mark.parametrize("side", [FRONT, BACK])
def test_a_get_up_is_played_only_if_the_model_says_it_works(offline, side):
    """The shipped file's gate agrees with the offline model on four of its held-out falls."""
    from services.motion.getup import MIN_SUCCESS, trial

    sim, walk, getup = offline
    ok = sum(trial(sim, walk, getup, side, seed=5000 + i)["success"] for i in range(4))
    assert getup.enabled(side) == (ok / 4 >= MIN_SUCCESS)


def _enabled(getup_params):
    data = getup_params.to_dict()
    data["measured"] = {"front": {"trials": 1, "success": 1}, "back": {"trials": 1, "success": 1}}
    return GetUpParams(data)


def _core_on(sim, enable: bool):
    from services.motion.core import MotionCore
    from shared.robots import T1
    from shared.schemas import AgentId, Percept

    core = MotionCore(T1)
    if enable:
        w = core.walk
        core.getup = GetUp(core.getup.actuators, w.stance_deg(), _enabled(core.getup.p), limits_deg=w.t1.limits_deg(),
                           pitch_ref_deg=math.degrees(w.p.torso_pitch))
    joint_of = dict(zip(T1.actuators, T1.joints))
    names = [joint_of[a] for a in sim.actuators]
    agent = AgentId("Offline", 1, "left")

    def step(obs, k, walk=None):
        p = Percept(agent, k, k * 0.02, 0.0, "PlayOn", joints_rad={n: math.radians(v) for n, v in zip(names, obs.q_deg)},
                    gyro_dps=tuple(obs.gyro_dps), acc_mps2=tuple(obs.acc))
        text = core.step(p, walk, (0.0, 0.0))
        return sim.cycle(np.array([[float(v) for v in part.split()[1:]] for part in text.strip("()").split(")(")]))

    return core, step


def test_the_motion_core_detects_a_fall_and_lies_still_when_its_get_up_is_not_good_enough(offline):
    from services.motion.getup import lay_down

    sim, walk, _ = offline
    core, step = _core_on(sim, enable=False)
    obs = lay_down(sim, FRONT, seed=7)
    states = []
    for k in range(int(3.0 / 0.02)):
        obs = step(obs, k, (0.3, 0.0, 0.0))
        states.append(core.state)
    assert core.falls == 1 and core.getups == 0 and core.getups_skipped == 1
    assert set(states) == {"fallen"}
    assert sim.torso_pose()[0][2] < 0.15  # low enough for the referee's ground rule


def test_the_motion_core_plays_an_enabled_get_up_by_itself_and_walks_after_it(offline):
    from services.motion.getup import lay_down

    sim, walk, _ = offline
    core, step = _core_on(sim, enable=True)
    obs = lay_down(sim, FRONT, seed=7)
    states = []
    for k in range(int(6.0 / 0.02)):
        obs = step(obs, k, (0.3, 0.0, 0.0))
        states.append(core.state)
    assert states[0] == "fallen" and "getup" in states
    first = states.index("getup")
    assert states[first + int(core.getup.p.duration(FRONT) / 0.02) + 1] != "getup"  # played to its end once
    assert core.falls >= 1 and core.getups >= 1


def test_the_core_notices_the_server_resetting_its_joints(offline):
    """rcssservermj's drop_at (the referee's penalty of a robot too long on the ground) stands the robot up
    with every joint at 0: a get-up in progress ends and the walk starts from the zero joints."""
    from services.motion.getup import lay_down

    sim, _, _ = offline
    core, step = _core_on(sim, enable=True)
    obs = lay_down(sim, FRONT, seed=9)
    k = 0
    while core.state != "getup" and k < 200:
        obs = step(obs, k)
        k += 1
    for _ in range(10):  # into the get-up
        obs = step(obs, k)
        k += 1
    assert core.state == "getup"
    obs = sim.reset(2.0, -21.0, math.pi / 2)  # the referee's drop: upright, every joint at 0
    step(obs, k)
    assert core.drops == 1 and core.state == "walk"
