"""The plant's autopilot: PX4's modes, arming, offboard entry/loss, its own position controller
and the rate loop. Pure: state in, state out; simulated time in integer microseconds; no I/O.

Frames: world NED (e3 down), body FRD, quaternions (w, x, y, z) rotate body -> world.

What it does (WIRE.md, the PX4 contract):
- Modes POSCTL (the boot mode; without RC it holds position like Hold), TAKEOFF, HOLD, LAND,
  MISSION, RTL, OFFBOARD with PX4's custom_mode (`wirelog.px4`). MISSION, RTL and a Hold with a
  DO_REPOSITION target are flown by the navigator (`sitl_plant.navigator`, `self.nav`, set by
  the owner): its TrajectorySetpoint goes through `_fly_setpoint` to the position controller. Mode and arming changes bump `state_seq` so the
  endpoint can send a HEARTBEAT at once.
- Arming checks (`arm`): the estimate is not valid in the first 1.0 s after boot (EKF
  convergence), the vehicle must be landed; param2 = 21196 forces past the landed check only
  (PX4 runs its preflight checks on a MAVLink arm command even when forced). Disarm in the air only when
  forced. Auto-disarm 2 s after landing (COM_DISARM_LAND) in Land, and in any mode once the vehicle
  has flown since arming.
- Offboard entry: a setpoint stream with no gap > 0.5 s (>= 2 Hz) running for >= 1.0 s
  (simulated). Setpoints are honoured only in OFFBOARD. Offboard loss: no setpoint for
  `offboard_loss_timeout_s` in OFFBOARD -> `failsafe_action` (Hold or Land), system_status
  CRITICAL. With the tool tip in or near contact (h < 0.05 m) the failsafe first retreats 0.3 m
  along the surface normal (a 1 s minimum-jerk move of the centre of mass), then holds (or lands).
  TAKEOFF climbs to [task] takeoff_altitude_m (minimum jerk, ~1 m/s) and switches to Hold.
- Hold holds where a braking vehicle stops (PX4 Loiter's calculate_breaking_stop: the horizontal
  velocity at entry braked at HOLD_BRAKE_ACC_M_S2, at the entry altitude), not the entry point.
- Hold / Land / POSCTL / TAKEOFF fly the plant's cascaded controller: position/velocity PD ->
  desired thrust vector -> quaternion attitude error -> body-rate setpoint (gains in [plant]),
  run once per control period. While landed, Hold / POSCTL idle (motors at zero thrust) like
  PX4's land detector keeps a landed vehicle on the ground until a take-off.
- The rate loop (`rate_torque`, written once in `sitl_plant.kernels.rate_torque`; its state and
  gains are the arrays `R` and `RP`, which `armed`, `landed`, `thrust_n`, `wd0`, `dwd`,
  `wdot_ff`, `pid_int`, `prev_gyro` are named views of), every physics step:
  paper (THEORY 9, corrected (18)): tau = w x J w + J (wdot_ff - beta (w - w_d)) - tau_c with w
  the gyro and tau_c = d x f + tau_tip from the plant's own tool force/torque sensor (body FRD).
  Offboard rate setpoints are the rate to be reached at the END of the control period: w_d ramps
  linearly from the previous setpoint to the new one across the period and
  wdot_ff = (sp_k - sp_{k-1}) / T (first setpoint of an offboard session: w_d = sp, wdot_ff = 0).
  pid: PX4-style rate PID (P, I with anti-windup, D on the measured rate) + w x J w.
  Normalised thrust on the wire = lambda / max_thrust_n. Disarmed: motors off.
"""

from __future__ import annotations

import math

import numpy as np

from mission.model import G_M_S2
from wirelog import px4

from . import kernels as K
from . import px4 as X4
from .kernels import PID_I_LIMIT_FRACTION

__all__ = [
    "Autopilot", "MODE_LABELS", "FORCE_ARM_MAGIC",
    "MAV_RESULT_ACCEPTED", "MAV_RESULT_TEMPORARILY_REJECTED", "MAV_RESULT_DENIED",
    "MAV_RESULT_UNSUPPORTED", "MAV_RESULT_FAILED",
    "LANDED_STATE_UNDEFINED", "LANDED_STATE_ON_GROUND", "LANDED_STATE_IN_AIR",
    "LANDED_STATE_TAKEOFF", "LANDED_STATE_LANDING",
    "SEV_EMERGENCY", "SEV_ALERT", "SEV_CRITICAL", "SEV_ERROR", "SEV_WARNING", "SEV_NOTICE",
    "SEV_INFO", "SEV_DEBUG", "PID_I_LIMIT_FRACTION",
]

# MAV_RESULT
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4

# MAV_LANDED_STATE
LANDED_STATE_UNDEFINED = 0
LANDED_STATE_ON_GROUND = 1
LANDED_STATE_IN_AIR = 2
LANDED_STATE_TAKEOFF = 3
LANDED_STATE_LANDING = 4

# MAV_SEVERITY
SEV_EMERGENCY, SEV_ALERT, SEV_CRITICAL, SEV_ERROR = 0, 1, 2, 3
SEV_WARNING, SEV_NOTICE, SEV_INFO, SEV_DEBUG = 4, 5, 6, 7

FORCE_ARM_MAGIC = 21196
"""param2 of COMPONENT_ARM_DISARM that forces: disarm in the air, arm past the landed check (the
preflight checks still run, as PX4 runs them on a MAVLink command)."""

MODE_LABELS = {"POSCTL": "Position", "TAKEOFF": "Takeoff", "HOLD": "Hold", "LAND": "Land",
               "MISSION": "Mission", "RTL": "Return", "OFFBOARD": "Offboard"}
NAV_MODES = ("MISSION", "RTL")          # flown by the navigator (sitl_plant.navigator)

ESTIMATE_VALID_AFTER_US = 1_000_000      # EKF convergence after boot
COM_DISARM_LAND_US = 2_000_000           # auto-disarm this long after landing
TAKEN_OFF_AFTER_US = 1_000_000           # airborne this long since arming = "has flown"
OFFBOARD_STREAM_MIN_US = 1_000_000       # the stream must have run this long ...
OFFBOARD_STREAM_MAX_GAP_US = 500_000     # ... with no gap longer than this (>= 2 Hz)
NEAR_CONTACT_M = 0.05                    # failsafe retreat when the tool tip is this close
RETREAT_DISTANCE_M = 0.3                 # retreat along the surface normal, m
RETREAT_SPEED_M_S = 0.3                  # mean retreat speed (minimum-jerk profile), m/s
TAKEOFF_SPEED_M_S = 1.0                  # AUTO.TAKEOFF mean climb rate (minimum-jerk profile), m/s
TAKEOFF_DONE_M = 0.1                     # take-off complete within this of the goal, m
LAND_SPOOLDOWN_S = 0.5                   # thrust ramps to zero this fast after touch-down, s
MAX_TILT_RAD = math.radians(35.0)        # tilt limit of the position controller
MAX_ACC_HOR_M_S2 = 5.0                   # horizontal acceleration limit, m/s^2
HOLD_BRAKE_ACC_M_S2 = 3.0                # Hold's braking-distance deceleration (PX4 MPC_ACC_HOR)
MAX_ACC_DOWN_M_S2 = 0.7 * G_M_S2         # downward acceleration limit (thrust stays > 0.3 mg)
RATE_LIMITS_RAD_S = (3.5, 3.5, 2.0)      # attitude controller output limits (roll, pitch, yaw)


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def _min_jerk(t_s: float, duration_s: float):
    """Minimum-jerk progress s in [0, 1] of a move of duration_s at t_s, with s' and s'' (1/s)."""
    if t_s <= 0.0:
        return 0.0, 0.0, 0.0
    if t_s >= duration_s:
        return 1.0, 0.0, 0.0
    x = t_s / duration_s
    x2 = x * x
    return (x2 * x * (10.0 + x * (-15.0 + 6.0 * x)),
            30.0 * x2 * (1.0 - x) * (1.0 - x) / duration_s,
            60.0 * x * (1.0 + x * (-3.0 + 2.0 * x)) / (duration_s * duration_s))


def yaw_of(q) -> float:
    """Heading (ZYX yaw) of a wxyz quaternion, rad."""
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _quat_from_matrix(r00, r01, r02, r10, r11, r12, r20, r21, r22):
    """wxyz quaternion of a rotation matrix (Shepperd's method)."""
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        return (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    if r00 > r11 and r00 > r22:
        s = math.sqrt(1.0 + r00 - r11 - r22) * 2.0
        return ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    if r11 > r22:
        s = math.sqrt(1.0 + r11 - r00 - r22) * 2.0
        return ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    s = math.sqrt(1.0 + r22 - r00 - r11) * 2.0
    return ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)


class Autopilot:
    """PX4-like flight controller state machine and controllers. See the module docstring.

    The owner (the plant core) calls, in this order each control period:
      `update(t_us, est)` once (mode logic, failsafes, position/attitude control or offboard
      setpoint), then `rate_torque(i, gyro, force, torque)` for each physics substep i, reading
      `thrust_n` (collective thrust command, N). It keeps `landed`, `h_m` and `normal_ned` current
      from the physics (the land detector and the contact check). Commands: `arm`, `disarm`,
      `set_mode`, `on_setpoint`. `events` is a list of (severity, name, text) for the owner to
      drain; `state_seq` increases on every mode / arming / failsafe change.
    """

    def __init__(self, mission):
        v, p = mission.vehicle, mission.plant
        self.R = np.zeros(K.R_SIZE)
        self.RP = RP = np.zeros(K.RP_SIZE)
        self.mass_kg = v.mass_kg
        self.jx, self.jy, self.jz = v.inertia_kg_m2
        self.max_thrust_n = v.max_thrust_n
        self.max_torque_nm = v.max_torque_nm
        self.d1, self.d2, self.d3 = mission.tool.tip_offset_frd_m
        self.n_sub = p.physics_rate_hz // p.control_rate_hz
        self.dt_s = 1.0 / p.physics_rate_hz
        self.control_period_s = 1.0 / p.control_rate_hz
        self.controller = p.rate_controller
        self.beta = p.rate_beta_1_s
        self.pid_p = p.rate_pid_p
        self.pid_i = p.rate_pid_i
        self.pid_d = p.rate_pid_d
        self.kp = p.hold_kp_1_s2
        self.kd = p.hold_kd_1_s
        self.k_att = p.attitude_gain_1_s
        self.land_speed = p.land_speed_m_s
        self.takeoff_z_ned_m = -mission.task.takeoff_altitude_m
        self.failsafe_mode = "LAND" if p.failsafe_action == "land" else "HOLD"
        self.nav = None                 # the navigator (AUTO.MISSION / RTL / goto), set by the owner
        self.takeoff_goal_z_ned_m = None  # NAV_TAKEOFF's altitude (None: takeoff_altitude_m)
        RP[K.RP_MODE] = {"pid": K.RATE_PID, "paper": K.RATE_PAPER,
                         "px4": K.RATE_PX4}[self.controller]
        if self.controller == "px4":
            RP[K.RP_PX4:K.RP_PX4 + X4.Q_SIZE] = X4.setup(mission, p.physics_rate_hz)
            RP[K.RP_PX4_DIV] = p.physics_rate_hz // mission.px4.IMU_GYRO_RATEMAX
        RP[K.RP_BETA] = self.beta
        RP[K.RP_J:K.RP_J + 3] = (self.jx, self.jy, self.jz)
        RP[K.RP_TIP_OFFSET:K.RP_TIP_OFFSET + 3] = (self.d1, self.d2, self.d3)
        RP[K.RP_PID_P:K.RP_PID_P + 3] = self.pid_p
        RP[K.RP_PID_I:K.RP_PID_I + 3] = self.pid_i
        RP[K.RP_PID_D:K.RP_PID_D + 3] = self.pid_d
        RP[K.RP_TORQUE_MAX:K.RP_TORQUE_MAX + 3] = self.max_torque_nm
        RP[K.RP_DT] = self.dt_s
        self.loss_timeout_us = int(round(p.offboard_loss_timeout_s * 1e6))

        # vehicle state as seen by the commander
        self.t_us = 0
        self.armed = False
        self.mode = "POSCTL"
        self.failsafe = False
        self.state_seq = 0
        self.events: list[tuple[int, str, str]] = []
        self.landed = True              # land detector (the physics' `landed`), kept by the owner
        self.h_m = math.inf             # tool tip distance to the surface, kept by the owner
        self.normal_ned = (0.0, 0.0, -1.0)
        self.landed_since_us: int | None = None
        self.airborne_since_us: int | None = None
        self.taken_off = False

        # the offboard setpoint stream
        self.sp_first_us: int | None = None
        self.sp_last_us: int | None = None
        self.sp_pending = None          # (wx, wy, wz, thrust_norm) not yet applied
        self.sp_latest = None
        self.offboard_fresh = True
        self.setpoint_norm = 0.0        # normalised thrust of the setpoint in force

        # position-controller targets (set at mode entry)
        self._entry_pending = True
        self.target_pos = (0.0, 0.0, 0.0)
        self.target_yaw = 0.0
        self.q_des = (1.0, 0.0, 0.0, 0.0)
        self.retreat = None             # (t0_us, p0, n) while a failsafe retreat runs
        self.takeoff = None             # (t0_us, z0, z_goal)
        self.touchdown_us: int | None = None

        # rate loop: w_d(i) = wd0 + i * dwd over the substeps of this period
        self.thrust_n = 0.0
        self.wd0 = (0.0, 0.0, 0.0)
        self.dwd = (0.0, 0.0, 0.0)
        self.wd_end = (0.0, 0.0, 0.0)
        self.wdot_ff = (0.0, 0.0, 0.0)
        self.pid_int = [0.0, 0.0, 0.0]
        self.prev_gyro = None

    # ------------------------------------------------------------------ status
    @property
    def custom_mode(self) -> int:
        return px4.custom_mode(self.mode)

    @property
    def base_mode(self) -> int:
        """HEARTBEAT base_mode: custom-mode enabled | armed | PX4's flags for the mode."""
        b = px4.BASE_MODE_CUSTOM_MODE_ENABLED
        if self.armed:
            b |= px4.BASE_MODE_SAFETY_ARMED
        if self.mode == "POSCTL":
            b |= 64 | px4.BASE_MODE_STABILIZE_ENABLED | px4.BASE_MODE_GUIDED_ENABLED
        else:
            b |= (px4.BASE_MODE_AUTO_ENABLED | px4.BASE_MODE_STABILIZE_ENABLED
                  | px4.BASE_MODE_GUIDED_ENABLED)
        return b

    @property
    def system_status(self) -> int:
        if self.failsafe:
            return px4.MAV_STATE_CRITICAL
        return px4.MAV_STATE_ACTIVE if self.armed else px4.MAV_STATE_STANDBY

    @property
    def landed_state(self) -> int:
        """MAV_LANDED_STATE for EXTENDED_SYS_STATE."""
        if self.landed:
            if self.armed and self.mode == "TAKEOFF" and self.takeoff is not None:
                return LANDED_STATE_TAKEOFF
            return LANDED_STATE_ON_GROUND
        if self.mode == "LAND" and self.armed:
            return LANDED_STATE_LANDING
        if self.mode in NAV_MODES and self.armed and self.nav is not None and self.nav.landing:
            return LANDED_STATE_LANDING
        if self.mode == "TAKEOFF" and self.armed:
            return LANDED_STATE_TAKEOFF
        return LANDED_STATE_IN_AIR

    def estimate_valid(self, t_us: int) -> bool:
        return t_us >= ESTIMATE_VALID_AFTER_US

    def stream_ok(self, t_us: int) -> bool:
        """A setpoint stream of >= 2 Hz has run for >= 1 s up to t_us (offboard entry rule)."""
        return (self.sp_last_us is not None
                and t_us - self.sp_last_us <= OFFBOARD_STREAM_MAX_GAP_US
                and t_us - self.sp_first_us >= OFFBOARD_STREAM_MIN_US)

    def _event(self, severity: int, name: str, text: str) -> None:
        self.events.append((severity, name, text))

    # ------------------------------------------------------------------ commands
    def arm(self, t_us: int, force: bool = False):
        """COMPONENT_ARM_DISARM p1 = 1 -> (MAV_RESULT, reason text or None)."""
        if self.armed:
            return MAV_RESULT_ACCEPTED, None
        # PX4 (Commander::handle_command: arm(reason, cmd.from_external || !forced)): a MAVLink
        # command runs the preflight health checks even when forced (the estimate here); force
        # skips only the plant's own "not landed" check
        reason = None
        if not self.estimate_valid(t_us):
            reason = "Arming denied: estimate not valid yet"
        elif not self.landed and not force:
            reason = "Arming denied: not landed"
        if reason:
            self._event(SEV_CRITICAL, "arming", reason)
            return MAV_RESULT_TEMPORARILY_REJECTED, reason
        self.armed = True
        self.failsafe = False
        self.taken_off = False
        self.airborne_since_us = None
        self.landed_since_us = t_us if self.landed else None
        self.touchdown_us = None
        self._reset_rate_loop()
        self._entry_pending = True
        self.state_seq += 1
        self._event(SEV_INFO, "arming", "Armed by external command" + (" (forced)" if force else ""))
        return MAV_RESULT_ACCEPTED, None

    def disarm(self, t_us: int, force: bool = False, text: str | None = None):
        """COMPONENT_ARM_DISARM p1 = 0 -> (MAV_RESULT, reason text or None).

        `text` replaces the STATUSTEXT of a successful disarm (the land detector's own)."""
        if not self.armed:
            return MAV_RESULT_ACCEPTED, None
        if not self.landed and not force:
            text = "Disarming denied: not landed"
            self._event(SEV_CRITICAL, "arming", text)
            return MAV_RESULT_TEMPORARILY_REJECTED, text
        self.armed = False
        self.failsafe = False
        self.retreat = None
        self.takeoff = None
        self._reset_rate_loop()
        self.state_seq += 1
        self._event(SEV_INFO, "arming", text or ("Disarmed by external command"
                                                 + (" (forced)" if force else "")))
        return MAV_RESULT_ACCEPTED, None

    def set_mode(self, t_us: int, name: str | None):
        """DO_SET_MODE to a mode name (None = not a PX4 mode we fly) -> (MAV_RESULT, text)."""
        if name is None or name not in MODE_LABELS:
            text = "Mode change denied: mode not supported"
            self._event(SEV_WARNING, "mode", text)
            return MAV_RESULT_UNSUPPORTED, text
        if name == "OFFBOARD" and self.mode != "OFFBOARD" and not self.stream_ok(t_us):
            text = "Offboard denied: no setpoint stream (2 Hz, 1 s)"
            self._event(SEV_CRITICAL, "mode", text)
            return MAV_RESULT_TEMPORARILY_REJECTED, text
        if name == "MISSION" and name != self.mode and (self.nav is None or not self.nav.valid):
            text = "Mode change denied: no valid mission"
            self._event(SEV_CRITICAL, "mode", text)
            return MAV_RESULT_TEMPORARILY_REJECTED, text
        if name == self.mode and not self.failsafe:
            return MAV_RESULT_ACCEPTED, None
        self._enter(name, f"Mode changed to {MODE_LABELS[name]}", SEV_INFO)
        return MAV_RESULT_ACCEPTED, None

    def _enter(self, name: str, text: str, severity: int, kind: str = "mode") -> None:
        self.mode = name
        self.failsafe = False
        self.retreat = None
        self.takeoff = None
        self._entry_pending = True
        if self.nav is not None:
            self.nav.deactivate()
        if name == "OFFBOARD":
            self.offboard_fresh = True
            if self.sp_pending is None and self.sp_latest is not None:
                self.sp_pending = self.sp_latest
        self.state_seq += 1
        self._event(severity, kind, text)

    def on_setpoint(self, t_us: int, wx: float, wy: float, wz: float, thrust_norm: float) -> None:
        """A valid SET_ATTITUDE_TARGET (rates rad/s FRD, thrust in [0, 1]) received at t_us.

        Always proof of life; acted on only in OFFBOARD, from the next `update`."""
        if self.sp_last_us is None or t_us - self.sp_last_us > OFFBOARD_STREAM_MAX_GAP_US:
            self.sp_first_us = t_us
        self.sp_last_us = t_us
        sp = (wx, wy, wz, thrust_norm)
        self.sp_pending = sp
        self.sp_latest = sp

    # ------------------------------------------------------------------ control period
    def update(self, t_us: int, est) -> None:
        """One control period starting at t_us. `est` = (pos_ned, vel_ned, quat_wxyz, rates_frd).

        Runs the land detector bookkeeping, offboard-loss failsafe, auto-disarm, the mode's
        controller; leaves `thrust_n` and the w_d ramp for `rate_torque`."""
        self.t_us = t_us
        if self.landed:
            if self.landed_since_us is None:
                self.landed_since_us = t_us
            self.airborne_since_us = None
        else:
            self.landed_since_us = None
            self.touchdown_us = None
            if self.armed:
                if self.airborne_since_us is None:
                    self.airborne_since_us = t_us
                elif t_us - self.airborne_since_us >= TAKEN_OFF_AFTER_US:
                    self.taken_off = True

        if self.mode == "OFFBOARD" and (self.sp_last_us is None
                                        or t_us - self.sp_last_us > self.loss_timeout_us):
            self._offboard_lost(t_us, est)

        if self.armed and self.landed_since_us is not None:
            landed_for = t_us - self.landed_since_us
            if landed_for >= COM_DISARM_LAND_US and (self.taken_off or self.mode == "LAND"):
                self.disarm(t_us, force=True, text="Disarmed: landed (auto disarm)")

        if self._entry_pending:
            self._init_mode(t_us, est)

        if not self.armed:
            self.thrust_n = 0.0
            self.setpoint_norm = 0.0
            self._hold_rates(0.0, 0.0, 0.0)
            self.pid_int = [0.0, 0.0, 0.0]
            if self.mode != "OFFBOARD":
                self.sp_pending = None
            return

        if self.mode == "OFFBOARD":
            self._offboard(t_us)
            return
        # setpoints outside OFFBOARD only prove life
        self.sp_pending = None
        if self.mode == "TAKEOFF":
            self._fly_takeoff(t_us, est)
        elif self.nav is not None and (self.mode in NAV_MODES or (
                self.mode == "HOLD" and self.nav.mode == "LOITER" and self.retreat is None)):
            self._fly_nav(t_us, est)
        elif self.mode == "LAND":
            self._fly_land(t_us, est)
        else:  # HOLD, POSCTL (no RC: holds like Hold)
            self._fly_hold(t_us, est)

    def _offboard_lost(self, t_us: int, est) -> None:
        mode = self.failsafe_mode
        self._enter(mode, f"Failsafe: offboard lost, switching to {MODE_LABELS[mode]}",
                    SEV_CRITICAL, "failsafe")
        self.failsafe = True
        if self.h_m < NEAR_CONTACT_M:
            n = self.normal_ned
            self.retreat = (t_us, tuple(est[0]), (float(n[0]), float(n[1]), float(n[2])))
            self._event(SEV_WARNING, "failsafe",
                        f"Failsafe: tool in contact, retreating {RETREAT_DISTANCE_M:g} m")

    def _init_mode(self, t_us: int, est) -> None:
        self._entry_pending = False
        pos, vel, q, _ = est
        self.target_pos = (float(pos[0]), float(pos[1]), float(pos[2]))
        if self.mode == "HOLD":
            # PX4 Loiter (multirotor): hold where a braking vehicle stops, at this altitude
            # (Navigator::calculate_breaking_stop), not where it was: no overshoot and return
            vx, vy = float(vel[0]), float(vel[1])
            v = math.hypot(vx, vy)
            if v > 0.0:
                d = v * v / (2.0 * HOLD_BRAKE_ACC_M_S2) / v
                self.target_pos = (self.target_pos[0] + vx * d, self.target_pos[1] + vy * d,
                                   self.target_pos[2])
        self.target_yaw = yaw_of(q)
        self.touchdown_us = None
        if self.mode == "TAKEOFF":
            z0 = float(pos[2])
            goal_z = self.takeoff_z_ned_m if self.takeoff_goal_z_ned_m is None \
                else self.takeoff_goal_z_ned_m
            goal = min(goal_z, z0)
            self.takeoff = (t_us, z0, goal)
        if self.mode in NAV_MODES and self.nav is not None:
            self.nav.activate(self.mode, t_us, est, self.landed)

    def _reset_rate_loop(self) -> None:
        self.pid_int = [0.0, 0.0, 0.0]
        self.prev_gyro = None
        self.offboard_fresh = True

    def _hold_rates(self, wx: float, wy: float, wz: float) -> None:
        """w_d = (wx, wy, wz) over the whole period, no feed-forward (R written directly)."""
        R = self.R
        R[K.R_WD0] = wx
        R[K.R_WD0 + 1] = wy
        R[K.R_WD0 + 2] = wz
        for i in range(3):
            R[K.R_DWD + i] = 0.0
            R[K.R_WFF + i] = 0.0
        self.wd_end = (float(wx), float(wy), float(wz))

    def _offboard(self, t_us: int) -> None:
        sp = self.sp_pending
        self.sp_pending = None
        if sp is None:  # no new setpoint this period: hold the last one (reached)
            self.wd0 = self.wd_end
            self.dwd = (0.0, 0.0, 0.0)
            self.wdot_ff = (0.0, 0.0, 0.0)
            return
        wx, wy, wz, tn = sp
        self.setpoint_norm = tn
        self.thrust_n = tn * self.max_thrust_n
        if self.offboard_fresh or self.controller == "px4":   # PX4 holds each setpoint, no ramp
            self.offboard_fresh = False
            self._hold_rates(wx, wy, wz)
            return
        sx, sy, sz = self.wd_end
        inv_t = 1.0 / self.control_period_s
        inv_n = 1.0 / self.n_sub
        ex, ey, ez = wx - sx, wy - sy, wz - sz
        self.wd0 = (sx, sy, sz)
        self.dwd = (ex * inv_n, ey * inv_n, ez * inv_n)
        self.wdot_ff = (ex * inv_t, ey * inv_t, ez * inv_t)
        self.wd_end = (wx, wy, wz)

    def _idle(self) -> None:
        self.thrust_n = 0.0
        self.setpoint_norm = 0.0
        self._hold_rates(0.0, 0.0, 0.0)
        self.pid_int = [0.0, 0.0, 0.0]

    def _retreat_target(self, t_us: int):
        """(pos, vel, acc) of the failsafe retreat (minimum jerk along n), and whether it is done."""
        t0, p0, n = self.retreat
        dur = RETREAT_DISTANCE_M / RETREAT_SPEED_M_S
        t = (t_us - t0) * 1e-6
        s, sd, sdd = _min_jerk(t, dur)
        d = RETREAT_DISTANCE_M
        pos = (p0[0] + n[0] * d * s, p0[1] + n[1] * d * s, p0[2] + n[2] * d * s)
        vel = (n[0] * d * sd, n[1] * d * sd, n[2] * d * sd)
        acc = (n[0] * d * sdd, n[1] * d * sdd, n[2] * d * sdd)
        return pos, vel, acc, t >= dur

    def _fly_hold(self, t_us: int, est) -> None:
        if self.retreat is not None:
            pos, vel, acc, done = self._retreat_target(t_us)
            if done:
                self.target_pos = pos
                self.retreat = None
            self._position_control(est, pos, vel, False, acc)
            return
        if self.landed:
            self._idle()
            return
        self._position_control(est, self.target_pos, (0.0, 0.0, 0.0), False)

    def _fly_takeoff(self, t_us: int, est) -> None:
        if self.takeoff is None:
            self._init_mode(t_us, est)
        t0, z0, goal = self.takeoff
        dz = goal - z0
        dur = max(abs(dz) / TAKEOFF_SPEED_M_S, 0.5)
        t = (t_us - t0) * 1e-6
        s, sd, sdd = _min_jerk(t, dur)
        if t >= dur and abs(est[0][2] - goal) < TAKEOFF_DONE_M:
            self._enter("HOLD", "Takeoff complete, holding", SEV_INFO)
            self._init_mode(t_us, est)
            self.target_pos = (self.target_pos[0], self.target_pos[1], goal)
            self._fly_hold(t_us, est)
            return
        tp = self.target_pos
        self._position_control(est, (tp[0], tp[1], z0 + dz * s), (0.0, 0.0, dz * sd), False,
                               (0.0, 0.0, dz * sdd))

    def _fly_land(self, t_us: int, est) -> None:
        if self.retreat is not None:
            pos, vel, acc, done = self._retreat_target(t_us)
            if done:
                self.target_pos = pos
                self.retreat = None
            self._position_control(est, pos, vel, False, acc)
            return
        if self.landed:
            if self.touchdown_us is None:
                self.touchdown_us = t_us
            frac = 1.0 - (t_us - self.touchdown_us) * 1e-6 / LAND_SPOOLDOWN_S
            if frac <= 0.0:
                self._idle()
                return
            self._position_control(est, self.target_pos, (0.0, 0.0, self.land_speed), True)
            self.thrust_n *= frac
            return
        self._position_control(est, self.target_pos, (0.0, 0.0, self.land_speed), True)

    def _fly_nav(self, t_us: int, est) -> None:
        """AUTO.MISSION / AUTO.RTL / a repositioned Hold: the navigator's setpoint."""
        nav = self.nav
        nav.params.MPC_LAND_SPEED = self.land_speed          # the parameters the plant keeps
        nav.params.MIS_TAKEOFF_ALT = -self.takeoff_z_ned_m   # here (PARAM_SET's effect)
        sp = nav.update(t_us, est, self.landed)
        for sev, text in nav.events:
            self._event(sev, "navigator", text)
        nav.events.clear()
        if nav.request_mode is not None and nav.request_mode != self.mode:
            mode = nav.request_mode
            nav.request_mode = None
            self._enter(mode, f"Mode changed to {MODE_LABELS[mode]}", SEV_INFO)
            self._init_mode(t_us, est)
            sp = nav.update(t_us, est, self.landed)
        if self.landed and not nav.landing and not self._climbing(sp, est):
            self._idle()
            return
        self._fly_setpoint(t_us, est, sp)

    @staticmethod
    def _climbing(sp, est) -> bool:
        """Whether a setpoint asks a landed vehicle to go up (a take-off)."""
        pz, vz = sp.position_ned_m[2], sp.velocity_ned_m_s[2]
        return (math.isfinite(pz) and pz < est[0][2] - 0.05) or (math.isfinite(vz) and vz < 0.0)

    def _fly_setpoint(self, t_us: int, est, sp) -> None:
        """The adapter from PX4's trajectory_setpoint (sitl_plant.setpoint, NaN = unset) to the
        plant's position controller: unset position components hold the estimate (no position
        error), unset velocities / accelerations are 0, z position unset = z velocity control;
        a landed vehicle descending spools down like Land. PX4's PositionControl replaces the
        controller behind this one call."""
        pos = est[0]
        p, v, a = sp.position_ned_m, sp.velocity_ned_m_s, sp.acceleration_ned_m_s2
        if math.isfinite(sp.yaw_rad):
            self.target_yaw = sp.yaw_rad
        z_vel_only = not math.isfinite(p[2])
        p_t = tuple(float(p[i]) if math.isfinite(p[i]) else float(pos[i]) for i in range(3))
        v_t = tuple(float(c) if math.isfinite(c) else 0.0 for c in v)
        a_ff = tuple(float(c) if math.isfinite(c) else 0.0 for c in a)
        if z_vel_only and v_t[2] > 0.0 and self.landed:
            if self.touchdown_us is None:
                self.touchdown_us = t_us
            frac = 1.0 - (t_us - self.touchdown_us) * 1e-6 / LAND_SPOOLDOWN_S
            if frac <= 0.0:
                self._idle()
                return
            self._position_control(est, p_t, v_t, True, a_ff)
            self.thrust_n *= frac
            return
        self._position_control(est, p_t, v_t, z_vel_only, a_ff)

    # ------------------------------------------------------------------ position controller
    def _position_control(self, est, p_t, v_t, z_velocity_only: bool,
                          a_ff=(0.0, 0.0, 0.0)) -> None:
        """PD on position/velocity (+ acceleration feed-forward, NED) -> thrust vector ->
        attitude -> rate setpoint and thrust."""
        pos, vel, q, _ = est
        kp, kd = self.kp, self.kd
        ax = kp * (p_t[0] - pos[0]) + kd * (v_t[0] - vel[0]) + a_ff[0]
        ay = kp * (p_t[1] - pos[1]) + kd * (v_t[1] - vel[1]) + a_ff[1]
        if z_velocity_only:
            az = kd * (v_t[2] - vel[2]) + a_ff[2]
        else:
            az = kp * (p_t[2] - pos[2]) + kd * (v_t[2] - vel[2]) + a_ff[2]
        ah = math.hypot(ax, ay)
        if ah > MAX_ACC_HOR_M_S2:
            s = MAX_ACC_HOR_M_S2 / ah
            ax, ay = ax * s, ay * s
        m, g = self.mass_kg, G_M_S2
        a_up_max = 0.9 * self.max_thrust_n / m - g
        az = _clamp(az, -a_up_max, MAX_ACC_DOWN_M_S2)
        # desired lambda * (body z in NED): -lambda R e3 = m (a - g e3)
        tx, ty, tz = -m * ax, -m * ay, m * (g - az)
        th = math.hypot(tx, ty)
        lim = tz * math.tan(MAX_TILT_RAD)
        if th > lim:
            s = lim / th
            tx, ty = tx * s, ty * s
        tn = math.sqrt(tx * tx + ty * ty + tz * tz)
        b3x, b3y, b3z = tx / tn, ty / tn, tz / tn
        w, x, y, z = q
        r02 = 2.0 * (x * z + w * y)
        r12 = 2.0 * (y * z - w * x)
        r22 = 1.0 - 2.0 * (x * x + y * y)
        lam = tx * r02 + ty * r12 + tz * r22
        thrust = _clamp(lam, 0.0, self.max_thrust_n)
        self.thrust_n = thrust
        self.setpoint_norm = thrust / self.max_thrust_n
        # desired attitude: body z along b3, heading target_yaw
        cy, sy = math.cos(self.target_yaw), math.sin(self.target_yaw)
        b2x, b2y, b2z = b3y * 0.0 - b3z * sy, b3z * cy - b3x * 0.0, b3x * sy - b3y * cy
        n2 = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
        b2x, b2y, b2z = b2x / n2, b2y / n2, b2z / n2
        b1x, b1y, b1z = b2y * b3z - b2z * b3y, b2z * b3x - b2x * b3z, b2x * b3y - b2y * b3x
        qd = _quat_from_matrix(b1x, b2x, b3x, b1y, b2y, b3y, b1z, b2z, b3z)
        self.q_des = qd
        # error quaternion q_e = conj(q) * q_d (body frame)
        dw, dx, dy, dz = qd
        ew = w * dw + x * dx + y * dy + z * dz
        ex = w * dx - x * dw - y * dz + z * dy
        ey = w * dy + x * dz - y * dw - z * dx
        ez = w * dz - x * dy + y * dx - z * dw
        k = 2.0 * self.k_att * (1.0 if ew >= 0.0 else -1.0)
        lx, ly, lz = RATE_LIMITS_RAD_S
        self._hold_rates(_clamp(k * ex, -lx, lx), _clamp(k * ey, -ly, ly),
                         _clamp(k * ez, -lz, lz))

    # ------------------------------------------------------------------ rate loop
    def rate_torque(self, i: int, gyro, force, torque):
        """Body torque command (FRD, N m) for physics substep i of this period
        (`sitl_plant.kernels.rate_torque` on this autopilot's R, RP).

        gyro: measured body rates (FRD rad/s); force / torque: the tool sensor's latest sample
        (environment on the tool, body FRD, N and N m at the tip)."""
        g0, g1, g2 = gyro
        f0, f1, f2 = force
        q0, q1, q2 = torque
        return K.rate_torque(self.R, self.RP, i, float(g0), float(g1), float(g2), float(f0),
                             float(f1), float(f2), float(q0), float(q1), float(q2))

    def rates_setpoint_end(self):
        """w_d at the end of the current period (what ATTITUDE_TARGET echoes), FRD rad/s."""
        return self.wd_end


def _r_vector(offset: int, doc: str):
    def get(self):
        return tuple(self.R[offset:offset + 3].tolist())

    def set(self, value):
        R = self.R
        x, y, z = value
        R[offset] = x
        R[offset + 1] = y
        R[offset + 2] = z
    return property(get, set, doc=doc)


def _r_flag(offset: int, doc: str):
    def get(self):
        return self.R[offset] != 0.0

    def set(self, value):
        self.R[offset] = 1.0 if value else 0.0
    return property(get, set, doc=doc)


def _thrust_get(self) -> float:
    return float(self.R[K.R_THRUST_CMD])


def _thrust_set(self, value) -> None:
    self.R[K.R_THRUST_CMD] = float(value)


def _pid_int_get(self) -> list:
    return self.R[K.R_PID_INT:K.R_PID_INT + 3].tolist()


def _pid_int_set(self, value) -> None:
    R = self.R
    x, y, z = value
    R[K.R_PID_INT] = x
    R[K.R_PID_INT + 1] = y
    R[K.R_PID_INT + 2] = z


def _prev_gyro_get(self):
    if self.R[K.R_HAS_PREV] == 0.0:
        return None
    return tuple(self.R[K.R_PREV_GYRO:K.R_PREV_GYRO + 3].tolist())


def _prev_gyro_set(self, value) -> None:
    if value is None:
        self.R[K.R_HAS_PREV] = 0.0
    else:
        self.R[K.R_PREV_GYRO:K.R_PREV_GYRO + 3] = [float(c) for c in value]
        self.R[K.R_HAS_PREV] = 1.0


# the rate loop's state: named views of the kernel array R
Autopilot.armed = _r_flag(K.R_ARMED, "armed (motors run)")
Autopilot.landed = _r_flag(K.R_LANDED, "land detector (the physics' `landed`), kept by the owner")
Autopilot.thrust_n = property(_thrust_get, _thrust_set, doc="collective thrust command, N")
Autopilot.wd0 = _r_vector(K.R_WD0, "w_d at substep 0 of the period, FRD rad/s")
Autopilot.dwd = _r_vector(K.R_DWD, "w_d increment per substep, FRD rad/s")
Autopilot.wdot_ff = _r_vector(K.R_WFF, "rate feed-forward, FRD rad/s^2")
Autopilot.pid_int = property(_pid_int_get, _pid_int_set, doc="PID integrator, FRD N m")
Autopilot.prev_gyro = property(_prev_gyro_get, _prev_gyro_set,
                               doc="the PID's previous gyro sample (None: none yet)")
