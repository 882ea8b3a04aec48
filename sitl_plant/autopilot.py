"""The plant's autopilot: PX4's modes, arming, offboard entry/loss, its own position controller
and the rate loop. Pure: state in, state out; simulated time in integer microseconds; no I/O.

What it does is on `Autopilot`; the contract is docs/WIRE.md, the PX4 source facts DEVNOTES "PX4 in
the plant, as read from PX4's source", the rate loop THEORY 9, the arrays DEVNOTES
"sitl_plant/" (`autopilot_kernels`, `kernels`). Frames: world NED, body FRD, quaternions wxyz.
"""

from __future__ import annotations

import math

import numpy as np

from aerotool.mission.model import G_M_S2
from aerotool.wire import px4

from . import autopilot_kernels as AK
from . import kernels as K
from . import px4 as X4
from . import px4_mc as MC
from .autopilot_kernels import (  # re-exported: the constants' old home
    COM_DISARM_LAND_US, LAND_SPOOLDOWN_S, LANDED_STATE_IN_AIR, LANDED_STATE_LANDING,
    LANDED_STATE_ON_GROUND, LANDED_STATE_TAKEOFF, LANDED_STATE_UNDEFINED,
    OFFBOARD_STREAM_MAX_GAP_US, TAKEN_OFF_AFTER_US, WANT_TAKEOFF_AGE_US,
)
from .setpoint import NAN, TrajectorySetpoint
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
PREVENT_ARMING = ("LAND", "RTL")         # mode_requirements.cpp mode_req_prevent_arming
ARMING_DENIED_HEALTH = "Arming denied: Resolve system health failures first"
"""Commander::arm's text when HealthAndArmingChecks::canArm fails (the mode's requirements)."""
FAILSAFE_MODES = {"hold": "HOLD", "land": "LAND", "return": "RTL", "position": "RTL"}
"""[plant] failsafe_action -> the mode offboard loss gives (COM_OBL_RC_ACT 5, 4, 3, 0): Position
needs RC, so without RC PX4's failsafe falls back to Return (failsafe.cpp)."""


def failsafe_mode_of(action: str) -> str:
    return FAILSAFE_MODES[action]
NEAR_CONTACT_M = 0.05                    # failsafe retreat when the tool tip is this close
RETREAT_DISTANCE_M = 0.3                 # retreat along the surface normal, m
RETREAT_SPEED_M_S = 0.3                  # mean retreat speed (minimum-jerk profile), m/s
TAKEOFF_SPEED_M_S = 1.0                  # AUTO.TAKEOFF mean climb rate (minimum-jerk profile), m/s
TAKEOFF_DONE_M = 0.1                     # take-off complete within this of the goal, m
HOLD_BRAKE_ACC_M_S2 = 3.0                # Hold's braking-distance deceleration (PX4 MPC_ACC_HOR)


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


# a scalar kernel called from Python runs as plain Python (a numba dispatch costs more)
_landed_state = getattr(AK.landed_state, "py_func", AK.landed_state)


def _est_args(est) -> tuple:
    """An estimate (pos NED, vel NED, quat wxyz, rates FRD) as the kernels' ten floats."""
    pos, vel, q, _ = est
    return (float(pos[0]), float(pos[1]), float(pos[2]), float(vel[0]), float(vel[1]),
            float(vel[2]), float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def yaw_of(q) -> float:
    """Heading (ZYX yaw) of a wxyz quaternion, rad."""
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class Autopilot:
    """PX4-like flight controller state machine and controllers.

    The owner (the plant core) calls, in this order each control period:
      `update(t_us, est)` once (mode logic, failsafes, position/attitude control or offboard
      setpoint), then `rate_torque(i, gyro, force, torque)` for each physics substep i, reading
      `thrust_n` (collective thrust command, N). It keeps `landed`, `h_m` and `normal_ned` current
      from the physics (the land detector and the contact check). Commands: `arm`, `disarm`,
      `set_mode`, `on_setpoint`. `events` is a list of (severity, name, text) for the owner to
      drain; `state_seq` increases on every mode / arming / failsafe change.

    Frames: world NED (e3 down), body FRD, quaternions (w, x, y, z) rotate body -> world.

    What it does (docs/WIRE.md, the PX4 contract):
    - Modes POSCTL (the boot mode; without RC it holds position like Hold), TAKEOFF, HOLD, LAND,
      MISSION, RTL, OFFBOARD with PX4's custom_mode (`wire.px4`). MISSION, RTL and a Hold with a
      DO_REPOSITION target are flown by the navigator (`sitl_plant.navigator`, `self.nav`, set by
      the owner): its TrajectorySetpoint goes through `_fly_setpoint` to `_fly_trajectory`. Mode and
      arming changes bump `state_seq` so the endpoint can send a HEARTBEAT at once.
    - Arming checks (`arm`): the estimate is not valid in the first 1.0 s after boot (EKF
      convergence), the vehicle must be landed; param2 = 21196 forces past the landed check only
      (PX4 runs its preflight checks on a MAVLink arm command even when forced). Disarm in the air
      only when forced. Auto-disarm 2 s after landing (COM_DISARM_LAND) in Land, and in any mode
      once the vehicle has flown since arming.
    - Offboard entry (PX4's OffboardChecks): a setpoint received within COM_OF_LOSS_T
      (`offboard_loss_timeout_s`, simulated). Setpoints are honoured only in OFFBOARD: body rates +
      thrust (`on_setpoint`), attitude + thrust (`on_attitude_setpoint`, through PX4's attitude
      controller) or a trajectory_setpoint (`on_trajectory_setpoint`: position / velocity /
      acceleration, through PX4's position controller with its take-off logic). Offboard loss: no
      setpoint for `offboard_loss_timeout_s` in OFFBOARD -> `failsafe_action` (Hold or Land; PX4's
      COM_OBL_RC_ACT default 0 "position" falls back to Hold without RC), system_status CRITICAL.
      With the tool tip in or near contact (h < 0.05 m) the failsafe first retreats 0.3 m along the
      surface normal (a 1 s minimum-jerk move of the centre of mass), then holds (or lands). TAKEOFF
      climbs to [task] takeoff_altitude_m (minimum jerk, ~1 m/s) and switches to Hold.
    - Hold holds where a braking vehicle stops (PX4 Loiter's calculate_breaking_stop: the horizontal
      velocity at entry braked at HOLD_BRAKE_ACC_M_S2, at the entry altitude), not the entry point.
    - Hold / Land / POSCTL / TAKEOFF (and offboard trajectory setpoints) fly PX4's multicopter
      position and attitude controllers (`sitl_plant.px4_mc`, the MPC_* and MC_* parameters of
      [px4]) on a TrajectorySetpoint through `_fly_trajectory`, once per control period: body-rate
      setpoint and normalised thrust into the rate loop. While landed, Hold / POSCTL idle (motors at
      zero thrust) like PX4's land detector keeps a landed vehicle on the ground until a take-off.
    - The rate loop (`rate_torque`, written once in `sitl_plant.kernels.rate_torque`; its state and
      gains are the arrays `R` and `RP`, which `armed`, `landed`, `thrust_n`, `wd0`, `dwd`,
      `wdot_ff`, `pid_int`, `prev_gyro` are named views of), every physics step: paper (THEORY 9,
      corrected (18)): tau = w x J w + J (wdot_ff - beta (w - w_d)) - tau_c with w the gyro and
      tau_c = d x f + tau_tip from the plant's own tool force/torque sensor (body FRD). Offboard
      rate setpoints are the rate to be reached at the END of the control period: w_d ramps linearly
      from the previous setpoint to the new one across the period and wdot_ff = (sp_k - sp_{k-1}) /
      T (first setpoint of an offboard session: w_d = sp, wdot_ff = 0). pid: PX4-style rate PID (P,
      I with anti-windup, D on the measured rate) + w x J w. Normalised thrust on the wire = lambda
      / max_thrust_n. Disarmed: motors off.
    - The commander's state is the array `A` (`sitl_plant.autopilot_kernels`; `mode`, `sp_pending`,
      `landed_since_us`, `wd_end`, `target_pos`, ... are views of it) and its per-period arithmetic
      is those kernels' (the fused in-process loop calls the same); this class is the supervisor:
      mode changes, events, strings, the navigator, the retreat / brake / take-off targets.
    """

    def __init__(self, mission):
        v, p = mission.vehicle, mission.plant
        self.A = np.zeros(AK.A_SIZE)   # the commander's state (autopilot_kernels A layout)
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
        self.land_speed = p.land_speed_m_s
        # PX4's position / attitude controllers (px4_mc): PX4's rate loop flies MPC_THR_HOVER;
        # the paper / pid loops' thrust is linear, their hover thrust m g / max thrust (what
        # PX4's hover-thrust estimator converges to)
        hover = None if self.controller == "px4" else self.mass_kg * G_M_S2 / self.max_thrust_n
        self.MP = MC.setup(mission.px4, hover)
        self.MS = np.zeros(MC.MS_SIZE)
        MC.reset(self.MS, self.MP)
        self.SP = np.full(MC.SP_SIZE, math.nan)
        self._pc_active = False         # the position controller ran in the last period
        self._pc_was_active = False
        self.takeoff_z_ned_m = -mission.task.takeoff_altitude_m
        self.failsafe_mode = failsafe_mode_of(p.failsafe_action)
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
        self.mode = "HOLD"              # PX4 boots in AUTO.LOITER (UserModeIntention's default)
        self.user_mode = self.mode      # the mode the user asked for last (PX4's user intention)
        self.mode_after_disarm = self.mode   # UserModeIntention::_nav_state_after_disarming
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
        self.sp_sub = 0                 # the physics substep sp_pending takes effect at (PX4 loop)
        self.sp_kind = "rates"          # the kind of the latest setpoint: rates|attitude|trajectory
        self.att_sp = None              # (qw, qx, qy, qz, thrust_norm, yaw_rate or NaN)
        self.traj_sp: TrajectorySetpoint | None = None
        self.offboard_fresh = True
        self.setpoint_norm = 0.0        # normalised thrust of the setpoint in force

        # position-controller targets (set at mode entry)
        self._entry_pending = True
        self.target_pos = (0.0, 0.0, 0.0)
        self.target_yaw = 0.0
        self.q_des = (1.0, 0.0, 0.0, 0.0)
        self.retreat = None             # (t0_us, p0, n) while a failsafe retreat runs
        self.brake = None               # (t0_us, (x0, y0), (vx0, vy0)) while Hold brakes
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
        """MAV_LANDED_STATE for EXTENDED_SYS_STATE (autopilot_kernels.landed_state)."""
        nav = self.nav
        nav_landing = self.mode in NAV_MODES and nav is not None and nav.landing
        return _landed_state(self.landed, self.armed, self.A[AK.A_MODE],
                             self.takeoff is not None, nav_landing)

    def estimate_valid(self, t_us: int) -> bool:
        return t_us >= ESTIMATE_VALID_AFTER_US

    def stream_ok(self, t_us: int) -> bool:
        """PX4's offboard entry rule (commander OffboardChecks): a setpoint arrived within
        COM_OF_LOSS_T before t_us (a position / velocity one also needs a valid estimate)."""
        if self.sp_last_us is None or t_us - self.sp_last_us > self.loss_timeout_us:
            return False
        return self.sp_kind != "trajectory" or self.estimate_valid(t_us)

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
        elif ((self.user_mode == "OFFBOARD" or self.mode == "OFFBOARD")
              and not self.stream_ok(t_us)) or self.mode in PREVENT_ARMING:
            # HealthAndArmingChecks::canArm(nav_state): the intended mode cannot run (Offboard
            # without a setpoint stream) or the mode prevents arming (Land, RTL)
            reason = ARMING_DENIED_HEALTH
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
        MC.reset(self.MS, self.MP)
        self.MS[MC.MS_TKO_STATE] = MC.TKO_SPOOLUP      # Takeoff: spool-up counted from arming
        self.MS[MC.MS_ARMED_SINCE] = t_us * 1e-6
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
        # UserModeIntention::onDisarm: back to the last user mode that does not prevent arming
        # (Offboard too without a stream: disarmed, PX4's failsafe adds no fallback; measured)
        self.user_mode = self.mode_after_disarm
        mode = self.user_mode
        if self.mode != mode:
            self._enter(mode, f"Mode changed to {MODE_LABELS[mode]}", SEV_INFO)
        return MAV_RESULT_ACCEPTED, None

    def set_mode(self, t_us: int, name: str | None):
        """DO_SET_MODE to a mode name (None = not a PX4 mode we fly) -> (MAV_RESULT, text)."""
        if name is None or name not in MODE_LABELS:
            text = "Mode change denied: mode not supported"
            self._event(SEV_WARNING, "mode", text)
            return MAV_RESULT_UNSUPPORTED, text
        if name == "OFFBOARD" and self.armed and self.mode != "OFFBOARD" \
                and not self.stream_ok(t_us):
            # disarmed, UserModeIntention::change always allows it, and the failsafe state
            # machine adds no mode fallback while disarmed: PX4 shows Offboard without a
            # setpoint stream (measured on PX4 SIH); arming then waits for the stream
            text = "Offboard denied: no recent setpoint (COM_OF_LOSS_T)"
            self._event(SEV_CRITICAL, "mode", text)
            return MAV_RESULT_TEMPORARILY_REJECTED, text
        if name == "MISSION" and name != self.mode and (self.nav is None or not self.nav.valid):
            text = "Mode change denied: no valid mission"
            self._event(SEV_CRITICAL, "mode", text)
            return MAV_RESULT_TEMPORARILY_REJECTED, text
        self._intend(name)
        if name == self.mode and not self.failsafe:
            return MAV_RESULT_ACCEPTED, None
        self._enter(name, f"Mode changed to {MODE_LABELS[name]}", SEV_INFO)
        return MAV_RESULT_ACCEPTED, None

    def _intend(self, name: str) -> None:
        """The user's mode intention (UserModeIntention::change): kept for after disarming unless
        the mode prevents arming or is a take-off."""
        self.user_mode = name
        if name not in PREVENT_ARMING and name != "TAKEOFF":
            self.mode_after_disarm = name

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

    def on_setpoint(self, t_us: int, wx: float, wy: float, wz: float, thrust_norm: float,
                    sub: int = 0) -> None:
        """A valid SET_ATTITUDE_TARGET (rates rad/s FRD, thrust in [0, 1]) received at t_us.

        Always proof of life; acted on only in OFFBOARD, from the next `update`; with PX4's
        rate loop from physics substep `sub` of that period (it arrives inside the period: the
        previous setpoint is held until then)."""
        if self.sp_kind != "rates":
            self.sp_kind = "rates"
            self.offboard_fresh = True
        AK.rates_setpoint(self.A, t_us, wx, wy, wz, thrust_norm, float(int(sub)))

    def on_attitude_setpoint(self, t_us: int, q, thrust_norm: float,
                             yaw_rate_rad_s: float = NAN) -> None:
        """A SET_ATTITUDE_TARGET with an attitude (wxyz, body -> NED) and thrust in [0, 1]
        (yaw rate: PX4's yaw_sp_move_rate feed-forward, NaN = none), received at t_us: PX4's
        attitude controller flies it in OFFBOARD, held until the next one."""
        AK.proof_of_life(self.A, t_us)
        self.sp_kind = "attitude"
        self.sp_pending = None
        w, x, y, z = (float(c) for c in q)
        n = math.sqrt(w * w + x * x + y * y + z * z)
        self.att_sp = (w / n, x / n, y / n, z / n, float(thrust_norm), float(yaw_rate_rad_s))

    def on_trajectory_setpoint(self, t_us: int, sp: TrajectorySetpoint) -> None:
        """A trajectory_setpoint (SET_POSITION_TARGET_*) received at t_us: PX4's position
        controller flies it in OFFBOARD, held until the next one."""
        AK.proof_of_life(self.A, t_us)
        self.sp_kind = "trajectory"
        self.sp_pending = None
        self.traj_sp = sp

    # ------------------------------------------------------------------ control period
    def arrays(self) -> tuple:
        """The kernels' arrays of the rate loop and the commander, as the fused loop
        (aerotool.inprocess.fastloop) takes them: (R, RP, A, MS, MP, SP)."""
        return self.R, self.RP, self.A, self.MS, self.MP, self.SP

    def steady(self) -> bool:
        """Whether the coming control periods are the commander's steady arithmetic alone, what
        `autopilot_kernels` does on `arrays()` without this class (`begin`, `offboard_rates`,
        `fly_land`): armed, in OFFBOARD on body-rate setpoints or in LAND, no failsafe, no mode
        entry pending, no retreat or take-off running. The fused loop
        (aerotool.inprocess.fastloop) runs the periods only while this holds."""
        return (self.armed and self.mode in ("OFFBOARD", "LAND") and not self.failsafe
                and (self.mode == "LAND" or self.sp_kind == "rates")
                and not self._entry_pending and self.retreat is None and self.takeoff is None)

    def update(self, t_us: int, est) -> None:
        """One control period starting at t_us. `est` = (pos_ned, vel_ned, quat_wxyz, rates_frd).

        Runs the land detector bookkeeping, offboard-loss failsafe, auto-disarm, the mode's
        controller; leaves `thrust_n` and the w_d ramp for `rate_torque`."""
        A, R = self.A, self.R
        todo = AK.begin(A, R, t_us)
        if todo == AK.BEGIN_LOST:
            if self.armed:           # PX4's failsafe state machine acts on an armed vehicle only
                self._offboard_lost(t_us, est)
            todo = AK.BEGIN_DISARM if AK.disarm_due(A, R, t_us) else 0
        if AK.land_changed(A, R):                # Commander: the land detector's texts
            self._event(SEV_INFO, "land_detector",
                        "Landing detected" if self.landed else "Takeoff detected")
        A[AK.A_WAS_LANDED] = 1.0 if self.landed else 0.0
        if todo == AK.BEGIN_DISARM:
            self.disarm(t_us, force=True, text="Disarmed by landing")
        if (not self.armed and self.user_mode == "OFFBOARD" and self.mode != "OFFBOARD"
                and self.stream_ok(t_us)):  # the intention can run now: it becomes the mode
            self._enter("OFFBOARD", "Mode changed to Offboard", SEV_INFO)
        if self._entry_pending:
            self._init_mode(t_us, est)

        if not self.armed:
            AK.idle(A, R, self.MS)
            if self.mode != "OFFBOARD":
                self.sp_pending = None
            return

        if self.mode == "OFFBOARD":
            if self.sp_kind == "trajectory":
                self._fly_trajectory(t_us, est, self.traj_sp, offboard=True)
            elif self.sp_kind == "attitude":
                self._fly_attitude(est)
            else:
                AK.offboard_rates(A, R, self.RP)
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
        if mode == "RTL" and self.nav is None:
            mode = "LAND"          # no navigator to fly RTL: Land
        self._event(SEV_CRITICAL, "commander", "Failsafe activated")     # PX4's text
        self._enter(mode, f"Failsafe: offboard lost, switching to {MODE_LABELS[mode]}",
                    SEV_CRITICAL, "failsafe")                  # the cause: the log's /events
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
        self.brake = None
        if self.mode == "HOLD":
            # PX4 Loiter (multirotor): hold where a braking vehicle stops, at this altitude
            # (Navigator::calculate_breaking_stop), not where it was: no overshoot and return
            vx, vy = float(vel[0]), float(vel[1])
            v = math.hypot(vx, vy)
            # a braking trajectory shorter than one control period would be a full-deceleration
            # kick for a whole period (a 17 deg pitch spike after a take-off at 1 mm/s): hold
            if v > HOLD_BRAKE_ACC_M_S2 * self.control_period_s:
                d = v * v / (2.0 * HOLD_BRAKE_ACC_M_S2) / v
                self.brake = (t_us, self.target_pos[:2], (vx, vy))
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
            self._fly_trajectory(t_us, est, TrajectorySetpoint(pos, vel, acc, self.target_yaw))
            return
        if self.landed:
            AK.idle(self.A, self.R, self.MS)
            return
        if self.brake is not None:
            # the braking trajectory to the stop point (PX4 Loiter's setpoint decelerates at
            # MPC_ACC_HOR from the entry velocity; a step to the stop point overshoots it)
            t0, (x0, y0), (vx, vy) = self.brake
            v = math.hypot(vx, vy)
            t = (t_us - t0) * 1e-6
            if t < v / HOLD_BRAKE_ACC_M_S2:
                a = HOLD_BRAKE_ACC_M_S2
                ux, uy = vx / v, vy / v
                s = v * t - 0.5 * a * t * t
                sp = TrajectorySetpoint((x0 + ux * s, y0 + uy * s, self.target_pos[2]),
                                        (ux * (v - a * t), uy * (v - a * t), 0.0),
                                        (-ux * a, -uy * a, 0.0), self.target_yaw)
                self._fly_trajectory(t_us, est, sp)
                return
            self.brake = None
        self._fly_trajectory(t_us, est, TrajectorySetpoint.hold(self.target_pos, self.target_yaw))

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
        self._fly_trajectory(t_us, est, TrajectorySetpoint(
            (tp[0], tp[1], z0 + dz * s), (0.0, 0.0, dz * sd), (0.0, 0.0, dz * sdd),
            self.target_yaw))

    def _fly_land(self, t_us: int, est) -> None:
        if self.retreat is not None:
            pos, vel, acc, done = self._retreat_target(t_us)
            if done:
                self.target_pos = pos
                self.retreat = None
            self._fly_trajectory(t_us, est, TrajectorySetpoint(pos, vel, acc, self.target_yaw))
            return
        AK.fly_land(self.A, self.R, self.MS, self.MP, self.SP, t_us, *_est_args(est))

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
            AK.idle(self.A, self.R, self.MS)
            return
        self._fly_setpoint(t_us, est, sp)

    @staticmethod
    def _climbing(sp, est) -> bool:
        """Whether a setpoint asks a landed vehicle to go up (a take-off)."""
        pz, vz = sp.position_ned_m[2], sp.velocity_ned_m_s[2]
        return (math.isfinite(pz) and pz < est[0][2] - 0.05) or (math.isfinite(vz) and vz < 0.0)

    def _fly_setpoint(self, t_us: int, est, sp) -> None:
        """The navigator's TrajectorySetpoint (NaN = unset) to PX4's position controller
        (`_fly_trajectory`); a landed vehicle descending spools down like Land."""
        if math.isfinite(sp.yaw_rad):
            self.target_yaw = sp.yaw_rad
        vz = sp.velocity_ned_m_s[2]
        if not math.isfinite(sp.position_ned_m[2]) and math.isfinite(vz) and vz > 0.0 \
                and self.landed:
            MC.set_setpoint(self.SP, sp)
            AK.spool_down(self.A, self.R, self.MS, self.MP, self.SP, t_us, *_est_args(est))
            return
        self._fly_trajectory(t_us, est, sp)

    def _fly_trajectory(self, t_us: int, est, sp: TrajectorySetpoint,
                        offboard: bool = False) -> None:
        """Fly a TrajectorySetpoint for this control period: PX4's position controller, thrust to
        attitude and attitude controller (`px4_mc.fly`) -> body-rate setpoint and thrust for the
        rate loop. The plant's own modes skip PX4's take-off state machine (their take-off and
        landing are their own); OFFBOARD runs it (spool-up, want_takeoff, ramp)."""
        MC.set_setpoint(self.SP, sp)
        AK.fly_trajectory(self.A, self.R, self.MS, self.MP, self.SP, t_us, *_est_args(est),
                          offboard)

    def _fly_attitude(self, est) -> None:
        """OFFBOARD attitude + thrust: PX4's attitude controller on the held setpoint."""
        MS = self.MS
        MS[MC.MS_VEL_INT:MC.MS_VEL_INT + 3] = 0.0      # position control not running
        if self.att_sp is None:
            AK.idle(self.A, self.R, MS)
            return
        qw, qx, qy, qz, tn, yr = self.att_sp
        q = est[2]
        MS[MC.MS_Q_SP:MC.MS_Q_SP + 4] = (qw, qx, qy, qz)
        MC.attitude_control(MS, self.MP, float(q[0]), float(q[1]), float(q[2]), float(q[3]),
                            qw, qx, qy, qz, yr)
        AK.apply_attitude_output(self.A, self.R, MS, float(tn))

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


def _a_view(kind, offset: int, ok: int | None = None, size: int = 1, doc: str = ""):
    """A named view of the commander array A: float, int or bool (size 1), a float tuple
    (size > 1); with `ok`, an Optional that is None while A[ok] is 0."""
    def get(self):
        A = self.A
        if ok is not None and A[ok] == 0.0:
            return None
        if size > 1:
            return tuple(A[offset:offset + size].tolist())
        return A[offset] != 0.0 if kind is bool else kind(A.item(offset))

    def set(self, value):
        A = self.A
        if ok is not None:
            A[ok] = 0.0 if value is None else 1.0
            if value is None:
                return
        if size > 1:
            A[offset:offset + size] = [float(c) for c in value]
        else:
            A[offset] = (1.0 if value else 0.0) if kind is bool else value
    return property(get, set, doc=doc)


def _mode_get(self) -> str:
    return self._mode_name


def _mode_set(self, name: str) -> None:
    self.A[AK.A_MODE] = AK.MODE_CODES[name]     # the kernels read the code; only Python sets it
    self._mode_name = name


# the commander's state: named views of the kernel array A (sitl_plant.autopilot_kernels)
Autopilot.mode = property(_mode_get, _mode_set, doc="the flight mode (MODE_LABELS keys)")
for _name, _view in {
    "t_us": (int, AK.A_T, None, 1, "start of the current control period, us"),
    "landed_since_us": (int, AK.A_LS, AK.A_LS_OK, 1, "landed since, us"),
    "airborne_since_us": (int, AK.A_AB, AK.A_AB_OK, 1, "airborne since, us (armed)"),
    "taken_off": (bool, AK.A_TAKEN, None, 1, "has flown since arming"),
    "touchdown_us": (int, AK.A_TD, AK.A_TD_OK, 1, "Land's touch-down, us"),
    "sp_first_us": (int, AK.A_SPF, AK.A_SPF_OK, 1, "the setpoint stream's start, us"),
    "sp_last_us": (int, AK.A_SPL, AK.A_SPL_OK, 1, "the latest setpoint, us"),
    "sp_pending": (float, AK.A_PEND, AK.A_PEND_OK, 4, "(wx, wy, wz, thrust) not yet applied"),
    "sp_latest": (float, AK.A_LATEST, AK.A_LATEST_OK, 4, "the latest rate setpoint"),
    "sp_sub": (int, AK.A_SUB, None, 1, "the physics substep sp_pending takes effect at"),
    "offboard_fresh": (bool, AK.A_FRESH, None, 1, "the next rate setpoint is held, no ramp"),
    "setpoint_norm": (float, AK.A_NORM, None, 1, "normalised thrust of the setpoint in force"),
    "wd_end": (float, AK.A_WD_END, None, 3, "w_d at the end of the period, FRD rad/s"),
    "target_pos": (float, AK.A_TGT, None, 3, "the position controller's target, NED m"),
    "target_yaw": (float, AK.A_TYAW, None, 1, "the position controller's heading, rad"),
    "q_des": (float, AK.A_QDES, None, 4, "desired attitude, wxyz"),
    "_pc_active": (bool, AK.A_PC_ACTIVE, None, 1, "the position controller ran this period"),
    "_pc_was_active": (bool, AK.A_PC_WAS, None, 1, "... and in the last one"),
    "h_m": (float, AK.A_H, None, 1, "tool tip distance to the surface, kept by the owner"),
    "normal_ned": (float, AK.A_NORMAL, None, 3, "the surface normal (NED), kept by the owner"),
    "loss_timeout_us": (int, AK.A_LOSS_US, None, 1, "COM_OF_LOSS_T, us"),
    "max_thrust_n": (float, AK.A_THRUST_MAX, None, 1, "max collective thrust, N"),
    "control_period_s": (float, AK.A_PERIOD_S, None, 1, "control period, s"),
    "n_sub": (int, AK.A_N_SUB, None, 1, "physics steps per control period"),
    "land_speed": (float, AK.A_LAND_SPEED, None, 1, "Land's descent speed, m/s"),
}.items():
    setattr(Autopilot, _name, _a_view(*_view))
