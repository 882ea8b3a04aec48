"""The replica against real PX4 SITL on the same rate-step and attitude-step sequences (issue 20 item 5).

    .venv/bin/python benchmarks/px4_steps.py --px4 ~/PX4-Autopilot/build/px4_sitl_default

The same plant (mission/wall.toml's vehicle and [px4] gains, the wall far away) is flown twice
by this script acting as a bare offboard: once with the in-plant replica (`aerotool plant
--lockstep`), once with the user's PX4 SITL (`aerotool plant --autopilot px4` + PX4 as fly
starts it, aerotool.px4sitl). Both get the same SET_ATTITUDE_TARGET sequence on the sample
clock: zero thrust until armed in OFFBOARD, a climb (thrust 0.55 for 1.5 s), hover thrust
(MPC_THR_HOVER), then body-rate steps of +-STEP rad/s for 0.25 s each on roll, pitch, yaw
(SET_ATTITUDE_TARGET type_mask 128: rates and thrust), then attitude steps of ATT_STEP_DEG on roll
and pitch for ATT_STEP_S each and back to level, at the heading the vehicle has when they start
(type_mask 7: attitude and thrust, rates ignored: PX4's mc_att_control flies them). Reported
from each plant's /truth: the rise time (10 -> 90 % of the step: the body rate for rate steps,
the roll / pitch angle for attitude steps), overshoot, and the RMS difference replica - PX4 over
each step window (aligned on the step's start) of the body rates and of the four motor commands
(/plant/motors: PX4's plant logs it as the simulator, the replica with `--log-motors`).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

STEP = 1.0                 # rad/s
STEP_S = 0.25
CLIMB_S, SETTLE_S = 1.5, 1.0
AXES = ("roll", "pitch", "yaw")
ATT_STEP_DEG = 10.0        # attitude steps: roll, then pitch, ATT_STEP_S each, then level again
ATT_STEP_S = 1.0
ATT_AXES = ("roll", "pitch")


def rates_end_s() -> float:
    return CLIMB_S + SETTLE_S + 3 * 4 * STEP_S


def att_step_start_s(axis: int) -> float:
    """When the attitude step on `axis` (0 roll, 1 pitch) starts (a level hold of ATT_STEP_S
    first)."""
    return rates_end_s() + ATT_STEP_S + axis * 2 * ATT_STEP_S


def schedule(t_s: float, hover: float):
    """(kind, value, thrust) at t_s after the mission start (armed, OFFBOARD): kind "rates",
    value the body rates FRD rad/s; or kind "attitude", value (roll, pitch) rad at the heading held
    since the attitude steps began."""
    if t_s < CLIMB_S:
        return "rates", (0.0, 0.0, 0.0), 0.55
    t = t_s - CLIMB_S - SETTLE_S
    r = [0.0, 0.0, 0.0]
    if t_s >= rates_end_s():
        a = [0.0, 0.0]
        for k in range(len(ATT_AXES)):
            t1 = att_step_start_s(k)
            if t1 <= t_s < t1 + ATT_STEP_S:
                a[k] = math.radians(ATT_STEP_DEG)
        return "attitude", tuple(a), hover
    if t >= 0:
        k, rem = divmod(t, 4 * STEP_S)
        k = int(k)
        if k < 3:
            if rem < STEP_S:
                r[k] = STEP
            elif rem < 2 * STEP_S:
                r[k] = -STEP
    return "rates", tuple(r), hover


def step_start_s(axis: int) -> float:
    return CLIMB_S + SETTLE_S + axis * 4 * STEP_S


def end_s() -> float:
    return att_step_start_s(len(ATT_AXES) - 1) + 2 * ATT_STEP_S + 0.5


def quat_rpy(roll: float, pitch: float, yaw: float) -> list:
    """wxyz of the ZYX Euler angles (body FRD -> NED)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def rpy_of(q) -> tuple:
    """ZYX Euler angles (roll, pitch, yaw) rad of a wxyz quaternion."""
    w, x, y, z = q
    return (math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
            math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))),
            math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


CLOCK_MESSAGES = ("ATTITUDE", "ATTITUDE_QUATERNION", "ATTITUDE_TARGET")
"""Streams stamped with the autopilot's latest IMU time (time_boot_ms): the clock an ODOMETRY's
stamp is compared with when it arrives (its age at the offboard)."""
AGES: list = []
"""The last flight's ODOMETRY ages at arrival, us (`fly`)."""


def fly(n: int, sysid: int, hover: float, sync_plant: bool, odometry_us: int = 10000) -> float:
    """Answer every ODOMETRY on 14540 + n with the schedule, ODOMETRY asked for every
    `odometry_us`; returns the start time (s)."""
    from aerotool.wire import dialect
    mod = dialect.module()
    mav = mod.MAVLink(None, srcSystem=255, srcComponent=190)
    parser = mod.MAVLink(None)
    parser.robust_parsing = True
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("0.0.0.0", 14540 + n))
    sock.settimeout(0.5)
    ft = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ft.bind(("0.0.0.0", 15540 + n))
    ft.setblocking(False)
    ft_peer = None
    peer = ("127.0.0.1", 14580 + n)
    sock.sendto(mod.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3).pack(mav), peer)
    t0 = yaw0 = t0_us = None
    latest_us, ages_us = 0, []
    AGES.clear()
    armed = offboard = False
    last_cmd = -1e9
    asked = False
    wall_end = time.monotonic() + 300
    while time.monotonic() < wall_end:
        try:
            data, addr = sock.recvfrom(65535)
        except socket.timeout:
            continue
        peer = addr
        try:
            while True:
                _, a = ft.recvfrom(65535)
                ft_peer = a
        except (BlockingIOError, OSError):
            pass
        msgs = [m for m in parser.parse_buffer(data) or [] if m.get_srcSystem() == sysid]
        for m in msgs:                 # the autopilot's clock, as far as this datagram says
            if m.get_type() in CLOCK_MESSAGES:
                latest_us = max(latest_us, int(m.time_boot_ms) * 1000)
        for m in msgs:
            t = m.get_type()
            if t == "HEARTBEAT" and m.get_srcComponent() == 1:
                armed = bool(m.base_mode & 128)
                offboard = (m.custom_mode >> 16) & 0xFF == 6
            elif t == "ODOMETRY":
                ts = m.time_usec * 1e-6
                if t0 is not None and latest_us > 0:
                    ages_us.append(latest_us - int(m.time_usec))
                out = []
                if not asked:
                    asked = True
                    out.append(mod.MAVLink_command_long_message(
                        sysid, 1, 511, 0, 331, odometry_us, 0, 0, 0, 0, 0))
                if armed and offboard and t0 is None:
                    t0, t0_us = ts, int(m.time_usec)
                if t0 is None:
                    rates, thr = (0.0, 0.0, 0.0), 0.0
                    if ts - last_cmd > 0.5:
                        last_cmd = ts
                        out.append(mod.MAVLink_command_long_message(
                            sysid, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0))
                        out.append(mod.MAVLink_command_long_message(
                            sysid, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
                else:
                    # on integer microseconds, + 1 us: the samples fall on the step edges
                    # (10 ms periods, 250 ms steps), and a float difference would put an edge's
                    # sample on either side by rounding (a 10 ms shift of one run's step: the
                    # 0.2 rad/s roll "difference" of session 6)
                    kind, val, thr = schedule((m.time_usec - t0_us + 1) * 1e-6, hover)
                    if ts - t0 > end_s():
                        sock.close()
                        ft.close()
                        AGES.extend(ages_us)
                        return t0
                    if kind == "attitude":
                        if yaw0 is None:
                            yaw0 = rpy_of(m.q)[2]     # the heading the steps keep
                        q = quat_rpy(val[0], val[1], yaw0)
                        out.append(mod.MAVLink_set_attitude_target_message(
                            int(m.time_usec // 1000), sysid, 1, 7, q, 0.0, 0.0, 0.0, thr))
                        sock.sendto(b"".join(x.pack(mav) for x in out), peer)
                        if sync_plant and ft_peer is not None:
                            ft.sendto(mod.MAVLink_timesync_message(
                                0, m.time_usec * 1000).pack(mav), ft_peer)
                        continue
                    rates = val
                out.append(mod.MAVLink_set_attitude_target_message(
                    int(m.time_usec // 1000), sysid, 1, 128, [1.0, 0.0, 0.0, 0.0],
                    rates[0], rates[1], rates[2], thr))
                sock.sendto(b"".join(x.pack(mav) for x in out), peer)
                if sync_plant and ft_peer is not None:
                    ft.sendto(mod.MAVLink_timesync_message(0, m.time_usec * 1000).pack(mav),
                              ft_peer)
    raise RuntimeError("timed out")


def run(px4: str | None, tmp: Path, mission: Path):
    from aerotool import px4sitl
    from aerotool.fly import pick_px4_instance
    from aerotool.mission.model import load_mission

    m = load_mission(mission)
    n = pick_px4_instance()
    log = tmp / ("px4.mcap" if px4 else "replica.mcap")
    cmd = [sys.executable, "-m", "aerotool.cli", "plant", str(mission), "--lockstep",
           "--instance", str(n), "--log", str(log), "--quiet"]
    if px4:
        cmd[4:4] = ["--autopilot", "px4"]
    else:
        cmd.append("--log-motors")
    plant = subprocess.Popen(cmd, cwd=ROOT)
    proc = None
    try:
        if px4:
            proc = px4sitl.start(Path(px4), tmp / "px4", n, m)
            o = m.origin
            px4sitl.wait_ready(n, 90, lambda: None, (o.lat_deg, o.lon_deg, o.alt_amsl_m))
        # sysid N + 1 (both). The replica logs /truth and /plant/motors once per control
        # period, the ODOMETRY interval: 2 ms (its IMU_GYRO_RATEMAX period) so its response is
        # sampled as finely as PX4's plant logs it (every 2 ms IMU period); PX4 streams ODOMETRY
        # at its EKF rate (10 ms) whatever is asked. The setpoints are held between samples, so
        # the schedule flown is the same.
        t0 = fly(n, n + 1, m.px4.MPC_THR_HOVER, bool(px4), 10000 if px4 else 2000)
    finally:
        plant.send_signal(signal.SIGTERM)
        plant.wait(30)
        px4sitl.stop(proc)
    return log, t0


def analyse(log: Path, t0: float):
    """(/truth rows: t, p, q, r, roll, pitch; /plant/motors rows: t, u0..u3; t0)."""
    from aerotool.runlog.log import read_log
    tr = np.array([(r.message["t_s"], *r.message["body_rates_frd_rad_s"],
                    *rpy_of(r.message["quaternion_wxyz"])[:2])
                   for r in read_log(log, topics=["/truth"])])
    mot = np.array([(r.message["t_s"], *r.message["commands"])
                    for r in read_log(log, topics=["/plant/motors"])])
    return tr, mot, t0


def half_ms(tt, y, size) -> float:
    """When the response first reaches half the step, ms after the step's sample."""
    i = np.where(y >= 0.5 * size)[0]
    return tt[i[0]] * 1000 if len(i) else math.nan


def rise_overshoot(tt, y, size, length):
    up = y[tt < length]
    t10 = next((tt[i] for i, v in enumerate(up) if v >= 0.1 * size), math.nan)
    t90 = next((tt[i] for i, v in enumerate(up) if v >= 0.9 * size), math.nan)
    return (t90 - t10) * 1000, (up.max() / size - 1) * 100


def window(res, start_s, length_s, col):
    """A /truth column (1-3 body rates, 4-5 roll/pitch) and the motor commands, resampled at
    0.5 ms over [start, start + length) after the run's t0 (both plants log every 2 ms)."""
    tr, mot, t0 = res[:3]
    tt = np.arange(0.0, length_s, 0.0005)
    y = np.interp(t0 + start_s + tt, tr[:, 0], tr[:, col])
    rates = np.stack([np.interp(t0 + start_s + tt, tr[:, 0], tr[:, c]) for c in (1, 2, 3)])
    u = np.stack([np.interp(t0 + start_s + tt, mot[:, 0], mot[:, c]) for c in (1, 2, 3, 4)])
    return tt, y, rates, u


def rms(a, b) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


def best_shift(ra, rb, start_s, length_s, col):
    """(shift ms, RMS, RMS of the four motor commands): PX4's response moved earlier by the
    shift (-5 .. 20 ms, 0.5 ms steps) that fits the replica's best over the window, and the
    RMS left at that shift: the part of the difference that is not a delay."""
    tt = np.arange(0.0, length_s, 0.0005)
    a = np.interp(ra[2] + start_s + tt, ra[0][:, 0], ra[0][:, col])
    best = (math.nan, math.inf, math.nan)
    for sh in np.arange(-0.005, 0.0201, 0.0005):
        b = np.interp(rb[2] + start_s + sh + tt, rb[0][:, 0], rb[0][:, col])
        r = rms(a, b)
        if r < best[1]:
            best = (sh * 1000, r, sh)
    ua = np.stack([np.interp(ra[2] + start_s + tt, ra[1][:, 0], ra[1][:, c]) for c in (1, 2, 3, 4)])
    ub = np.stack([np.interp(rb[2] + start_s + best[2] + tt, rb[1][:, 0], rb[1][:, c])
                   for c in (1, 2, 3, 4)])
    return best[0], best[1], rms(ua, ub)


def _step_pair(res, start_s, step_s, col, size):
    """The replica's and PX4's windows of one step (the step and the return, 2 step_s) and the
    table's shape cells: rise ms, 50 % at ms, overshoot %, replica then PX4 for each."""
    wa = window(res["replica"], start_s, 2 * step_s, col)
    wb = window(res["px4"], start_s, 2 * step_s, col)
    ra, oa = rise_overshoot(wa[0], wa[1], size, step_s)
    rb, ob = rise_overshoot(wb[0], wb[1], size, step_s)
    shape = (f"{ra:.0f} | {rb:.0f} | {half_ms(wa[0], wa[1], size):.0f} "
             f"| {half_ms(wb[0], wb[1], size):.0f} | {oa:.1f} | {ob:.1f}")
    return wa, wb, shape


def report(res) -> None:
    print(f"rate steps +-{STEP:g} rad/s, {STEP_S * 1000:g} ms each; body rates from /truth, "
          f"motor commands from /plant/motors; RMS over the +- step window ({2 * STEP_S:g} s)")
    print("| axis | replica rise ms | PX4 rise ms | replica 50 % at ms | PX4 50 % at ms "
          "| replica overshoot % | PX4 overshoot % "
          "| RMS rate (stepped axis) rad/s | RMS rates (3 axes) rad/s | RMS motors "
          "| PX4 later by ms (best fit) | RMS rate then | RMS motors then |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for k, ax in enumerate(AXES):
        wa, wb, shape = _step_pair(res, step_start_s(k), STEP_S, 1 + k, STEP)
        print(f"| {ax} | {shape} "
              f"| {rms(wa[1], wb[1]):.3f} | {rms(wa[2], wb[2]):.3f} | {rms(wa[3], wb[3]):.4f} "
              "| {:.1f} | {:.3f} | {:.4f} |".format(*best_shift(res["replica"], res["px4"],
                                                      step_start_s(k), 2 * STEP_S, 1 + k)))
    size = math.radians(ATT_STEP_DEG)
    print(f"attitude steps {ATT_STEP_DEG:g} deg, {ATT_STEP_S * 1000:g} ms, then level; angle "
          f"from /truth; RMS over the step and the return ({2 * ATT_STEP_S:g} s)")
    print("| axis | replica rise ms | PX4 rise ms | replica 50 % at ms | PX4 50 % at ms "
          "| replica overshoot % | PX4 overshoot % "
          "| RMS angle deg | RMS rates (3 axes) rad/s | RMS motors |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for k, ax in enumerate(ATT_AXES):
        wa, wb, shape = _step_pair(res, att_step_start_s(k), ATT_STEP_S, 4 + k, size)
        print(f"| {ax} | {shape} "
              f"| {math.degrees(rms(wa[1], wb[1])):.2f} | {rms(wa[2], wb[2]):.3f} "
              f"| {rms(wa[3], wb[3]):.4f} |")
    for name in ("replica", "px4"):
        a = np.array(res[name][3] or [0]) * 1e-3
        if name == "px4":           # (the replica's ATTITUDE is slower than its ODOMETRY)
            print(f"PX4's ODOMETRY age when it reaches the offboard (PX4's ATTITUDE clock - "
                  f"the stamp), ms: median {np.median(a):.1f}, 5-95 % "
                  f"{np.percentile(a, 5):.1f} .. {np.percentile(a, 95):.1f}")
    for name in ("replica", "px4"):
        mot, t0 = res[name][1], res[name][2]
        hov = mot[(mot[:, 0] > t0 + CLIMB_S + 0.5) & (mot[:, 0] < t0 + CLIMB_S + SETTLE_S)]
        steps = mot[mot[:, 0] > t0 + CLIMB_S + SETTLE_S, 1:]
        print(f"{name} motor commands in hover: {np.round(hov[:, 1:].mean(0), 4).tolist()} "
              f"(mean); in the steps: min {steps.min():.3f}, max {steps.max():.3f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--px4", default=os.environ.get("AEROTOOL_PX4"))
    ap.add_argument("--imu", type=int, default=None,
                    help="[simulator] imu_rate_hz (default: wall.toml's 500)")
    ap.add_argument("--ratemax", type=int, default=None,
                    help="[px4] IMU_GYRO_RATEMAX for both (default: wall.toml's 500; PX4 runs "
                         "its rate loop at most at the simulator's IMU rate)")
    ap.add_argument("--keep", default=None, metavar="DIR",
                    help="keep the two plant logs (replica.mcap, px4.mcap) and PX4's folder here")
    args = ap.parse_args()
    if not args.px4:
        print("px4_steps: give --px4 DIR or set AEROTOOL_PX4", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="px4_steps_") as td:
        tmp = Path(args.keep) if args.keep else Path(td)
        tmp.mkdir(parents=True, exist_ok=True)
        text = (ROOT / "mission" / "wall.toml").read_text().replace(
            "point_ned_m = [1.0, 0.0, 0.0]", "point_ned_m = [30.0, 0.0, 0.0]")
        # the replica's ODOMETRY (and so its control period, /truth, /plant/motors) every 2 ms:
        # sampled every 10 ms a 14 ms rise reads 17-18 ms (session 6's "16 against PX4's 12")
        text = text.replace('failsafe_action = "hold"',
                            'failsafe_action = "hold"\nekf_rate_hz = 500', 1)
        assert "ekf_rate_hz = 500" in text
        if args.imu:
            text = text.replace("imu_rate_hz = 500", f"imu_rate_hz = {args.imu}")
        if args.ratemax:
            text = text.replace("IMU_GYRO_RATEMAX = 500", f"IMU_GYRO_RATEMAX = {args.ratemax}")
        mission = tmp / "steps.toml"
        mission.write_text(text)
        res = {}
        for name, px4 in (("replica", None), ("px4", args.px4)):
            log, t0 = run(px4, tmp, mission)
            res[name] = (*analyse(log, t0), list(AGES))
    report(res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
