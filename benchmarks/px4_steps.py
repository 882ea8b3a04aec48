"""The replica against real PX4 SITL on the same rate-step sequence (issue 20 item 5).

    .venv/bin/python benchmarks/px4_steps.py --px4 ~/PX4-Autopilot/build/px4_sitl_default

The same plant (mission/wall.toml's vehicle and [px4] gains, the wall far away) is flown twice
by this script acting as a bare offboard: once with the in-plant replica (`aerotool plant
--lockstep`), once with the user's PX4 SITL (`aerotool plant --autopilot px4` + PX4 as fly
starts it, aerotool.px4sitl). Both get the same SET_ATTITUDE_TARGET sequence on the sample
clock: zero thrust until armed in OFFBOARD, a climb (thrust 0.55 for 1.5 s), hover thrust
(MPC_THR_HOVER), then body-rate steps of +-STEP rad/s for 0.25 s each on roll, pitch, yaw.
Reported from each plant's /truth: the body rate's rise time (10 -> 90 % of the step), overshoot
and the RMS difference replica - PX4 over each step window (aligned on the step's start); from
PX4's run also the motor commands (/plant/motors) in hover and their spread in the steps. The
replica's motor commands are not logged on this branch (no SERVO_OUTPUT_RAW stream).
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


def schedule(t_s: float, hover: float):
    """(rates FRD rad/s, thrust) at t_s after the mission start (armed, OFFBOARD)."""
    if t_s < CLIMB_S:
        return (0.0, 0.0, 0.0), 0.55
    t = t_s - CLIMB_S - SETTLE_S
    r = [0.0, 0.0, 0.0]
    if t >= 0:
        k, rem = divmod(t, 4 * STEP_S)
        k = int(k)
        if k < 3:
            if rem < STEP_S:
                r[k] = STEP
            elif rem < 2 * STEP_S:
                r[k] = -STEP
    return tuple(r), hover


def step_start_s(axis: int) -> float:
    return CLIMB_S + SETTLE_S + axis * 4 * STEP_S


def end_s() -> float:
    return CLIMB_S + SETTLE_S + 3 * 4 * STEP_S + 0.5


def fly(n: int, sysid: int, hover: float, sync_plant: bool) -> float:
    """Answer every ODOMETRY on 14540 + n with the schedule; returns the start time (s)."""
    from wirelog import dialect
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
    t0 = None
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
        for m in parser.parse_buffer(data) or []:
            if m.get_srcSystem() != sysid:
                continue
            t = m.get_type()
            if t == "HEARTBEAT" and m.get_srcComponent() == 1:
                armed = bool(m.base_mode & 128)
                offboard = (m.custom_mode >> 16) & 0xFF == 6
            elif t == "ODOMETRY":
                ts = m.time_usec * 1e-6
                out = []
                if not asked:
                    asked = True
                    out.append(mod.MAVLink_command_long_message(
                        sysid, 1, 511, 0, 331, 10000, 0, 0, 0, 0, 0))
                if armed and offboard and t0 is None:
                    t0 = ts
                if t0 is None:
                    rates, thr = (0.0, 0.0, 0.0), 0.0
                    if ts - last_cmd > 0.5:
                        last_cmd = ts
                        out.append(mod.MAVLink_command_long_message(
                            sysid, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0))
                        out.append(mod.MAVLink_command_long_message(
                            sysid, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
                else:
                    rates, thr = schedule(ts - t0, hover)
                    if ts - t0 > end_s():
                        sock.close()
                        ft.close()
                        return t0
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
    from mission.model import load_mission

    m = load_mission(mission)
    n = pick_px4_instance()
    log = tmp / ("px4.mcap" if px4 else "replica.mcap")
    cmd = [sys.executable, "-m", "aerotool.cli", "plant", str(mission), "--lockstep",
           "--instance", str(n), "--log", str(log), "--quiet"]
    if px4:
        cmd[4:4] = ["--autopilot", "px4"]
    plant = subprocess.Popen(cmd, cwd=ROOT)
    proc = None
    try:
        if px4:
            proc = px4sitl.start(Path(px4), tmp / "px4", n, m)
            o = m.origin
            px4sitl.wait_ready(n, 90, lambda: None, (o.lat_deg, o.lon_deg, o.alt_amsl_m))
        t0 = fly(n, n + 1 if px4 else 1, m.px4.MPC_THR_HOVER, bool(px4))
    finally:
        plant.send_signal(signal.SIGTERM)
        plant.wait(30)
        px4sitl.stop(proc)
    return log, t0


def analyse(log: Path, t0: float):
    from wirelog.log import read_log
    tr = np.array([(r.message["t_s"], *r.message["body_rates_frd_rad_s"])
                   for r in read_log(log, topics=["/truth"])])
    mot = [(r.message["t_s"], *r.message["commands"])
           for r in read_log(log, topics=["/plant/motors"])]
    return tr, (np.array(mot) if mot else None), t0


def metrics(tr, t0, axis):
    ts = t0 + step_start_s(axis)
    tt = np.arange(0.0, 2 * STEP_S, 0.002)
    w = np.interp(ts + tt, tr[:, 0], tr[:, 1 + axis])
    up = w[tt < STEP_S]
    t10 = next((tt[i] for i, v in enumerate(up) if v >= 0.1 * STEP), math.nan)
    t90 = next((tt[i] for i, v in enumerate(up) if v >= 0.9 * STEP), math.nan)
    return {"rise_ms": (t90 - t10) * 1000, "overshoot_pct": (up.max() / STEP - 1) * 100,
            "curve": w}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--px4", default=os.environ.get("AEROTOOL_PX4"))
    ap.add_argument("--imu", type=int, default=None,
                    help="[simulator] imu_rate_hz (default: wall.toml's 200)")
    ap.add_argument("--ratemax", type=int, default=None,
                    help="[px4] IMU_GYRO_RATEMAX for both (default: wall.toml's 500; PX4 runs "
                         "its rate loop at most at the simulator's IMU rate, 200 Hz)")
    args = ap.parse_args()
    if not args.px4:
        print("px4_steps: give --px4 DIR or set AEROTOOL_PX4", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="px4_steps_") as td:
        tmp = Path(td)
        text = (ROOT / "mission" / "wall.toml").read_text().replace(
            "point_ned_m = [1.0, 0.0, 0.0]", "point_ned_m = [30.0, 0.0, 0.0]")
        if args.imu:
            text = text.replace("imu_rate_hz = 200", f"imu_rate_hz = {args.imu}")
            text = text.replace("[px4]\n", f"[px4]\n# --imu\n", 1)
        if args.ratemax:
            text = text.replace("IMU_GYRO_RATEMAX = 500", f"IMU_GYRO_RATEMAX = {args.ratemax}")
        mission = tmp / "steps.toml"
        mission.write_text(text)
        res = {}
        for name, px4 in (("replica", None), ("px4", args.px4)):
            log, t0 = run(px4, tmp, mission)
            res[name] = analyse(log, t0)
    print(f"rate steps +-{STEP:g} rad/s, {STEP_S * 1000:g} ms each; body rates from /truth")
    print("| axis | replica rise ms | PX4 rise ms | replica overshoot % | PX4 overshoot % "
          "| RMS replica - PX4 rad/s |")
    print("|---|---|---|---|---|---|")
    for k, ax in enumerate(AXES):
        a = metrics(res["replica"][0], res["replica"][2], k)
        b = metrics(res["px4"][0], res["px4"][2], k)
        d = float(np.sqrt(np.mean((a["curve"] - b["curve"]) ** 2)))
        print(f"| {ax} | {a['rise_ms']:.0f} | {b['rise_ms']:.0f} | {a['overshoot_pct']:.1f} "
              f"| {b['overshoot_pct']:.1f} | {d:.3f} |")
    mot, t0 = res["px4"][1], res["px4"][2]
    if mot is not None:
        hov = mot[(mot[:, 0] > t0 + CLIMB_S + 0.5) & (mot[:, 0] < t0 + CLIMB_S + SETTLE_S)]
        print(f"PX4 motor commands in hover: {np.round(hov[:, 1:].mean(0), 4).tolist()} "
              f"(mean); in the steps: min {mot[mot[:, 0] > t0 + CLIMB_S + SETTLE_S, 1:].min():.3f}"
              f", max {mot[mot[:, 0] > t0 + CLIMB_S + SETTLE_S, 1:].max():.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
