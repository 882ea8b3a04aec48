"""The plant's autopilot: PX4's modes, arming, offboard entry/loss, its own position controller
and the rate loop. Pure: state in, state out; simulated time in integer microseconds; no I/O.

What it does is on `Autopilot`; the contract is docs/WIRE.md, the PX4 source facts DEVNOTES "PX4 in
the plant, as read from PX4's source", the rate loop THEORY 9, the records DEVNOTES
"sitl_plant/" (`autopilot_kernels`, `kernels`). Frames: world NED, body FRD, quaternions wxyz.

Its state is one-row tables of named records (`mission.jit.Record`; numpy structured when
compiled, `__slots__` rows interpreted), each declared once: `A` (autopilot_kernels.COMMANDER),
`R` / `RP` (kernels.RATE_STATE / RATE_PARAMS), `XT` / `QT` (PX4's rate loop, px4.STATE /
PARAMS), `MS` / `MP` / `SP` (PX4's position and attitude controllers, px4_mc.STATE / PARAMS /
SETPOINT). The supervisor reads them by name (properties over `Record.view` or the row); the
kernels take the tables. Parameters: `parameters_updated(mission)` (PX4's
parameters_updated()) and `apply_parameter(name, value)`, which the endpoint's PARAM_SET calls.
"""

from __future__ import annotations

import math
from operator import attrgetter

from aerotool.mission import jit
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
      gains are the tables `R` and `RP` (kernels.RATE_STATE / RATE_PARAMS), which `armed`,
      `landed`, `thrust_n`, `wd0`, `dwd`, `wdot_ff`, `pid_int`, `prev_gyro` are named views of),
      every physics step: paper (THEORY 9,
      corrected (18)): tau = w x J w + J (wdot_ff - beta (w - w_d)) - tau_c with w the gyro and
      tau_c = d x f + tau_tip from the plant's own tool force/torque sensor (body FRD). Offboard
      rate setpoints are the rate to be reached at the END of the control period: w_d ramps linearly
      from the previous setpoint to the new one across the period and wdot_ff = (sp_k - sp_{k-1}) /
      T (first setpoint of an offboard session: w_d = sp, wdot_ff = 0). pid: PX4-style rate PID (P,
      I with anti-windup, D on the measured rate) + w x J w. Normalised thrust on the wire = lambda
      / max_thrust_n. Disarmed: motors off.
    - The commander's state is the table `A` (`sitl_plant.autopilot_kernels.COMMANDER`; `mode`,
      `sp_pending`, `landed_since_us`, `wd_end`, `target_pos`, ... are views of its fields) and its per-period arithmetic
      is those kernels' (the fused in-process loop calls the same); this class is the supervisor:
      mode changes, events, strings, the navigator, the retreat / brake / take-off targets.
    """

    def __init__(self, mission):
        v, p = mission.vehicle, mission.plant
        self.A = AK.COMMANDER.table(1, jit.ENABLED)    # the commander's state (its kernels')
        self._a = AK.COMMANDER.view(self.A) if jit.ENABLED else self.A[0]   # by name
        self.R = K.RATE_STATE.table(1, jit.ENABLED)    # the rate loop's state and constants
        self._r = K.RATE_STATE.view(self.R) if jit.ENABLED else self.R[0]
        self.RP = K.RATE_PARAMS.table(1, jit.ENABLED)
        RP = self.RP[0]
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
        # PX4's position / attitude controllers (px4_mc): PX4's rate loop flies MPC_THR_HOVER;
        # the paper / pid loops' thrust is linear, their hover thrust m g / max thrust (what
        # PX4's hover-thrust estimator converges to)
        hover = None if self.controller == "px4" else self.mass_kg * G_M_S2 / self.max_thrust_n
        self.MP = MC.setup(mission.px4, hover)     # px4_mc's tables: PARAMS, STATE, SETPOINT
        self.MS = MC.new_state(self.MP[0])
        self.SP = MC.new_setpoint()
        self._pc_active = False         # the position controller ran in the last period
        self._pc_was_active = False
        self.nav = None                 # the navigator (AUTO.MISSION / RTL / goto), set by the owner
        self.takeoff_goal_z_ned_m = None  # NAV_TAKEOFF's altitude (None: takeoff_altitude_m)
        RP.mode = {"pid": K.RATE_PID, "paper": K.RATE_PAPER,
                   "px4": K.RATE_PX4}[self.controller]
        self.XT = X4.new_state()        # PX4's rate loop (sitl_plant.px4 STATE, PARAMS)
        self._x = X4.STATE.view(self.XT) if jit.ENABLED else self.XT[0]
        self.QT = X4.PARAMS.table(1, jit.ENABLED)
        RP.beta = float(self.beta)
        RP.j[:] = [float(c) for c in (self.jx, self.jy, self.jz)]
        RP.tip_offset[:] = [float(c) for c in (self.d1, self.d2, self.d3)]
        RP.pid_p[:] = [float(c) for c in self.pid_p]
        RP.pid_i[:] = [float(c) for c in self.pid_i]
        RP.pid_d[:] = [float(c) for c in self.pid_d]
        RP.torque_max[:] = [float(c) for c in self.max_torque_nm]
        RP.dt = float(self.dt_s)
        # the parameters: PX4's controllers' PARAMS, its rate loop's constants and tick divider,
        # the loss timeout, the failsafe, the take-off altitude, the land speed (one place)
        self.parameters_updated(mission)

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
        return _landed_state(self.landed, self.armed, self._a.mode,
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
        MC.reset_armed(self.MS, self.MP, t_us * 1e-6)  # Takeoff: spool-up counted from arming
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
        """The kernels' tables of the rate loops and the commander, as the fused loop
        (aerotool.inprocess.fastloop) takes them: (R, RP, XT, QT, A, MS, MP, SP)."""
        return self.R, self.RP, self.XT, self.QT, self.A, self.MS, self.MP, self.SP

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
        land_changed = todo & AK.BEGIN_LAND_CHANGED   # (begin took the new state as reported)
        todo &= ~AK.BEGIN_LAND_CHANGED
        if todo == AK.BEGIN_LOST:
            if self.armed:           # PX4's failsafe state machine acts on an armed vehicle only
                self._offboard_lost(t_us, est)
            todo = AK.BEGIN_DISARM if AK.disarm_due(A, R, t_us) else 0
        if land_changed:                         # Commander: the land detector's texts
            self._event(SEV_INFO, "land_detector",
                        "Landing detected" if self.landed else "Takeoff detected")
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
        if self.att_sp is None:
            AK.idle(self.A, self.R, self.MS)          # (resets the velocity integral too)
            return
        qw, qx, qy, qz, tn, yr = self.att_sp
        q = est[2]
        AK.fly_attitude(self.A, self.R, self.MS, self.MP, float(q[0]), float(q[1]), float(q[2]),
                        float(q[3]), qw, qx, qy, qz, yr, float(tn))

    # ------------------------------------------------------------------ parameters
    def parameters_updated(self, mission) -> None:
        """PX4's parameters_updated(): re-read every parameter the autopilot flies with from
        `mission` (already validated: sitl_plant.endpoint.parameters checks a PARAM_SET as the
        mission file is checked, then calls this). In place: the tables keep their identity (the
        fused in-process loop holds them), so the next period flies the new values. What it
        reads: [px4] into PX4's position / attitude controllers (px4_mc PARAMS) and, under PX4's
        rate loop, into its constants and tick divider (px4 PARAMS, RATE_PARAMS.px4_div); the
        navigator's [px4] parameters (MPC_XY_VEL_MAX, ...); COM_OF_LOSS_T ([plant]
        offboard_loss_timeout_s), COM_OBL_RC_ACT (failsafe_action), MPC_LAND_SPEED
        (land_speed_m_s), MIS_TAKEOFF_ALT ([task] takeoff_altitude_m)."""
        p = mission.plant
        hover = None if self.controller == "px4" else self.mass_kg * G_M_S2 / self.max_thrust_n
        MC.PARAMS.assign(self.MP[0], MC.setup(mission.px4, hover)[0])
        if self.controller == "px4":
            X4.PARAMS.assign(self.QT[0], X4.setup(mission, p.physics_rate_hz)[0])
            self.RP[0].px4_div = p.physics_rate_hz // mission.px4.IMU_GYRO_RATEMAX
        if self.nav is not None:
            self.nav.parameters_updated(mission.px4)
        self.loss_timeout_us = int(round(p.offboard_loss_timeout_s * 1e6))
        self.failsafe_mode = failsafe_mode_of(p.failsafe_action)
        self.takeoff_z_ned_m = -mission.task.takeoff_altitude_m
        self.land_speed = p.land_speed_m_s

    def apply_parameter(self, name: str, value: float) -> bool:
        """A PX4 parameter with no mission field (the navigator's RTL_*, NAV_ACC_RAD,
        MPC_XY_CRUISE, ...: sitl_plant.navigator.NavParams) takes `value` from now on; False when
        nothing here flies with it (the parameter table stores it only, as PX4 would)."""
        nav = self.nav
        if nav is None or not hasattr(nav.params, name):
            return False
        nav.parameter_updated(name, value)
        return True

    # ------------------------------------------------------------------ rate loop
    def rate_torque(self, i: int, gyro, force, torque):
        """Body torque command (FRD, N m) for physics substep i of this period
        (`sitl_plant.kernels.rate_torque` on this autopilot's R, RP).

        gyro: measured body rates (FRD rad/s); force / torque: the tool sensor's latest sample
        (environment on the tool, body FRD, N and N m at the tip)."""
        g0, g1, g2 = gyro
        f0, f1, f2 = force
        q0, q1, q2 = torque
        return K.rate_torque_of(self.R, self.RP, i, float(g0), float(g1), float(g2), float(f0),
                                float(f1), float(f2), float(q0), float(q1), float(q2))

    def px4_motor_commands(self) -> tuple:
        """PX4's rate loop's four motor commands in [0, 1] (actuator_motors; its allocation)."""
        return tuple(_floats_of(self._x.x))

    def rates_setpoint_end(self):
        """w_d at the end of the current period (what ATTITUDE_TARGET echoes), FRD rad/s."""
        return self.wd_end


def _floats_of(v) -> list:
    """A record's vector field as Python floats: a numpy row's subarray (compiled) by tolist, an
    interpreted row's list (its items may be numpy scalars) item by item."""
    return v.tolist() if jit.ENABLED else [float(c) for c in v]


def _r_view(name: str, kind=float, ok: str | None = None, as_list: bool = False):
    """A named view of the rate loop row's field `name` (kernels.RATE_STATE): a scalar as
    `kind`, a vector as a tuple of floats (a list with as_list); with `ok`, an Optional that is
    None while the flag field `ok` is False."""
    field = K.RATE_STATE.fields[K.RATE_STATE.names.index(name)]
    store = {"f8": float, "i8": int, "b1": bool}[field.kind]
    doc = f"{field.doc}, {field.unit}" if field.unit else field.doc

    value = attrgetter(name)
    flag = attrgetter(ok) if ok is not None else None
    floats = _floats_of
    if field.n:
        def get(self):
            r = self._r
            if flag is not None and not flag(r):
                return None
            out = floats(value(r))
            return out if as_list else tuple(out)
    else:
        def get(self):
            return kind(value(self._r))

    def set(self, value):
        r = self._r
        if ok is not None:
            setattr(r, ok, value is not None)
            if value is None:
                return
        if field.n:
            getattr(r, name)[:] = [float(c) for c in value]
        else:
            setattr(r, name, store(value))
    return property(get, set, doc=doc)


# the rate loop's state: named views of the kernel table R (sitl_plant.kernels RATE_STATE)
Autopilot.armed = _r_view("armed", bool)
Autopilot.landed = _r_view("landed", bool)
Autopilot.thrust_n = _r_view("thrust_cmd")
Autopilot.wd0 = _r_view("wd0")
Autopilot.dwd = _r_view("dwd")
Autopilot.wdot_ff = _r_view("wff")
Autopilot.pid_int = _r_view("pid_int", as_list=True)
Autopilot.prev_gyro = _r_view("prev_gyro", ok="has_prev")


def _a_view(kind, name: str, ok: str | None = None, doc: str = ""):
    """A named view of the commander row's field `name` (AK.COMMANDER): as `kind` (float, int,
    bool), a vector as a tuple of floats; with `ok`, an Optional that is None while the flag
    field `ok` is False. Written as the field's kind (numpy's float64 for an f8 field)."""
    field = AK.COMMANDER.fields[AK.COMMANDER.names.index(name)]
    store = {"f8": float, "i8": int, "b1": bool}[field.kind]

    value = attrgetter(name)
    flag = attrgetter(ok) if ok is not None else None
    floats = _floats_of

    def get(self):
        a = self._a
        if flag is not None and not flag(a):
            return None
        return tuple(floats(value(a))) if field.n else kind(value(a))

    def set(self, value):
        a = self._a
        if ok is not None:
            setattr(a, ok, value is not None)
            if value is None:
                return
        if field.n:
            getattr(a, name)[:] = [float(c) for c in value]
        else:
            setattr(a, name, store(value))
    return property(get, set, doc=f"{doc}, {field.unit}" if field.unit else doc)


def _mode_get(self) -> str:
    return self._mode_name


def _mode_set(self, name: str) -> None:
    self._a.mode = AK.MODE_CODES[name]      # the kernels read the code; only Python sets it
    self._mode_name = name


# the commander's state: named views of the kernel table A (sitl_plant.autopilot_kernels
# COMMANDER; Python name -> (kind, field, its _ok flag, meaning))
Autopilot.mode = property(_mode_get, _mode_set, doc="the flight mode (MODE_LABELS keys)")
for _name, _view in {
    "t_us": (int, "t_us", None, "start of the current control period"),
    "landed_since_us": (int, "landed_since_us", "landed_since_ok", "landed since"),
    "airborne_since_us": (int, "airborne_since_us", "airborne_since_ok", "airborne since (armed)"),
    "taken_off": (bool, "taken_off", None, "has flown since arming"),
    "touchdown_us": (int, "touchdown_us", "touchdown_ok", "Land's touch-down"),
    "sp_first_us": (int, "sp_first_us", "sp_first_ok", "the setpoint stream's start"),
    "sp_last_us": (int, "sp_last_us", "sp_last_ok", "the latest setpoint"),
    "sp_pending": (float, "sp_pending", "sp_pending_ok", "(wx, wy, wz, thrust) not yet applied"),
    "sp_latest": (float, "sp_latest", "sp_latest_ok", "the latest rate setpoint"),
    "sp_sub": (int, "sp_sub", None, "the physics substep sp_pending takes effect at"),
    "offboard_fresh": (bool, "offboard_fresh", None, "the next rate setpoint is held, no ramp"),
    "setpoint_norm": (float, "setpoint_norm", None, "normalised thrust of the setpoint in force"),
    "wd_end": (float, "wd_end", None, "w_d at the end of the period, FRD"),
    "target_pos": (float, "target_pos", None, "the position controller's target, NED"),
    "target_yaw": (float, "target_yaw", None, "the position controller's heading"),
    "q_des": (float, "q_des", None, "desired attitude, wxyz"),
    "_pc_active": (bool, "pc_active", None, "the position controller ran this period"),
    "_pc_was_active": (bool, "pc_was_active", None, "... and in the last one"),
    "h_m": (float, "h_m", None, "tool tip distance to the surface, kept by the owner"),
    "normal_ned": (float, "normal_ned", None, "the surface normal (NED), kept by the owner"),
    "loss_timeout_us": (int, "loss_timeout_us", None, "COM_OF_LOSS_T"),
    "max_thrust_n": (float, "max_thrust_n", None, "max collective thrust"),
    "control_period_s": (float, "control_period_s", None, "control period"),
    "n_sub": (int, "n_sub", None, "physics steps per control period"),
    "land_speed": (float, "land_speed_m_s", None, "Land's descent speed"),
}.items():
    setattr(Autopilot, _name, _a_view(*_view))
