"""A synthetic run log whose true values are known by construction (tests and benchmarks).

The run (default mission wall.toml: a wall at north = 1 m, normal (-1, 0, 0), tool
d = [0.35, 0, -0.3]), sampled at 250 Hz on an integer step grid k (t = k * 4 ms):
  takeoff [0, 3) s, goto [3, 6), approach [6, 8) (the tip reaches the wall at 8 s), force [8, 20)
  (f_d ramps 0 -> 6 N over 1 s, then holds; the tip tracks q_d1 = 0.3 sin(2 pi (t - 8) / 15.7)),
  retreat [20, 22) (lift-off at 20.2 s), land [22, 25].
Known errors are injected exactly: f_h = f_d + force_offset_n once f_d is steady (RMS error =
|offset|), the true normal force n.f_e = f_d + truth_offset_n, q_l = q_d + (tangential_offset_m, 0)
over the force phase. Two contact losses happen during the ramp (5 and 15 samples); the second is
longer than the controller's 0.05 s off-debounce, so the law goes (15)->(14)->(15) once.
Attitude in the force phase: pitch -tilt_max sin(pi (t-8)/12), roll roll_amp sin(2 pi (t-8)/4),
with the exact ZYX body rates; `expected` holds max tilt / max |omega| computed from the Euler
angles (review computes them from the quaternions).
"""

from __future__ import annotations

import math
from pathlib import Path

from aerotool.mission.model import G_M_S2, default_mission_path, parse_mission
from aerotool.runlog.log import LogWriter, run_metadata
from aerotool.runlog.scene import force_arrow_entity, frame_transform, scene_update, view_frame_transform

RATE_HZ = 250
DT_NS = 1_000_000_000 // RATE_HZ
K_GOTO, K_APPROACH, K_FORCE, K_RETREAT, K_LAND, K_END = 750, 1500, 2000, 5000, 5500, 6250
K_STEADY = 2250                       # f_d reaches 6 N at 9 s
DROPS = ((2075, 5), (2150, 15))       # (first step without contact, steps): 8.3 s, 8.6 s
K_LIFTOFF = 5050                      # 20.2 s
DEBOUNCE_ON, DEBOUNCE_OFF = 5, 13     # 0.02 s, 0.05 s (rounded up to the grid)
PLANT_TOPICS = ("/truth", "/tf", "/scene", "/mavlink/")


def _smooth(u: float) -> float:
    u = min(max(u, 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


def _lerp(a, b, u):
    return tuple(a[i] + (b[i] - a[i]) * u for i in range(3))


def _phase(k: int) -> str:
    for name, k1 in (("takeoff", K_GOTO), ("goto", K_APPROACH), ("approach", K_FORCE),
                     ("force", K_RETREAT), ("retreat", K_LAND)):
        if k < k1:
            return name
    return "land"


def _in_contact(k: int) -> bool:
    if not K_FORCE <= k < K_LIFTOFF:
        return False
    return not any(k0 <= k < k0 + n for k0, n in DROPS)


def _law_schedule() -> list[str]:
    """The law per step as the controller's debounced switch would give it."""
    law = []
    cur, since_on, since_off = "approach", 0, 0
    for k in range(K_END + 1):
        ph = _phase(k)
        if ph not in ("approach", "force"):
            law.append("none")
            continue
        c = _in_contact(k)
        since_on = since_on + 1 if c else 0
        since_off = since_off + 1 if not c else 0
        if cur == "approach" and since_on >= DEBOUNCE_ON:
            cur = "force"
        elif cur == "force" and since_off >= DEBOUNCE_OFF:
            cur = "approach"
        law.append(cur)
    return law


def _quat_zyx(roll, pitch, yaw=0.0):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cy * cp * cr + sy * sp * sr, cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr, sy * cp * cr - cy * sp * sr)


def _rotate(q, v):
    w, x, y, z = q
    r = ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
         (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
         (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))
    return tuple(r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2] for i in range(3))


def write_run(path, *, parts: bool = False, force_offset_n: float = 0.05,
              truth_offset_n: float = 0.02, tangential_offset_m: float = 0.002,
              tilt_max_deg: float = 12.0, roll_amp_deg: float = 3.0,
              outcome: str | None = "completed", failsafe: bool = False,
              end_k: int = K_END, extras: bool = True, mission_text: str | None = None,
              flush_interval_ns: int = 1_000_000_000) -> dict:
    """Write the synthetic run to `path` (or, with parts=True, to path/plant.mcap and
    path/offboard.mcap as the two processes would). Returns the expected review numbers."""
    text = mission_text if mission_text is not None else default_mission_path().read_text()
    m = parse_mission(text, "wall.toml")
    d = m.tool.tip_offset_frd_m
    mass = m.vehicle.mass_kg
    stiff = m.surface.stiffness_n_m
    f_final = m.controller.force_desired_n
    alpha = math.hypot(d[0], d[2])
    meta = run_metadata(m.meta.name, 1, "lockstep", commit="0123456789abcdef")
    att = {"mission.toml": text}
    if parts:
        folder = Path(path)
        folder.mkdir(parents=True, exist_ok=True)
        plant = LogWriter(folder / "plant.mcap", metadata=meta, attachments=att, source="plant",
                          flush_interval_ns=flush_interval_ns)
        off = LogWriter(folder / "offboard.mcap", metadata=meta, attachments=att,
                        source="offboard", flush_interval_ns=flush_interval_ns)
        paths = [str(folder / "plant.mcap"), str(folder / "offboard.mcap")]
    else:
        plant = off = LogWriter(path, metadata=meta, attachments=att, source="plant",
                                flush_interval_ns=flush_interval_ns)
        paths = [str(path)]

    def rec(topic, t_ns, msg):
        (plant if topic.startswith(PLANT_TOPICS) else off).record(topic, t_ns, msg)

    law = _law_schedule()
    tilt_max = math.radians(tilt_max_deg)
    roll_amp = math.radians(roll_amp_deg)
    tip_ground = (d[0], 0.0, -m.vehicle.landing_gear_height_m + d[2])
    tip_air = (d[0], 0.0,
               tip_ground[2] - m.task.takeoff_altitude_m + m.vehicle.landing_gear_height_m)
    tip_start = tuple(m.task.start_tip_ned_m)
    wall_x = m.surface.point_ned_m[0]
    y0 = (wall_x, tip_start[1], tip_start[2])          # the contact point, q origin
    max_tilt = max_rate = 0.0
    prev_tip = None
    q_end = m.task.trajectory_amplitude_q[0] * math.sin(
        2 * math.pi * (K_RETREAT - 1 - K_FORCE) / RATE_HZ / m.task.trajectory_period_s)
    last = (wall_x, y0[1] + q_end + tangential_offset_m, y0[2])  # where the force phase ends
    for k in range(end_k + 1):
        t = k / RATE_HZ
        t_ns = k * DT_NS
        ph = _phase(k)
        # attitude (force phase only), exact ZYX rates
        roll = pitch = p_r = q_r = r_r = 0.0
        if ph == "force":
            tau = t - K_FORCE / RATE_HZ
            pitch = -tilt_max * math.sin(math.pi * tau / 12.0)
            pitch_dot = -tilt_max * math.pi / 12.0 * math.cos(math.pi * tau / 12.0)
            roll = roll_amp * math.sin(2 * math.pi * tau / 4.0)
            roll_dot = roll_amp * 2 * math.pi / 4.0 * math.cos(2 * math.pi * tau / 4.0)
            p_r = roll_dot
            q_r = pitch_dot * math.cos(roll)
            r_r = -pitch_dot * math.sin(roll)
        quat = _quat_zyx(roll, pitch)
        max_tilt = max(max_tilt, math.degrees(math.acos(min(1.0, math.cos(pitch) *
                                                             math.cos(roll)))))
        max_rate = max(max_rate, math.sqrt(p_r * p_r + q_r * q_r + r_r * r_r))
        # force
        f_d = 0.0
        if ph == "force":
            f_d = f_final * min(1.0, (k - K_FORCE) / (K_STEADY - K_FORCE))
        contact = _in_contact(k)
        f_true = (f_d + (truth_offset_n if k >= K_STEADY else 0.0)) if contact else 0.0
        if contact and ph != "force":
            f_true = 0.3  # lift-off in progress
        f_sensor = (f_d + force_offset_n) if (k >= K_STEADY and ph == "force") else (
            f_d if contact else 0.0)
        # surface coordinates and tip
        if ph == "force":
            qd = (m.task.trajectory_amplitude_q[0] *
                  math.sin(2 * math.pi * (t - K_FORCE / RATE_HZ) / m.task.trajectory_period_s),
                  0.0)
            ql = (qd[0] + tangential_offset_m, qd[1])
            tip = (wall_x + f_true / stiff, y0[1] + ql[0], y0[2] - ql[1])
        else:
            if ph == "takeoff":
                tip = _lerp(tip_ground, tip_air, _smooth(k / K_GOTO))
            elif ph == "goto":
                tip = _lerp(tip_air, tip_start, _smooth((k - K_GOTO) / (K_APPROACH - K_GOTO)))
            elif ph == "approach":
                tip = _lerp(tip_start, y0, (k - K_APPROACH) / (K_FORCE - K_APPROACH))
            elif ph == "retreat":
                u = _smooth((k - K_LIFTOFF) / (K_LAND - K_LIFTOFF))
                tip = last if k < K_LIFTOFF else _lerp(last, tip_start, u)
            else:
                tip = _lerp(tip_start, tip_ground, _smooth((k - K_LAND) / (K_END - K_LAND)))
            ql = (tip[1] - y0[1], -(tip[2] - y0[2]))
            qd = ql
        rd = _rotate(quat, d)
        pos = tuple(tip[i] - rd[i] for i in range(3))
        tipvel = (0.0, 0.0, 0.0) if prev_tip is None else tuple(
            (tip[i] - prev_tip[i]) * RATE_HZ for i in range(3))
        prev_tip = tip
        h = -(tip[0] - wall_x)
        thrust = mass * G_M_S2 / (math.cos(pitch) * math.cos(roll))
        nu = ((-d[2] * p_r + d[0] * r_r) / alpha, q_r, (d[0] * p_r + d[2] * r_r) / alpha)
        rec("/truth", t_ns, {
            "t_s": t, "position_ned_m": list(pos), "velocity_ned_m_s": list(tipvel),
            "quaternion_wxyz": list(quat), "body_rates_frd_rad_s": [p_r, q_r, r_r],
            "tool_tip_ned_m": list(tip), "tool_tip_velocity_ned_m_s": list(tipvel),
            "contact_force_ned_n": [-f_true, 0.2 * f_true * 0.1, 0.0], "h_m": h,
            "surface_normal_ned": [-1.0, 0.0, 0.0], "in_contact": contact, "collision": False,
            "body_contact_force_ned_n": [0.0, 0.0, 0.0],
            "ground_force_ned_n": [0.0, 0.0, 0.0], "saturated_steps": [0, 0, 0, 0]})
        rec("/offboard/status", t_ns, {
            "t_s": t, "phase": ph, "law": law[k], "force_desired_n": f_d,
            "force_normal_n": f_sensor, "q_l_m": list(ql), "q_d_m": list(qd), "nu": list(nu),
            "thrust_n": thrust, "rates_sp_frd_rad_s": [p_r, q_r, r_r]})
        if k and {law[k], law[k - 1]} == {"approach", "force"}:
            to = "(14) -> (15)" if law[k] == "force" else "(15) -> (14)"
            off.event(t_ns, "info" if law[k] == "force" else "warning", "contact",
                      f"law switch {to}")
        if k in (K_GOTO, K_APPROACH, K_FORCE, K_RETREAT, K_LAND):
            off.event(t_ns, "info", "phase", ph)
        if k == 25:
            plant.event(t_ns, "info", "arming", "armed")
        if k == 50:
            plant.event(t_ns, "info", "mode", "TAKEOFF")
        if k == K_APPROACH:
            plant.event(t_ns, "info", "mode", "OFFBOARD")
        if failsafe and k == 3000:
            plant.event(t_ns, "error", "failsafe", "offboard lost: HOLD")
        if extras:
            if k % 5 == 0:
                rec("/tf", t_ns, frame_transform(t_ns, pos, quat))
                rec("/mavlink/out/ODOMETRY", t_ns, {
                    "time_usec": t_ns // 1000, "frame_id": 1, "child_frame_id": 1,
                    "x": pos[0], "y": pos[1], "z": pos[2], "q": list(quat), "vx": 0.0,
                    "vy": 0.0, "vz": 0.0, "rollspeed": p_r, "pitchspeed": q_r, "yawspeed": r_r,
                    "pose_covariance": [float("nan")] * 21,
                    "velocity_covariance": [float("nan")] * 21, "reset_counter": 0,
                    "estimator_type": 0, "quality": 100})
                rec("/mavlink/in/SET_ATTITUDE_TARGET", t_ns, {
                    "time_boot_ms": t_ns // 1_000_000, "target_system": 1, "target_component": 1,
                    "type_mask": 128, "q": [1.0, 0.0, 0.0, 0.0], "body_roll_rate": p_r,
                    "body_pitch_rate": q_r, "body_yaw_rate": r_r,
                    "thrust": thrust / m.vehicle.max_thrust_n, "thrust_body": [0.0, 0.0, 0.0]})
            if k % RATE_HZ == 0:
                rec("/scene", t_ns, scene_update(m, t_ns))
                rec("/tf", t_ns, view_frame_transform(t_ns))
                rec("/mavlink/out/HEARTBEAT", t_ns, {
                    "type": 2, "autopilot": 12, "base_mode": 129, "custom_mode": 0x00060000,
                    "system_status": 4, "mavlink_version": 3})
            if k % 25 == 0 and contact:
                rec("/scene", t_ns, {"deletions": [], "entities": [
                    force_arrow_entity(t_ns, tip, (-f_true, 0.0, 0.0), lifetime_ns=200_000_000)]})
    if outcome is not None and end_k == K_END:
        off.event(K_END * DT_NS, "info", "outcome", outcome)
    plant.close()
    off.close()

    steps_in_contact = sum(1 for k in range(end_k) if _in_contact(k))
    switches_to_force = sum(1 for k in range(1, end_k + 1) if law[k] == "force" != law[k - 1])
    switches_to_approach = sum(1 for k in range(1, end_k + 1)
                               if law[k] == "approach" and law[k - 1] == "force")
    return {
        "paths": paths, "duration_s": end_k / RATE_HZ, "truth_samples": end_k + 1,
        "force_desired_n": f_final, "force_mean_n": f_final + force_offset_n,
        "force_rms_error_n": abs(force_offset_n), "force_rms_error_pct":
            100 * abs(force_offset_n) / f_final, "truth_rms_error_n": abs(truth_offset_n),
        "steady_start_s": K_STEADY / RATE_HZ, "steady_end_s": (K_RETREAT - 1) / RATE_HZ,
        "steady_samples": K_RETREAT - K_STEADY,
        "tangential_rms_m": abs(tangential_offset_m), "first_touch_s": K_FORCE / RATE_HZ,
        "time_in_contact_s": steps_in_contact / RATE_HZ, "contact_losses": len(DROPS),
        "switches_to_force": switches_to_force, "switches_to_approach": switches_to_approach,
        "max_tilt_deg": max_tilt, "max_rate_rad_s": max_rate,
        "phases": [("takeoff", 0.0, K_GOTO / RATE_HZ), ("goto", K_GOTO / RATE_HZ,
                                                       K_APPROACH / RATE_HZ),
                   ("approach", K_APPROACH / RATE_HZ, K_FORCE / RATE_HZ),
                   ("force", K_FORCE / RATE_HZ, K_RETREAT / RATE_HZ),
                   ("retreat", K_RETREAT / RATE_HZ, K_LAND / RATE_HZ),
                   ("land", K_LAND / RATE_HZ, K_END / RATE_HZ)],
    }
