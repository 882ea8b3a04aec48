"""Issue 21 side by side: `aerotool plant` and, when AEROTOOL_PX4 points at a PX4 SITL build
(a px4_sitl_default folder with bin/px4 and etc/), PX4's own SIH quadrotor.

    python benchmarks/px4_side_by_side.py [--part probe|flight|both] [--seconds 6]

Each autopilot is started headless on its own instance (the plant on 11, PX4 on the first
free one from 9 down, in a fresh /tmp/px4-side-* folder that is kept: console.log, its ULog);
the client listens on its offboard port (14540 + N) with pymavlink. `--verbose` prints every
mode and text of the flight on stderr.

The ground probe (`--part probe`) reports: the HEARTBEAT (system id, base / custom mode), the
message types and their rates at default, ODOMETRY asked for at 250 Hz, AUTOPILOT_VERSION's
capabilities, REQUEST_PROTOCOL_VERSION's ack, DO_SET_MODE Offboard and arming while disarmed
without setpoints (acks and texts).

The flight (`--part flight`, see `flight`): offboard position hold at 5 m, a 10 deg roll step
in offboard attitude mode, back to the position, a 60 deg/s roll-rate pulse in offboard rate
mode, back to the position, the offboard stream stopped (PX4's COM_OBL_RC_ACT default), then
Land. The plant flies the SIH airframe (`sih_mission`: SIH's mass, inertia, rotor thrust and
torque, motor time constant, drag; PX4's default gains): SIH's parameters are left at their
defaults. Prints one markdown table per part.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pymavlink import mavutil

REPO = Path(__file__).resolve().parents[1]


def _start_px4(build: Path, n: int):
    work = Path(tempfile.mkdtemp(prefix="px4-side-"))
    env = dict(os.environ, PX4_SYS_AUTOSTART="10040")            # SIH quadrotor X
    log = open(work / "console.log", "w")
    proc = subprocess.Popen([str(build / "bin" / "px4"), "-d", "-i", str(n), "-w", str(work),
                             str(build / "etc")], cwd=work, env=env, stdout=log,
                            stderr=subprocess.STDOUT)
    proc.workdir = work
    return proc


def px4_truth(workdir: Path) -> dict:
    """The flight's steps in SIH's ground truth, from PX4's ULog (pyulog, when installed):
    PX4's ATTITUDE carries its estimate (the filtered, noisy gyro; EKF2's attitude), SIH logs
    the truth (vehicle_angular_velocity_groundtruth, vehicle_attitude_groundtruth). The steps
    are found in PX4's own setpoints (vehicle_rates_setpoint roll > 1 rad/s,
    vehicle_attitude_setpoint roll > 5 deg). {} without pyulog or a log."""
    try:
        from pyulog import ULog
    except ImportError:
        return {}
    logs = sorted(workdir.glob("log/*/*.ulg"), key=lambda q: q.stat().st_size)
    if not logs:
        return {}
    u = ULog(str(logs[-1]), ["vehicle_rates_setpoint", "vehicle_attitude_setpoint",
                             "vehicle_angular_velocity_groundtruth",
                             "vehicle_attitude_groundtruth"])
    d = {x.name: x.data for x in u.data_list if x.multi_id == 0}
    need = ("vehicle_rates_setpoint", "vehicle_attitude_setpoint",
            "vehicle_angular_velocity_groundtruth", "vehicle_attitude_groundtruth")
    if any(k not in d for k in need):
        return {}

    def roll_of(x, pre):
        w, a, b, c = (x[f"{pre}[{k}]"] for k in range(4))
        return [math.atan2(2 * (w[i] * a[i] + b[i] * c[i]), 1 - 2 * (a[i] ** 2 + b[i] ** 2))
                for i in range(len(w))]

    def first(ts, ys, limit):
        return next((t for t, y in zip(ts, ys) if y > limit), None)

    out = {}
    sp = d["vehicle_rates_setpoint"]
    t0 = first(sp["timestamp"], sp["roll"], 1.0)
    gt = d["vehicle_angular_velocity_groundtruth"]
    if t0 is not None:
        seg = [(t, y) for t, y in zip(gt["timestamp"], gt["xyz[0]"]) if t0 <= t <= t0 + 250_000]
        out["truth_rate_rise"], out["truth_rate_overshoot"] = rise_overshoot(
            [t * 1e-6 for t, _ in seg], [y for _, y in seg], 0.0, math.radians(60.0))
    asp = d["vehicle_attitude_setpoint"]
    t1 = first(asp["timestamp"], roll_of(asp, "q_d"), math.radians(5.0))
    ga = d["vehicle_attitude_groundtruth"]
    if t1 is not None:
        seg = [(t, y) for t, y in zip(ga["timestamp"], roll_of(ga, "q")) if t1 <= t <= t1 + 2e6]
        out["truth_step_rise"], out["truth_step_overshoot"] = rise_overshoot(
            [t * 1e-6 for t, _ in seg], [y for _, y in seg], 0.0, math.radians(10.0))
    return out


def _add_text(texts: list, x) -> None:
    """A STATUSTEXT: a new text, or the next chunk (chunk_seq > 0) of the last one."""
    if getattr(x, "chunk_seq", 0) and texts:
        texts[-1] += x.text
    else:
        texts.append(x.text)


def probe(port: int, seconds: float) -> dict:
    m = mavutil.mavlink_connection(f"udpin:0.0.0.0:{port}", source_system=255,
                                   source_component=190)
    recv_raw = m.recv_match
    last_hb = [0.0]

    def recv(**kw):          # a GCS HEARTBEAT every second: PX4's STATUSTEXT needs one
        now = time.monotonic()
        if now - last_hb[0] >= 1.0:         # (dropped until the autopilot's first datagram)
            last_hb[0] = now
            m.mav.heartbeat_send(6, 8, 0, 0, 4)
        return recv_raw(**kw)
    m.recv_match = recv
    hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=60)
    if hb is None:
        raise SystemExit(f"no HEARTBEAT on UDP {port} within 60 s")
    sysid = hb.get_srcSystem()
    out = {"sysid": sysid, "base_mode": hb.base_mode, "custom_mode": hb.custom_mode}
    end = time.monotonic() + 2.0                     # past the boot, reading all of it
    while time.monotonic() < end:
        m.recv_match(blocking=True, timeout=0.1)
    while m.recv_match(blocking=False) is not None:   # nothing buffered from before
        pass
    counts: dict[str, int] = {}
    texts: list[str] = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        x = m.recv_match(blocking=True, timeout=0.5)
        if x is None or x.get_srcSystem() != sysid:
            continue
        counts[x.get_type()] = counts.get(x.get_type(), 0) + 1
    out["rates"] = {k: v / seconds for k, v in sorted(counts.items())}

    def ack(cmd, *p, want=None, wait=3.0):
        p = list(p) + [0.0] * (7 - len(p))
        m.mav.command_long_send(sysid, 1, cmd, 0, *p)
        got, end = None, time.monotonic() + wait
        while time.monotonic() < end:
            x = m.recv_match(blocking=True, timeout=0.5)
            if x is None:
                continue
            if x.get_type() == "STATUSTEXT":
                _add_text(texts, x)
            if x.get_type() == "COMMAND_ACK" and x.command == cmd and got is None:
                got = x.result
            if want and x.get_type() == want:
                out[want] = x
            if got is not None and (not want or want in out):
                break
        return got

    out["odometry_250_ack"] = ack(511, 331.0, 4000.0)
    stamps, end = [], time.monotonic() + 2.0
    while time.monotonic() < end:
        x = m.recv_match(type="ODOMETRY", blocking=True, timeout=0.5)
        if x is not None:
            stamps.append(x.time_usec)
    out["odometry_250_hz"] = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-6) \
        if len(stamps) > 2 else 0.0
    out["av_ack"] = ack(512, 148.0, want="AUTOPILOT_VERSION")
    av = out.get("AUTOPILOT_VERSION")
    out["capabilities"] = av.capabilities if av else None
    out["protocol_ack"] = ack(519)
    out["offboard_disarmed_ack"] = ack(176, 1.0, 6.0)          # custom main mode 6: Offboard
    end = time.monotonic() + 2.5                       # the mode shown after it
    while time.monotonic() < end:
        x = m.recv_match(type=["HEARTBEAT", "STATUSTEXT"], blocking=True, timeout=0.5)
        if x is not None and x.get_type() == "STATUSTEXT":
            _add_text(texts, x)
        elif x is not None and x.get_srcSystem() == sysid and x.get_srcComponent() == 1:
            out["mode_after_offboard"] = mode_name(x.custom_mode)
    out["arm_ack"] = ack(400, 1.0)
    end = time.monotonic() + 1.5                       # its text may come after the ack
    while time.monotonic() < end:
        x = m.recv_match(type="STATUSTEXT", blocking=True, timeout=0.5)
        if x is not None:
            _add_text(texts, x)
    out["texts"] = texts[-2:]
    m.close()
    return out



# ------------------------------------------------------------------ the flight
# PX4 SIH's quadrotor X (simulator_sih/sih_params.c defaults, airframe 10040): the plant flies it
SIH_VEHICLE = {
    "mass_kg": 1.0,                          # SIH_MASS
    "inertia_kg_m2": [0.025, 0.025, 0.030],  # SIH_IXX, SIH_IYY, SIH_IZZ
    # SIH's roll / pitch moment: SIH_L_ROLL * SIH_T_MAX * (+-u0 +-u1 ...), rotors 0.2 m off
    # each axis, i.e. at 0.2 sqrt(2) from the centre on the diagonals (our quad X)
    "arm_radius_m": 0.2 * 2 ** 0.5,
    "max_thrust_n": 20.0,                    # 4 x SIH_T_MAX (5 N), linear in the command
    "motor_thrust_curve": 0.0,               # SIH: thrust = SIH_T_MAX u
    "rotor_km_m": 0.02,                      # SIH_Q_MAX / SIH_T_MAX = 0.1 / 5
    "motor_time_constant_s": 0.05,           # SIH_T_TAU
    "drag_n_s_m": 1.0,                       # SIH_KDV
    "angular_damping_nm_s_rad": 0.025,       # SIH_KDW
}
# PX4 main's defaults (mc_rate_control / mc_att_control params, rc.mc_defaults) as SIH flies them
SIH_PX4 = {
    "MC_ROLLRATE_P": 0.15, "MC_ROLLRATE_I": 0.2, "MC_ROLLRATE_D": 0.003,
    "MC_PITCHRATE_P": 0.15, "MC_PITCHRATE_I": 0.2, "MC_PITCHRATE_D": 0.003,
    "MC_YAWRATE_P": 0.2, "MC_YAWRATE_I": 0.1, "MC_YAWRATE_D": 0.0,
    "MC_YAW_TQ_CUTOFF": 2.0,
    "IMU_GYRO_RATEMAX": 250,                 # SIH's IMU is 250 Hz: PX4's rate loop runs at it
    "THR_MDL_FAC": 0.0,
}


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def sih_mission(path: Path) -> Path:
    """mission/field.toml (PX4 SITL's open field) with SIH's airframe and PX4's default gains:
    written to `path`."""
    import tomllib
    d = tomllib.loads((REPO / "mission" / "field.toml").read_text())
    d["mission"]["name"] = "field_sih"
    d["vehicle"].update(SIH_VEHICLE)
    d["px4"] = dict(SIH_PX4)               # MPC_THR_HOVER derived from the vehicle (0.4905)
    out = []
    for sec, kv in d.items():
        out.append(f"[{sec}]")
        out += [f"{k} = {_toml_value(v)}" for k, v in kv.items()]
        out.append("")
    path.write_text("\n".join(out))
    return path


MAIN_MODES = {1: "Manual", 2: "Altitude", 3: "Position", 5: "Acro", 6: "Offboard",
              7: "Stabilized"}
AUTO_MODES = {1: "Ready", 2: "Takeoff", 3: "Hold", 4: "Mission", 5: "RTL", 6: "Land",
              8: "Follow", 9: "Precland"}


def mode_name(custom_mode: int) -> str:
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    if main == 4:
        return AUTO_MODES.get(sub, f"Auto.{sub}")
    return MAIN_MODES.get(main, f"mode {custom_mode:#x}")


def _quat(roll: float, pitch: float, yaw: float):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def rise_overshoot(t, y, y0: float, y1: float):
    """10-90 % rise time (s) of y from y0 toward y1 and the overshoot beyond y1 (% of the step)."""
    step = y1 - y0
    frac = [(v - y0) / step for v in y]
    t10 = next((a for a, f in zip(t, frac) if f >= 0.1), None)
    t90 = next((a for a, f in zip(t, frac) if f >= 0.9), None)
    rise = t90 - t10 if t10 is not None and t90 is not None else math.nan
    return rise, 100.0 * (max(frac) - 1.0) if frac else math.nan


class Flight:
    """One pymavlink client: reads everything, keeps the autopilot's clock (ms since boot from
    ATTITUDE / LOCAL_POSITION_NED), sends setpoints at 50 Hz of wall time while a phase streams."""

    def __init__(self, port: int):
        self.m = mavutil.mavlink_connection(f"udpin:0.0.0.0:{port}", source_system=255,
                                            source_component=190)
        self.sysid = None
        self.t = 0.0                       # the autopilot's time, s
        self.att = []                      # (t, roll, rollspeed, pitch, yaw)
        self.pos = []                      # (t, x, y, z, vx, vy, vz)
        self.thrust = []                   # (t, ATTITUDE_TARGET thrust)
        self.modes = []                    # (t, name) on change
        self.texts = []                    # (t, text)
        self.armed = None
        self.arming = []                   # (t, armed) on change
        self.landed = []                   # (t, landed_state) on change
        self.acks = {}
        self.sender = None                 # () -> None, called at 50 Hz
        self.next_hb = 0.0

    def _mode(self, name: str) -> None:
        if not self.modes or self.modes[-1][1] != name:
            self.modes.append((self.t, name))

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        next_send = time.monotonic()
        while True:
            now = time.monotonic()
            if now >= self.next_hb:        # a GCS: PX4 sends STATUSTEXT only to a link that
                self.next_hb = now + 1.0   # heard a GCS HEARTBEAT within 2.5 s (STATUSTEXT.hpp)
                self.m.mav.heartbeat_send(6, 8, 0, 0, 4)
            if self.sender is not None and now >= next_send:
                self.sender()
                next_send = now + 0.02
            if now >= end:
                return
            x = self.m.recv_match(blocking=True, timeout=min(0.005, max(end - now, 0.0)))
            while x is not None:
                self._read(x)
                x = self.m.recv_match(blocking=False)

    def _read(self, x) -> None:
        k = x.get_type()
        if self.sysid is None:
            if k == "HEARTBEAT" and x.get_srcComponent() == 1 and x.autopilot != 8:
                self.sysid = x.get_srcSystem()
            return
        if x.get_srcSystem() != self.sysid:
            return
        if k == "ATTITUDE":
            self.t = x.time_boot_ms * 1e-3
            self.att.append((self.t, x.roll, x.rollspeed, x.pitch, x.yaw))
        elif k == "LOCAL_POSITION_NED":
            self.t = max(self.t, x.time_boot_ms * 1e-3)
            self.pos.append((x.time_boot_ms * 1e-3, x.x, x.y, x.z, x.vx, x.vy, x.vz))
        elif k == "ATTITUDE_TARGET":
            self.thrust.append((x.time_boot_ms * 1e-3, x.thrust))
        elif k == "HEARTBEAT" and x.get_srcComponent() == 1:
            self._mode(mode_name(x.custom_mode))
            armed = bool(x.base_mode & 128)
            if armed != self.armed:
                self.armed = armed
                self.arming.append((self.t, armed))
        elif k == "CURRENT_MODE":
            self._mode(mode_name(x.custom_mode))
        elif k == "EXTENDED_SYS_STATE":
            if not self.landed or self.landed[-1][1] != x.landed_state:
                self.landed.append((self.t, x.landed_state))
        elif k == "STATUSTEXT":
            if getattr(x, "chunk_seq", 0) and self.texts:     # a continuation chunk
                self.texts[-1] = (self.texts[-1][0], self.texts[-1][1] + x.text)
            else:
                self.texts.append((self.t, x.text))
        elif k == "COMMAND_ACK":
            self.acks.setdefault(x.command, []).append(x.result)

    def command(self, cmd: int, *p, wait: float = 3.0):
        p = list(p) + [0.0] * (7 - len(p))
        self.acks.pop(cmd, None)
        self.m.mav.command_long_send(self.sysid, 1, cmd, 0, *p)
        end = time.monotonic() + wait
        while time.monotonic() < end and cmd not in self.acks:
            self.pump(0.05)
        return self.acks.get(cmd, [None])[0]

    # setpoint senders
    def hold(self, x, y, z, yaw):
        def send():
            self.m.mav.set_position_target_local_ned_send(
                0, self.sysid, 1, 1, 0b0000_1001_1111_1000, x, y, z, 0, 0, 0, 0, 0, 0, yaw, 0)
        self.sender = send

    def attitude(self, roll, yaw, thrust):
        q = _quat(roll, 0.0, yaw)

        def send():
            self.m.mav.set_attitude_target_send(0, self.sysid, 1, 0b0000_0111, q, 0, 0, 0,
                                                thrust)
        self.sender = send

    def rates(self, p, q, r, thrust):
        def send():
            self.m.mav.set_attitude_target_send(0, self.sysid, 1, 0b1000_0000, [1, 0, 0, 0],
                                                p, q, r, thrust)
        self.sender = send


def flight(port: int) -> dict:
    """The flight script; returns the figures of the table (times on the autopilot's clock)."""
    f = Flight(port)
    end = time.monotonic() + 60
    while f.sysid is None and time.monotonic() < end:
        f.pump(0.2)
    if f.sysid is None:
        raise SystemExit(f"no HEARTBEAT on UDP {port} within 60 s")
    f.command(511, 436.0, 50000.0)            # CURRENT_MODE at 20 Hz: the mode as it changes
    f.pump(1.0)
    out: dict = {"sysid": f.sysid}
    # wait for a position estimate, then offboard position setpoints, Offboard, arm
    while not f.pos and time.monotonic() < end:
        f.pump(0.2)
    x0, y0 = f.pos[-1][1], f.pos[-1][2]
    yaw = f.att[-1][4]
    Z = -5.0
    f.hold(x0, y0, Z, yaw)
    f.pump(1.0)
    out["offboard_ack"] = f.command(176, 1.0, 6.0)
    arm, t_end = None, time.monotonic() + 40
    while arm != 0 and time.monotonic() < t_end:      # PX4: until its checks pass
        arm = f.command(400, 1.0)
        if arm != 0:
            f.pump(1.0)
    out["arm_ack"] = arm
    if arm != 0:
        raise SystemExit(f"UDP {port}: arming refused ({arm}): {f.texts[-3:]}")
    t_arm = f.t
    f.pump(12.0)                                       # climb and hold at 5 m
    hold = [th for t, th in f.thrust if f.t - 3.0 <= t <= f.t]
    out["hover_thrust"] = sum(hold) / len(hold) if hold else math.nan
    out["hold_z"] = f.pos[-1][3]
    hover = out["hover_thrust"]
    # the 10 deg roll step in attitude mode (thrust held at hover / cos)
    f.attitude(0.0, yaw, hover)
    f.pump(1.0)
    roll_sp = math.radians(10.0)
    t_step = f.t
    p_step = f.pos[-1]
    f.attitude(roll_sp, yaw, hover / math.cos(roll_sp))
    f.pump(2.0)
    p_end = f.pos[-1]
    out["speed_after_step"] = math.hypot(p_end[4], p_end[5])
    f.attitude(0.0, yaw, hover)
    f.pump(1.0)
    p_lvl = f.pos[-1]
    out["drift_after_step"] = math.hypot(p_lvl[1] - p_step[1], p_lvl[2] - p_step[2])
    seg = [(t - t_step, r) for t, r, *_ in f.att if t_step <= t <= t_step + 2.0]
    t0 = next(t for t, r in seg if abs(r) > math.radians(0.5)) if seg else 0.0
    out["step_rise"], out["step_overshoot"] = rise_overshoot(
        [t for t, _ in seg], [r for _, r in seg], 0.0, roll_sp)
    out["step_delay"] = t0
    # back to the hold point; the largest tilt of the recovery
    t_rec = f.t
    f.hold(x0, y0, Z, yaw)
    f.pump(6.0)
    out["recovery_tilt_deg"] = max(math.degrees(math.acos(math.cos(r) * math.cos(p)))
                                   for t, r, _, p, _ in f.att if t >= t_rec)
    # the roll-rate pulse: 60 deg/s for 0.25 s, -60 for 0.25 s, 0
    w = math.radians(60.0)
    f.rates(0.0, 0.0, 0.0, hover)
    f.pump(0.5)
    t_pulse = f.t
    f.rates(w, 0.0, 0.0, hover)
    f.pump(0.25)
    f.rates(-w, 0.0, 0.0, hover)
    f.pump(0.25)
    f.rates(0.0, 0.0, 0.0, hover)
    f.pump(0.5)
    seg = [(t - t_pulse, p) for t, _, p, *_ in f.att if t_pulse <= t <= t_pulse + 0.25]
    out["rate_rise"], out["rate_overshoot"] = rise_overshoot(
        [t for t, _ in seg], [p for _, p in seg], 0.0, w)
    f.hold(x0, y0, Z, yaw)
    f.pump(5.0)
    # offboard loss: the stream stops; the mode sequence and texts for 4 s (RTL from 5 m near
    # home would land by itself within about 8 s)
    f.sender = None
    t_loss = f.t
    n_modes, n_texts = len(f.modes), len(f.texts)
    f.pump(4.0)
    out["loss_modes"] = [(t - t_loss, n) for t, n in f.modes[n_modes - 1:]]
    out["loss_texts"] = [(t - t_loss, s) for t, s in f.texts[n_texts:]]
    # Land (DO_SET_MODE AUTO.LAND); until disarmed, at most 40 s
    t_land = f.t
    n_modes, n_texts, n_landed, n_arm = len(f.modes), len(f.texts), len(f.landed), len(f.arming)
    out["land_ack"] = f.command(176, 1.0, 4.0, 6.0)
    t_end = time.monotonic() + 40
    while f.armed and time.monotonic() < t_end:
        f.pump(0.5)
    f.pump(3.0)
    out["land_z0"] = next((z for t, _, _, z, *_ in f.pos if t >= t_land), math.nan)
    out["land_modes"] = [(t - t_land, n) for t, n in f.modes[n_modes - 1:]]
    out["land_texts"] = [(t - t_land, s) for t, s in f.texts[n_texts:]]
    out["land_states"] = [(t - t_land, s) for t, s in f.landed[n_landed:]]
    out["disarm_t"] = next((t - t_land for t, a in f.arming[n_arm:] if not a), math.nan)
    out["t_arm"] = t_arm
    out["all_modes"] = [(t - t_arm, n) for t, n in f.modes]
    out["all_texts"] = [(t - t_arm, x) for t, x in f.texts]
    f.m.close()
    return out


def _seq(items) -> str:
    """(time, value) pairs as one cell; a tab (PX4's text marker) shows as \\t."""
    return "; ".join(f"{t:.1f} s " + str(v).replace("\t", "\\t") for t, v in items) or "-"


def _truth(r: dict, what: str) -> str:
    if f"truth_{what}_rise" not in r:
        return "-"
    return f"{r[f'truth_{what}_rise']:.3f}; {r[f'truth_{what}_overshoot']:.1f}"


FLIGHT_ROWS = [
    ("hover thrust (ATTITUDE_TARGET, normalised)", lambda r: f"{r['hover_thrust']:.3f}"),
    ("10 deg roll step: rise 10-90 % s", lambda r: f"{r['step_rise']:.3f}"),
    ("10 deg roll step: overshoot %", lambda r: f"{r['step_overshoot']:.1f}"),
    ("horizontal speed at the step's end (2 s) m/s", lambda r: f"{r['speed_after_step']:.2f}"),
    ("drift over the step and 1 s level m", lambda r: f"{r['drift_after_step']:.2f}"),
    ("largest tilt of the position recovery deg", lambda r: f"{r['recovery_tilt_deg']:.1f}"),
    ("... in SIH's ground truth (PX4's ULog): rise s; overshoot %", lambda r: _truth(r, "step")),
    ("60 deg/s roll-rate pulse: rise 10-90 % s", lambda r: f"{r['rate_rise']:.3f}"),
    ("60 deg/s roll-rate pulse: overshoot %", lambda r: f"{r['rate_overshoot']:.1f}"),
    ("... in SIH's ground truth (PX4's ULog): rise s; overshoot %", lambda r: _truth(r, "rate")),
    ("offboard loss: modes (s after the last setpoint)", lambda r: _seq(r["loss_modes"])),
    ("offboard loss: texts", lambda r: _seq(r["loss_texts"])),
    ("Land: ack; height at the command m", lambda r: f"{r['land_ack']}; {-r['land_z0']:.2f}"),
    ("Land: modes (s after the command)", lambda r: _seq(r["land_modes"])),
    ("Land: landed states (EXTENDED_SYS_STATE)", lambda r: _seq(r["land_states"])),
    ("Land: texts", lambda r: _seq(r["land_texts"])),
    ("Land: disarmed after s", lambda r: f"{r['disarm_t']:.1f}"),
]


def _table(runs: dict, rows) -> None:
    names = list(runs)
    print("| | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for label, f in rows:
        print(f"| {label} | " + " | ".join(str(f(runs[k])) for k in names) + " |")


def _start_plant(n: int, mission: Path | None = None):
    cmd = [sys.executable, "-m", "aerotool.cli", "plant", "--instance", str(n), "--quiet"]
    if mission is not None:
        cmd.insert(4, str(mission))
    return subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _stop(proc) -> None:
    proc.terminate()
    try:
        proc.wait(20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def free_px4_instance(first: int) -> int:
    """The first PX4 instance from `first` down to 1 that no PX4 holds and whose ports are free
    (aerotool fly --autopilot px4 takes them from 1 up)."""
    from aerotool.px4sitl import instance_free
    for n in range(first, 0, -1):
        if instance_free(n):
            return n
    raise SystemExit(f"no free PX4 SITL instance in 1..{first}")


def run_both(fn, plant_mission=None, px4_instance: int = 9, truth: bool = False) -> dict:
    """fn(port) against the plant (instance 11) and, with AEROTOOL_PX4, PX4 SIH (the first free
    instance from px4_instance down)."""
    runs = {}
    n = 11
    proc = _start_plant(n, plant_mission)
    try:
        runs["plant"] = fn(14540 + n)
    finally:
        _stop(proc)
    build = os.environ.get("AEROTOOL_PX4")
    if build and (Path(build) / "bin" / "px4").exists():
        px4_instance = free_px4_instance(px4_instance)   # PX4's rc offsets ports up to 9
        proc = _start_px4(Path(build), px4_instance)
        try:
            runs["PX4 SIH"] = fn(14540 + px4_instance)
        finally:
            proc.send_signal(2)                         # SIGINT: PX4 closes its log
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if truth:
            runs["PX4 SIH"].update(px4_truth(proc.workdir))
    else:
        print("AEROTOOL_PX4 not set (or no bin/px4 there): the plant only", file=sys.stderr)
    return runs


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--part", choices=("probe", "flight", "both"), default="both")
    ap.add_argument("--seconds", type=float, default=6.0, help="probe: seconds of default streams")
    ap.add_argument("--px4-instance", type=int, default=9,
                    help="the highest PX4 instance to try (the first free one down from it)")
    ap.add_argument("--verbose", action="store_true", help="flight: every mode and text")
    args = ap.parse_args()
    if args.part in ("probe", "both"):
        runs = run_both(lambda port: probe(port, args.seconds), None, args.px4_instance)
        print_probe(runs)
    if args.part in ("flight", "both"):
        with tempfile.TemporaryDirectory() as d:
            mission = sih_mission(Path(d) / "field_sih.toml")
            runs = run_both(flight, mission, args.px4_instance, truth=True)
        print()
        _table(runs, FLIGHT_ROWS)
        if args.verbose:
            for k, r in runs.items():
                print(k, "modes:", _seq(r["all_modes"]), file=sys.stderr)
                print(k, "texts:", _seq(r["all_texts"]), file=sys.stderr)
    return 0


def print_probe(runs: dict) -> None:
    names = list(runs)
    rows = [("system id", lambda r: r["sysid"]), ("base / custom mode",
            lambda r: f"{r['base_mode']} / {r['custom_mode']:#x}"),
            ("message types at default", lambda r: len(r["rates"])),
            ("ODOMETRY asked 250 Hz: ack, Hz", lambda r: f"{r['odometry_250_ack']}, "
                                                          f"{r['odometry_250_hz']:.0f}"),
            ("AUTOPILOT_VERSION capabilities", lambda r: r["capabilities"]),
            ("REQUEST_PROTOCOL_VERSION ack", lambda r: r["protocol_ack"]),
            ("DO_SET_MODE Offboard (disarmed, no setpoints) ack",
             lambda r: r["offboard_disarmed_ack"]),
            ("mode shown after it", lambda r: r.get("mode_after_offboard")),
            ("then arm ack", lambda r: r["arm_ack"]),
            ("last texts (repr: PX4's trailing tab shows)",
             lambda r: "; ".join(repr(t) for t in r["texts"]))]
    _table(runs, rows)
    kinds = sorted(set().union(*(r["rates"] for r in runs.values())))
    for k in kinds:
        print(f"| {k} Hz | " + " | ".join(f"{runs[r]['rates'].get(k, 0):.1f}" for r in names)
              + " |")


if __name__ == "__main__":
    raise SystemExit(main())
