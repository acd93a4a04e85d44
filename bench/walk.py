"""The T1's motion layer measured on the live rcssservermj: ``apollo3d bench walk --server rcssservermj --seed N --json``.

One server in sync mode (``--no-realtime``: the figures do not depend on the
CPU), one monitor, one agent that runs the project's own motion core
(:class:`services.motion.core.MotionCore`, as agent_io runs it in games) on the
percepts agent_io's parser makes of the server's messages. Every scenario
starts with a beam (the play mode stays BeforeKickOff, where beams are
allowed) and is measured from the server's own torso truth; truth and the
monitor are used to set scenes and to score them only, never to make a
motion succeed:

* ``forward``, ``backward``, ``sideways``: the profile's top command for
  ``--constant-s`` (12 s); ``speed_mps`` sustained over the last 10 s, in the
  robot's own heading frame, mean over the runs;
* ``turn``: the top turn rate; ``turn_dps`` over the same window;
* ``random_commands``: a new command every 1-3 s, uniform within the
  profile (the walk scales combined commands into its bound, :meth:`Walk.scaled`) for
  ``--random-s`` (20 s); ``tracking_error_mps``: the mean over runs of the
  RMS difference between the command and the walked velocity (1 s windows,
  the command lagged by the walk's acceleration limits excluded: windows
  starting within 1 s of a change are skipped);
* ``goto``: a pose 3-6 m away at a random heading, walked to with the
  coordinator's own ``walk_to`` law fed with the truth pose (this measures the
  motion, not the localizer); it stops within 0.05 m and 5 deg; errors 1 s
  after the stop, ``time_s`` to the stop (30 s at most);
* ``getup.{front,back}``: the monitor lays the robot on its front or back
  (``move3d``), the motion core detects the fall and gets up by itself;
  success when the torso stands (within 25 deg of vertical, 85 % of its
  standing height) for 1 s within the rules' 15 s; ``median_s`` from the
  placement to standing;
* ``kick``: a still ball placed by the monitor 1.5-2.5 m ahead of a beamed robot; the robot walks in
  with the coordinator's ``walk_to`` (truth pose and ball; it stops where its speed would carry it
  to the spot, ``STOP_LEAD_S``, and checks the ball standing still) to where the ball lies at its left foot's
  kick spot facing the aim (the beam's heading), then asks the motion core for a ``--kick-speed`` kick;
  ``distance_m`` the median roll until the ball stops (10 s at most), ``direction_error_deg`` the
  median angle between the roll and the aim; a success rolls at least 2 m within 20 deg of the aim
  with the robot still up. ``kick.placed``: the same kick with the ball put at the kick spot of
  the standing robot (the kick alone). ``null`` (with ``kick_unavailable``) while the motion core
  has no kick.

A fall is a torso that tilts more than 45 deg from vertical (the localizer's
``LYING_TILT_RAD``) or sinks below 0.35 m.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import time

import numpy as np

from services.agent_io.mujoco_percept import parse_mujoco_perception
from shared.attitude import LYING_TILT_RAD
from shared.framing import read_frame, write_frame
from shared.field import wrap_angle
from shared.geometry import yaw_of_quaternion
from shared.schemas import AgentId, Pose

TEAM = "Motion"
AGENT = AgentId(TEAM, 1, "left")
MAX_FRAME = 1 << 24
DT = 0.02
#: the rules' time on the ground (s) before the referee acts
GROUND_LIMIT_S = 15.0
_FALL_COS = math.cos(LYING_TILT_RAD)
DEBUG_KICK = False
#: how far (x, y; m) the ball may lie from the kick spot when the kick starts: the kick's offline trials
#: hold 95 % success with the ball 4 cm nearer or farther, 55-70 % with it 4 cm to the side
KICK_SPOT_TOLERANCE_M = (0.04, 0.02)
#: a walking robot told to stop stands this long of its present speed farther on (s); of 0.3, 0.5, 0.8,
#: 1.0 and 1.3 s, 0.8 s put the ball within the kick's tolerance most often (3 of 5; the others 0-2 of 5)
STOP_LEAD_S = 0.8


def torso_up_z(quat) -> float:
    w, x, y, z = quat
    return 1.0 - 2.0 * (x * x + y * y)


class Bench:
    """One agent on the live server: ``cycle`` answers one perception with the motion core's commands."""

    def __init__(self, reader, writer, monitor, motion, agent: AgentId = AGENT) -> None:
        self.reader, self.writer, self.monitor, self.motion = reader, writer, monitor, motion
        self.agent = agent
        self.cpu_s: list[float] = []
        self.percept = None
        self.pos = np.zeros(3)
        self.quat = np.array([1.0, 0.0, 0.0, 0.0])
        self.time_s = 0.0

    async def read(self) -> None:
        data = await asyncio.wait_for(read_frame(self.reader, MAX_FRAME), 60.0)
        if data is None:
            raise RuntimeError("rcssservermj closed the agent's connection")
        parsed = parse_mujoco_perception(data, self.agent)
        truth = parsed.truth or {}
        if "torso_xyz" not in truth or "torso_quat" not in truth:
            raise RuntimeError("rcssservermj sent a perception without the torso's truth")
        self.percept = parsed.percept
        self.pos = np.asarray(truth["torso_xyz"], dtype=float)
        self.quat = np.asarray(truth["torso_quat"], dtype=float)
        self.time_s = self.percept.server_time_s

    async def cycle(self, walk=(0.0, 0.0, 0.0), extra: str = "", kick=None, kick_foot=None) -> None:
        """Answer the last perception (walk command, kick, extra effectors), then read the next."""
        text = self.motion.step(self.percept, walk, (0.0, 0.0), kick=kick, kick_foot=kick_foot)
        self.cpu_s.append(self.motion.last_cpu_s)
        write_frame(self.writer, (text + extra).encode("ascii"))
        await self.writer.drain()
        await self.read()

    async def beam(self, x: float, y: float, theta: float, settle_s: float = 1.5) -> None:
        text = self.motion.step(self.percept, (0.0, 0.0, 0.0), (0.0, 0.0))
        write_frame(self.writer, (text + "(beam %.3f %.3f %.3f)" % (x, y, math.degrees(theta))).encode("ascii"))
        await self.writer.drain()
        self.motion.restart(beamed=True)
        await self.read()
        for _ in range(int(round(settle_s / DT))):
            await self.cycle()

    async def place(self, x: float, y: float, z: float, quat) -> None:
        """The monitor's move3d (a scene set-up, never part of a motion)."""
        cmd = "(agent (unum %d) (team %s) (move3d %.3f %.3f %.3f %.4f %.4f %.4f %.4f))" % (
            self.agent.unum, self.agent.team, x, y, z, *quat)
        write_frame(self.monitor, cmd.encode("ascii"))
        await self.monitor.drain()

    @property
    def yaw(self) -> float:
        return yaw_of_quaternion(self.quat)

    @property
    def fallen(self) -> bool:
        return torso_up_z(self.quat) < _FALL_COS or self.pos[2] < 0.35


def _beams(rng: np.random.Generator):
    """A beam in the own half, clear of the goal."""
    return (float(rng.uniform(-9.0, -3.0)), float(rng.uniform(-4.0, 4.0)), float(rng.uniform(-math.pi, math.pi)))


async def _walk_for(b: Bench, schedule, seconds: float):
    """Walk ``schedule(t)`` for ``seconds``; returns per-cycle truth (t, x, y, yaw, cmd) and whether it fell."""
    n = int(round(seconds / DT))
    rows = []
    fell = False
    for k in range(n):
        cmd = schedule(k * DT)
        await b.cycle(cmd)
        rows.append((k * DT, b.pos[0], b.pos[1], b.yaw, *cmd))
        if b.fallen:
            fell = True
            break
    return np.array(rows), fell


def _body_velocity(rows: np.ndarray, t0: float, t1: float) -> tuple[float, float, float]:
    """Mean (vx, vy, ω) over [t0, t1] in the robot's mean heading frame (m/s, m/s, rad/s)."""
    sel = (rows[:, 0] >= t0 - 1e-9) & (rows[:, 0] <= t1 + 1e-9)
    r = rows[sel]
    if len(r) < 2:
        return (float("nan"),) * 3
    yaw = np.unwrap(r[:, 3])
    dt = r[-1, 0] - r[0, 0]
    dx, dy = r[-1, 1] - r[0, 1], r[-1, 2] - r[0, 2]
    h = float(np.mean(yaw))
    c, s = math.cos(h), math.sin(h)
    return (c * dx + s * dy) / dt, (-s * dx + c * dy) / dt, (yaw[-1] - yaw[0]) / dt


async def constant(b: Bench, rng, cmd, seconds: float, runs: int) -> dict:
    out = {"runs": runs, "falls": 0, "command": list(cmd), "velocity": []}
    for _ in range(runs):
        await b.beam(*_beams(rng))
        rows, fell = await _walk_for(b, lambda t: cmd, seconds)
        out["falls"] += int(fell)
        if not fell:
            out["velocity"].append(_body_velocity(rows, seconds - 10.0, seconds - DT))
        await b.beam(*_beams(rng), settle_s=0.5)
    v = np.array(out.pop("velocity")) if out["falls"] < runs else np.full((1, 3), np.nan)
    out["mean_velocity"] = [None if math.isnan(x) else round(float(x), 4) for x in np.mean(v, axis=0)]
    return out


def random_schedule(rng: np.random.Generator, seconds: float, profile: dict):
    """A new command every 1-3 s, uniform within the profile's box (the walk scales it into its bound)."""
    times, cmds, t = [], [], 0.0
    while t < seconds:
        times.append(t)
        cmds.append((float(rng.uniform(profile["vx_min"], profile["vx_max"])),
                     float(rng.uniform(-profile["vy_max"], profile["vy_max"])),
                     float(rng.uniform(-profile["omega_max"], profile["omega_max"]))))
        t += float(rng.uniform(1.0, 3.0))
    times_a = np.array(times)

    def f(tt: float):
        return cmds[int(np.searchsorted(times_a, tt, side="right")) - 1]

    f.times = times  # type: ignore[attr-defined]
    return f


async def random_commands(b: Bench, rng, seconds: float, runs: int, profile: dict) -> dict:
    falls, errors = 0, []
    for _ in range(runs):
        await b.beam(*_beams(rng))
        sched = random_schedule(rng, seconds, profile)
        rows, fell = await _walk_for(b, sched, seconds)
        falls += int(fell)
        changes = np.array(sched.times)
        sq = []
        for t0 in np.arange(0.0, rows[-1, 0] - 1.0, 1.0):
            if np.any((changes > t0 - 1.0) & (changes <= t0 + 1.0)) and t0 > 0.0:
                continue
            v = _body_velocity(rows, t0, t0 + 1.0)
            c = b.motion.walk.scaled(*sched(t0 + 0.5))
            sq.append((v[0] - c[0]) ** 2 + (v[1] - c[1]) ** 2)
        if sq:
            errors.append(math.sqrt(float(np.mean(sq))))
    return {"runs": runs, "falls": falls, "seconds": seconds,
            "tracking_error_mps": round(float(np.mean(errors)), 4) if errors else None}


async def goto(b: Bench, rng, runs: int, profile: dict) -> dict:
    from services.coordinator.skeleton_behaviour import BehaviourParams, walk_to

    params = BehaviourParams(max_speed=profile["vx_max"], max_turn=profile["omega_max"])
    falls, pos_err, head_err, times = 0, [], [], []
    for _ in range(runs):
        x0, y0, th0 = _beams(rng)
        await b.beam(x0, y0, th0)
        d = float(rng.uniform(3.0, 6.0))
        a = float(rng.uniform(-math.pi, math.pi))
        tx, ty, tth = b.pos[0] + d * math.cos(a), b.pos[1] + d * math.sin(a), float(rng.uniform(-math.pi, math.pi))
        fell, reached = False, None
        for k in range(int(30.0 / DT)):
            pose = Pose(AGENT, 0, float(b.pos[0]), float(b.pos[1]), b.yaw)
            if math.hypot(tx - pose.x, ty - pose.y) < 0.05 and abs(wrap_angle(tth - pose.theta)) < math.radians(5.0):
                reached = k * DT
                break
            await b.cycle(walk_to(pose, tx, ty, tth, params))
            if b.fallen:
                fell = True
                break
        falls += int(fell)
        if fell:
            continue
        for _ in range(int(1.0 / DT)):
            await b.cycle()
        pos_err.append(math.hypot(tx - b.pos[0], ty - b.pos[1]))
        head_err.append(abs(math.degrees(wrap_angle(tth - b.yaw))))
        times.append(reached if reached is not None else 30.0)
    med = (lambda v: round(float(np.median(v)), 3) if v else None)
    return {"runs": runs, "falls": falls, "position_error_m": med(pos_err), "heading_error_deg": med(head_err),
            "time_s": med(times), "reached": sum(1 for t in times if t < 30.0)}


async def kick(b: Bench, rng, trials: int, ball: dict, speed_mps: float, placed: bool = False) -> dict:
    """Walked-in kicks (module docstring); ``placed``: the ball put at the kick spot of the standing robot
    instead (the kick alone, without the approach)."""
    from services.coordinator.skeleton_behaviour import BehaviourParams, walk_to
    from services.motion import kick as K

    core = b.motion
    prof = core.profile()
    params = BehaviourParams(max_speed=prof["vx_max"], max_turn=prof["omega_max"])
    spot = K.kick_spot(0.0, K.LEFT, core.kick.p, core.walk)
    speed = min(max(speed_mps, K.min_speed_mps(core.kick.p)), K.max_speed_mps(core.kick.p))
    radius = K.ball_radius()
    ok, dists, dirs, falls, reached = 0, [], [], 0, 0
    for _ in range(trials):
        x0, y0, aim = float(rng.uniform(-8.0, -4.0)), float(rng.uniform(-3.0, 3.0)), float(rng.uniform(-0.5, 0.5))
        await b.beam(x0, y0, aim)
        if placed:
            aim = b.yaw
            d, off = spot
        else:
            d = float(rng.uniform(1.5, 2.5))
            off = float(rng.uniform(-0.4, 0.4))
        bx = b.pos[0] + d * math.cos(aim) - off * math.sin(aim)
        by = b.pos[1] + d * math.sin(aim) + off * math.cos(aim)
        write_frame(b.monitor, ("(ball (pos %.3f %.3f %.3f) (vel 0 0 0))" % (bx, by, radius)).encode())
        await b.monitor.drain()
        for _ in range(10):
            await b.cycle()
        bx, by = ball.get("pos", (bx, by, radius))[:2]
        # the torso's target: the ball at the left foot's spot, facing the aim
        c, s_ = math.cos(aim), math.sin(aim)
        tx, ty = bx - (c * spot[0] - s_ * spot[1]), by - (s_ * spot[0] + c * spot[1])
        fell, at_spot, t_end = False, placed, b.time_s + 30.0
        while not at_spot and not fell and b.time_s < t_end:
            # walk in, stop, and look again: the walk steps on while it decelerates (5-12 cm at the
            # approach's speed), so the spot is checked standing still
            hist = []
            for _ in range(int(25.0 / DT)):
                pose = Pose(AGENT, 0, float(b.pos[0]), float(b.pos[1]), b.yaw)
                hist.append((pose.x, pose.y))
                # where the robot stands once stopped: it walks on for about STOP_LEAD_S at its speed
                vx, vy = ((hist[-1][0] - hist[-13][0]) / (12 * DT), (hist[-1][1] - hist[-13][1]) / (12 * DT)) if len(hist) > 13 else (0.0, 0.0)
                px, py = pose.x + vx * STOP_LEAD_S, pose.y + vy * STOP_LEAD_S
                if math.hypot(tx - px, ty - py) < 0.02 and abs(wrap_angle(aim - pose.theta)) < math.radians(4.0):
                    break
                await b.cycle(walk_to(pose, tx, ty, aim, params, face_travel_beyond_m=0.6))
                if b.fallen:
                    fell = True
                    break
            for _ in range(int(3.0 / DT)):
                if fell or core.walk.standing:
                    break
                await b.cycle((0.0, 0.0, 0.0))
            c2, s2 = math.cos(b.yaw), math.sin(b.yaw)
            rx, ry = bx - b.pos[0], by - b.pos[1]
            ex, ey = c2 * rx + s2 * ry - spot[0], -s2 * rx + c2 * ry - spot[1]
            at_spot = abs(ex) <= KICK_SPOT_TOLERANCE_M[0] and abs(ey) <= KICK_SPOT_TOLERANCE_M[1] \
                and abs(wrap_angle(aim - b.yaw)) < math.radians(5.0)
        if not at_spot or fell:
            falls += int(fell)
            continue
        reached += 1
        start = ball.get("pos", (bx, by, radius))[:2]
        for _ in range(int(3.0 / DT)):  # stop, then the kick starts
            await b.cycle((0.0, 0.0, 0.0), kick=(speed, 0.0), kick_foot=K.LEFT)
            if core.state == "kick":
                break
        if DEBUG_KICK:
            c2, s2 = math.cos(b.yaw), math.sin(b.yaw)
            rx, ry = start[0] - b.pos[0], start[1] - b.pos[1]
            print("kick start: ball in robot frame", round(c2 * rx + s2 * ry, 3), round(-s2 * rx + c2 * ry, 3),
                  "yaw err deg", round(math.degrees(wrap_angle(aim - b.yaw)), 1), "spot", spot, flush=True)
        last, still = start, 0
        for _ in range(int(12.0 / DT)):
            await b.cycle()
            pos = ball.get("pos", start)[:2]
            still = still + 1 if math.hypot(pos[0] - last[0], pos[1] - last[1]) < 0.002 else 0
            last = pos
            if core.state == "walk" and still > 25:
                break
        fell = b.fallen
        falls += int(fell)
        dx, dy = last[0] - start[0], last[1] - start[1]
        dist = math.hypot(dx, dy)
        err = abs(math.degrees(wrap_angle(math.atan2(dy, dx) - aim))) if dist > 0.05 else 180.0
        dists.append(dist)
        dirs.append(err)
        ok += int(dist >= 2.0 and err <= 20.0 and not fell)
    med = (lambda v: round(float(np.median(v)), 3) if v else None)
    return {"trials": trials, "reached_spot": reached, "success_fraction": round(ok / trials, 3) if trials else None,
            "distance_m": med(dists), "direction_error_deg": med(dirs), "falls": falls,
            "speed_mps": round(speed, 3), "max_speed_mps": round(K.max_speed_mps(core.kick.p), 3),
            "duration_s": round(K.duration_s(core.kick.p, speed), 3),
            "spot_m": [round(spot[0], 4), round(spot[1], 4)],
            "contact_s": round(_contact_s(core.kick.p, speed), 3)}


def _contact_s(params, speed_mps: float) -> float:
    """Seconds from a kick's start to the end of its swing (the foot through the ball)."""
    before = sum(max(1, round(float(f["s"]) / DT)) for f in params.frames[:params.swing]) * DT
    return before + params.swing_s(speed_mps)


async def getup(b: Bench, rng, side: str, trials: int, stand_z: float) -> dict:
    ok, secs = 0, []
    for _ in range(trials):
        x, y, th = _beams(rng)
        await b.beam(x, y, th)
        # lying: the torso turned ±90 deg about its own y axis (face down: +90), then by th about z
        p = math.pi / 2 if side == "front" else -math.pi / 2
        cz, sz, cp, sp = math.cos(th / 2), math.sin(th / 2), math.cos(p / 2), math.sin(p / 2)
        quat = (cz * cp, -sz * sp, cz * sp, sz * cp)
        await b.place(x, y, 0.25, quat)
        t_place = b.time_s
        up_since = None
        done = None
        for _ in range(int((GROUND_LIMIT_S + 1.0) / DT)):
            await b.cycle()
            standing = torso_up_z(b.quat) > math.cos(math.radians(25.0)) and b.pos[2] > 0.85 * stand_z
            if standing and b.time_s - t_place > 0.5:
                up_since = b.time_s if up_since is None else up_since
                if b.time_s - up_since >= 1.0:
                    done = up_since - t_place
                    break
            else:
                up_since = None
            if b.time_s - t_place > GROUND_LIMIT_S:
                break
        if done is not None:
            ok += 1
            secs.append(done)
    return {"trials": trials, "success_fraction": round(ok / trials, 3) if trials else None,
            "median_s": round(float(np.median(secs)), 2) if secs else None}


async def _run(args, aport: int, mport: int) -> dict:
    from services.motion.core import MotionCore
    from services.motion.live import open_monitor

    ball: dict = {}
    monitor, mtask = await open_monitor(mport, ball=ball)
    reader, writer = await asyncio.open_connection("127.0.0.1", aport)
    motion = MotionCore()
    profile = motion.profile()
    rng = np.random.default_rng(args.seed)
    try:
        write_frame(writer, f"(init T1 {TEAM} {AGENT.unum})".encode())
        await writer.drain()
        b = Bench(reader, writer, monitor, motion)
        await b.read()
        await b.beam(-5.0, 0.0, 0.0, settle_s=2.0)
        stand_z = float(b.pos[2])
        out: dict = {"robot": "T1", "server": "rcssservermj (sync)", "seed": args.seed, "profile": profile,
                     "standing_torso_z_m": round(stand_z, 3), "scenarios": {}}
        sc = out["scenarios"]
        t0 = time.monotonic()
        n = args.runs
        if n:
            for name, cmd in (("forward", (profile["vx_max"], 0.0, 0.0)), ("backward", (profile["vx_min"], 0.0, 0.0)),
                              ("sideways", (0.0, profile["vy_max"], 0.0)), ("turn", (0.0, 0.0, profile["omega_max"]))):
                r = await constant(b, rng, cmd, args.constant_s, n)
                v = r["mean_velocity"]
                if name == "turn":
                    r["turn_dps"] = None if v[2] is None else round(math.degrees(v[2]), 2)
                else:
                    axis = v[1] if name == "sideways" else v[0]
                    r["speed_mps"] = None if axis is None else round(abs(axis), 4)
                sc[name] = r
        if args.random_runs:
            sc["random_commands"] = await random_commands(b, rng, args.random_s, args.random_runs, profile)
        if args.goto_runs:
            sc["goto"] = await goto(b, rng, args.goto_runs, profile)
        if motion.kick is None:
            out["kick"] = None
            out["kick_unavailable"] = motion.kick_error or "the motion core has no kick"
        elif args.kick_trials:
            out["kick"] = await kick(b, rng, args.kick_trials, ball, args.kick_speed)
            out["kick"]["placed"] = await kick(b, rng, args.kick_trials, ball, args.kick_speed, placed=True)
        if args.getup_trials:
            out["getup"] = {side: await getup(b, rng, side, args.getup_trials, stand_z) for side in ("front", "back")}
        cpu = np.array(b.cpu_s) * 1e3
        out["motion_ms_per_cycle"] = round(float(np.mean(cpu)), 4)
        out["motion_ms_p99"] = round(float(np.percentile(cpu, 99)), 4)
        out["cycles"] = len(cpu)
        out["motion_falls"], out["motion_getups"] = motion.falls, motion.getups
        out["wall_s"] = round(time.monotonic() - t0, 1)
        return out
    finally:
        writer.close()
        monitor.close()
        mtask.cancel()
        try:
            await mtask
        except (asyncio.CancelledError, Exception):
            pass


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="apollo3d bench walk", description=__doc__.split("\n\n")[0])
    p.add_argument("--server", default="rcssservermj", choices=("rcssservermj",),
                   help="the live server (rcssservermj; the Nao on rcssserver3d has no walk of ours yet)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--runs", type=int, default=2, help="runs of each constant command (forward, backward, sideways, turn)")
    p.add_argument("--constant-s", type=float, default=12.0)
    p.add_argument("--random-runs", type=int, default=20)
    p.add_argument("--random-s", type=float, default=20.0)
    p.add_argument("--goto-runs", type=int, default=3)
    p.add_argument("--getup-trials", type=int, default=5, help="trials from the front and from the back each")
    p.add_argument("--kick-trials", type=int, default=10, help="walked-in kicks of a still ball")
    p.add_argument("--kick-speed", type=float, default=3.5,
                   help="the launch speed asked (m/s; clamped to the kick's range): the kick's offline "
                        "trials are most accurate near 3.5 m/s, the fastest one rolls farther but off line")
    p.add_argument("--json", action="store_true", help="print the JSON object on one line")
    p.add_argument("--write-profile", action="store_true",
                   help="write the measured figures as the robot's motion profile (shared/profiles/t1.json), "
                        "which the coordinator and the embedded world use")
    return p


def run(argv: list[str] | None = None) -> dict:
    """Parse ``argv``, run the benchmark on a fresh server, print the JSON object (one line with ``--json``) and return it."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.constant_s < 11.0:
        parser.error(f"--constant-s must be at least 11 s (speeds are sustained over the last 10 s), got {args.constant_s}")
    for name in ("runs", "random_runs", "goto_runs", "getup_trials", "kick_trials"):
        if getattr(args, name) < 0:
            parser.error(f"--{name.replace('_', '-')} must be >= 0")
    try:
        import rcsssmj  # noqa: F401

        from services.motion.live import sync_server
    except ImportError as exc:
        raise SystemExit(f"bench walk needs rcssservermj and mujoco: pip install -e '.[mujoco]' ({exc})") from None
    with sync_server() as (aport, mport):
        out = asyncio.run(_run(args, aport, mport))
    if args.write_profile:
        out["profile_written"] = str(write_profile(out, argv))
    print(json.dumps(out) if args.json else json.dumps(out, indent=2))
    return out


def profile_of(result: dict, argv: list[str] | None = None):
    """The capability profile (:class:`shared.motion_profile.MotionProfile`) a benchmark result measured."""
    import datetime as dt
    import subprocess

    from shared.motion_profile import MotionProfile

    sc = result["scenarios"]
    figure = {"forward": "speed_mps", "backward": "speed_mps", "sideways": "speed_mps", "turn": "turn_dps"}
    need = [k for k, f in figure.items() if (sc.get(k) or {}).get(f) is None]
    if need:
        raise ValueError(f"a profile needs every constant scenario walked without falling in at least one run; missing: {need}")
    prof = result["profile"]
    getup = result.get("getup") or {}
    # the kick's own figures: with the ball at its spot (the walk's stop is not yet precise enough to
    # put it there by walking: kick.success_fraction says how often that works)
    kick = (result.get("kick") or {}).get("placed") or {}
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    return MotionProfile(
        robot=result["robot"],
        forward_mps=sc["forward"]["speed_mps"],
        backward_mps=sc["backward"]["speed_mps"],
        sideways_mps=sc["sideways"]["speed_mps"],
        turn_rps=round(math.radians(sc["turn"]["turn_dps"]), 4),
        accel_mps2=prof["acc_x"],
        turn_accel_rps2=prof["acc_omega"],
        getup_front_s=(getup.get("front") or {}).get("median_s"),
        getup_back_s=(getup.get("back") or {}).get("median_s"),
        # the speed the figures were measured at (the kick's fastest rolls farther but less straight)
        kick_max_speed_mps=kick.get("speed_mps") if kick.get("success_fraction") else None,
        kick_distance_m=kick.get("distance_m") if kick.get("success_fraction") else None,
        kick_duration_s=kick.get("duration_s") if kick.get("success_fraction") else None,
        kick_spot_m=tuple(kick["spot_m"]) if kick.get("success_fraction") else None,
        kick_contact_s=kick.get("contact_s") if kick.get("success_fraction") else None,
        measured_by={"command": "apollo3d bench walk " + " ".join(argv or []), "seed": result["seed"],
                     "server": result["server"], "date": dt.date.today().isoformat(), "commit": commit},
    )


def write_profile(result: dict, argv: list[str] | None = None):
    from shared.motion_profile import profile_path

    profile = profile_of(result, argv)
    path = profile_path(profile.robot)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(profile.to_dict(), indent=2) + "\n")
    return path


if __name__ == "__main__":
    run()
