"""The plant core: physics + sensors + autopilot on simulated time. Pure: no sockets, clocks, files.

`PlantCore(mission, seed=None)` owns a `Physics`, a `Sensors` and an `Autopilot` and the simulated
time `t_us`; its docstring has the boot states, one control period's order and the outputs
(`telemetry()`, `truth()` = docs/LOG.md's /truth, `drain_events()`). DEVNOTES "sitl_plant/"
(`core.PlantCore`). Frames: world NED, body FRD, quaternions wxyz body -> world.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from aerotool.wire import px4

from aerotool.mission import jit

from . import autopilot_kernels as AK
from . import kernels as K
from . import px4_mc as MC
from .autopilot import (
    FORCE_ARM_MAGIC, MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, MAV_RESULT_UNSUPPORTED, SEV_CRITICAL,
    SEV_INFO, SEV_WARNING, Autopilot, yaw_of,
)
from .navigator import NavParams, Navigator, default_projection

__all__ = ["PlantCore", "Telemetry", "Event", "MAX_SETPOINT_RATE_RAD_S"]

MAX_SETPOINT_RATE_RAD_S = AK.MAX_SETPOINT_RATE_RAD_S
"""A SET_ATTITUDE_TARGET body rate above this is absurd and the setpoint is rejected."""

MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_DO_REPOSITION = 192
MAV_CMD_DO_SET_MISSION_CURRENT = 224
MAV_CMD_MISSION_START = 300
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_DO_REPOSITION_FLAGS_CHANGE_MODE = 1
_RELATIVE_ALT_FRAMES = (3, 6)           # MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT)

_PHYSICS_EVENT_SEVERITY = {"collision": SEV_CRITICAL, "hard_landing": SEV_CRITICAL,
                           "contact": SEV_INFO, "contact_lost": SEV_INFO,
                           "saturation": SEV_WARNING}


def arrival_substep(dt_us: int, physics_rate_hz: int, n_sub: int) -> int:
    """The physics substep of the coming period (n_sub substeps) that a setpoint arriving dt_us
    after its start acts from: the first one starting at or after it, within [0, n_sub - 1]
    (late ones act in the last substep, early ones from the start)."""
    if dt_us <= 0:
        return 0
    sub = -((-int(dt_us) * int(physics_rate_hz)) // 1_000_000)      # ceil
    return min(sub, n_sub - 1)


class Event(NamedTuple):
    """Something to tell the user: STATUSTEXT on the wire, /events in the log."""
    t_us: int          # simulated time, us since boot
    severity: int      # MAV_SEVERITY (0 emergency .. 7 debug)
    text: str
    name: str          # kind: mode, arming, failsafe, collision, hard_landing, contact, ...


class Telemetry(NamedTuple):
    """The plant's published state at t_us (plain floats and tuples)."""
    t_us: int
    position_ned_m: tuple          # state estimate
    velocity_ned_m_s: tuple
    quaternion_wxyz: tuple
    body_rates_frd_rad_s: tuple
    gyro_frd_rad_s: tuple          # latest IMU sample
    accel_frd_m_s2: tuple          # specific force
    wrench_time_us: int            # latest tool force/torque sample (its own time stamp)
    force_frd_n: tuple
    torque_frd_nm: tuple
    mode: str
    custom_mode: int
    base_mode: int
    armed: bool
    system_status: int
    failsafe: bool
    landed: bool
    landed_state: int              # MAV_LANDED_STATE
    estimate_valid: bool
    rates_sp_frd_rad_s: tuple      # w_d at the end of the period
    thrust_sp_norm: float          # lambda / max_thrust_n in force
    attitude_sp_wxyz: tuple        # desired attitude (the estimate's in OFFBOARD rate control)
    home_ned_m: tuple
    state_seq: int                 # changes with every mode / arming / failsafe change


def accel_default() -> bool:
    """The kernels are compiled unless AEROTOOL_NUMBA=0 (read once, at import: `jit.ENABLED`)."""
    return jit.ENABLED


def _finite(x) -> bool:
    try:
        return math.isfinite(x)
    except TypeError:
        return False


def _all_finite4(a, b, c, d) -> bool:
    """`_finite` of four values (the setpoint's; no generator in the per-step path)."""
    fin = math.isfinite
    try:
        return fin(a) and fin(b) and fin(c) and fin(d)
    except TypeError:
        return False


class PlantCore:
    """Physics + sensors + autopilot.

    `physics` / `sensors` may be given (tests); otherwise `sitl_plant.physics.Physics(mission)` and
    `sitl_plant.sensors.Sensors(mission, seed)` are built. `seed` None = `[sensors] seed`.

    Every period runs `sitl_plant.kernels.period` on the tables of `physics`, `sensors` and
    the autopilot's rate loop (compiled, or interpreted when AEROTOOL_NUMBA=0); those objects
    are the named views of that state, so there is nothing to copy or sync. `accel`: whether
    callers may fuse this core into a compiled loop of their own (`aerotool.inprocess.fastloop`); None =
    when the kernels are compiled. `accelerated` says whether they are and it may.

    `PlantCore(mission, seed=None)` owns a `Physics`, a `Sensors` and an `Autopilot` and the
    simulated time `t_us` (int microseconds since boot). Per `[plant] start`: "ground" boots landed
    and disarmed in POSCTL at start_position with the centre of mass on the landing gear (z =
    -landing_gear_height_m); "hover" boots armed in HOLD at start_position (a test start).

    One control period (`step()`, n_sub physics steps; `set_period_steps` changes n_sub between
    steps, t_us is always the time of the physics steps done): the autopilot's `update` (mode logic,
    failsafes, position control or the offboard setpoint) at t_k, then physics_rate/control_rate
    physics steps, each with the rate loop on the latest gyro and tool-sensor sample, the IMU and
    the force/torque sensor sampled after every physics step; the state estimate is taken at
    t_{k+1}. Setpoints and commands arrive between steps (`setpoint`, `command`) and take effect
    from the next step.

    Outputs: `telemetry()` (what the MAVLink endpoint publishes for t_us), `truth()` (the /truth
    record of docs/LOG.md), `drain_events()` (Event(t_us, severity, text, name): STATUSTEXT material),
    `counters`. Frames: world NED, body FRD, quaternions wxyz body -> world.
    """

    def __init__(self, mission, seed: int | None = None, *, physics=None, sensors=None,
                 accel: bool | None = None):
        self.mission = mission
        p = mission.plant
        self.seed = mission.sensors.seed if seed is None else int(seed)
        if physics is None:
            from .physics import Physics
            physics = Physics(mission)
        if sensors is None:
            from .sensors import Sensors
            sensors = Sensors(mission, seed=self.seed)
        self.physics = physics
        self.sensors = sensors
        self.autopilot = Autopilot(mission)
        self.control_rate_hz = p.control_rate_hz
        self.physics_rate_hz = p.physics_rate_hz
        self.n_sub = p.physics_rate_hz // p.control_rate_hz
        self.dt_s = 1.0 / p.physics_rate_hz
        self.control_period_us = 1_000_000 // p.control_rate_hz
        self.k = 0                  # control periods done
        self.t_us = 0
        self._j = 0                 # physics steps done
        self.events: list[Event] = []
        self.counters = {"steps": 0, "setpoints_accepted": 0, "setpoints_rejected": 0,
                         "commands": 0}
        self.last_setpoint_time_boot_ms: int | None = None
        self._truth_row = K.truth_table()             # truth()'s packing buffer

        yaw = p.start_yaw_rad
        quat = (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))
        sx, sy, sz = p.start_position_ned_m
        if p.start == "ground":
            # resting on the gear (the physics knows the spring compression; else feet at z = 0)
            sz = getattr(physics, "ground_rest_z_m", -mission.vehicle.landing_gear_height_m)
        self.home_ned_m = (float(sx), float(sy), float(sz))
        physics.reset(self.home_ned_m, quat)
        self._drain_physics()
        ap = self.autopilot
        self.navigator = Navigator(NavParams.of_mission(mission), default_projection(mission),
                                   self.home_ned_m)
        ap.nav = self.navigator
        self._observe()
        if p.start == "hover":
            ap.armed = True
            ap.mode = "HOLD"
            ap.taken_off = True
            ap.landed_since_us = None
        self._sample_sensors()
        sensors.estimate(physics)
        self._pull_autopilot_events()
        self._accelerated = jit.ENABLED and (accel is None or bool(accel))
        if jit.ENABLED:
            self._compile()

    def _compile(self) -> None:
        """Compile (or load from numba's cache) the period and autopilot kernels now, on copies:
        a fresh checkout compiles it for 10-60 s, which must happen before the first lockstep
        step, not inside it (the offboard would declare the plant lost after 3 s)."""
        ph, se, ap = self.physics, self.sensors, self.autopilot
        K.period(ph.S.copy(), ph.P.copy(), se.SN.copy(), se.SP.copy(), se.RNG.copy(),
                 se.BUF.copy(), ap.R.copy(), ap.RP.copy(), ap.XT.copy(), ap.QT.copy(),
                 ph.EV.copy(), 0, 0,
                 self.physics_rate_hz)
        AK.warm_up(ap.A, ap.R, ap.RP, ap.MS, ap.MP, ap.SP, ph.S)

    def set_period_steps(self, n_sub: int) -> None:
        """Make the control period n_sub physics steps from the next `step()` on (the MAVLink
        plant follows the ODOMETRY interval of its API link: sitl_plant.endpoint.streams). The
        autopilot's per-period logic (the w_d ramp, omegadot_ff = delta / T) takes the new T."""
        n_sub = max(1, int(n_sub))
        if n_sub == self.n_sub:
            return
        pr = self.physics_rate_hz
        self.n_sub = n_sub
        self.control_rate_hz = pr // n_sub if pr % n_sub == 0 else pr / n_sub
        self.control_period_us = (n_sub * 1_000_000) // pr
        ap = self.autopilot
        ap.n_sub = n_sub
        ap.control_period_s = n_sub / pr

    @property
    def accelerated(self) -> bool:
        """Whether the kernels are compiled (and the core may be fused, see the class doc)."""
        return self._accelerated

    # the latest sensor samples and estimate (the sensors' SENSED row, by name)
    @property
    def gyro(self) -> tuple:
        return self.sensors.readings()[0]

    @property
    def accel(self) -> tuple:
        return self.sensors.readings()[1]

    @property
    def force(self) -> tuple:
        return self.sensors.readings()[3]

    @property
    def torque(self) -> tuple:
        return self.sensors.readings()[4]

    @property
    def wrench_time_us(self) -> int:
        return self.sensors.readings()[2]

    @property
    def estimate(self) -> tuple:
        """(pos NED m, vel NED m/s, quat wxyz, rates FRD rad/s) of the last estimate."""
        return self.sensors.latest_estimate()

    def reset_state(self, pos, quat, vel=(0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0)) -> None:
        """Put the vehicle in a given state now (tests, sweeps): NED m, wxyz, NED m/s, FRD rad/s.

        The sensors are sampled and the estimate taken again; the autopilot keeps its mode and
        re-initialises the mode's targets at the next step."""
        self.physics.reset(pos, quat, vel, omega)
        self._drain_physics()
        self._observe()
        self._sample_sensors()
        self.sensors.estimate(self.physics)
        self.autopilot._entry_pending = True

    # ------------------------------------------------------------------ helpers
    def _observe(self) -> None:
        ph, ap = self.physics, self.autopilot
        ap.landed = bool(ph.landed)
        ap.h_m = ph.h_m
        ap.normal_ned = ph.normal_ned

    def _sample_sensors(self) -> None:
        self.sensors.imu(self.physics)
        self.sensors.wrench(self.physics, self.t_us_at(self._j))

    @property
    def j(self) -> int:
        """Physics steps done."""
        return self._j

    def tables(self) -> tuple:
        """The kernels' tables of the physics and the sensors, as `kernels.period` and the fused
        loop (aerotool.inprocess.fastloop) take them: (BODY, BODY_PARAMS, EVENT, SENSED, SENSOR_PARAMS,
        the noise streams, the delay ring)."""
        ph, se = self.physics, self.sensors
        return ph.S, ph.P, ph.EV, se.SN, se.SP, se.RNG, se.BUF

    def advance_to(self, t_us: int, k: int, j: int, steps: int, accepted: int) -> None:
        """Take the clock and the counters of `steps` periods run outside this object (the
        fused loop): time t_us, period count k, physics step count j, `accepted` setpoints."""
        self.t_us, self.k, self._j = t_us, k, j
        self.counters["steps"] += steps
        self.counters["setpoints_accepted"] += accepted

    def t_us_at(self, j: int) -> int:
        """Simulated time after j physics steps, us."""
        return (j * 1_000_000) // self.physics_rate_hz

    def physics_event(self, j: int, kind: str, text: str) -> Event:
        """The Event of a physics event (`kind`: collision, hard_landing, contact, contact_lost,
        saturation; `text`) after physics step j, its severity by kind: what `step` queues, for
        a loop that runs the period kernel itself (the fused loop's events)."""
        return Event(self.t_us_at(j), _PHYSICS_EVENT_SEVERITY.get(kind, SEV_WARNING), text, kind)

    def _drain_physics(self) -> None:
        ev = self.physics.events
        if ev:
            for kind, text in ev:
                self.events.append(self.physics_event(self._j, str(kind), str(text)))
            ev.clear()

    def _pull_autopilot_events(self) -> None:
        ev = self.autopilot.events
        if ev:
            t = self.t_us
            for sev, name, text in ev:
                self.events.append(Event(t, sev, text, name))
            ev.clear()

    # ------------------------------------------------------------------ the step
    def step(self) -> None:
        """Advance one control period: t_us -> t_us + control period."""
        ap, ph, se = self.autopilot, self.physics, self.sensors
        ap.update(self.t_us, self.estimate)
        if ap.events:
            self._pull_autopilot_events()
        nev = K.period(ph.S, ph.P, se.SN, se.SP, se.RNG, se.BUF, ap.R, ap.RP, ap.XT, ap.QT,
                       ph.EV, self._j, self.n_sub, self.physics_rate_hz)
        if nev:
            for j, kind, text in ph.decode_events(nev):
                self.events.append(self.physics_event(j, kind, text))
        self._j += self.n_sub
        self.k += 1
        self.t_us = self.t_us_at(self._j)
        self.counters["steps"] += 1
        AK.observe(ap.A, ap.R, ph.S)          # ap.landed, h_m, normal_ned from the physics

    # ------------------------------------------------------------------ inputs
    def setpoint(self, roll_rate: float, pitch_rate: float, yaw_rate: float, thrust_norm: float,
                 time_boot_ms: int | None = None, at_us: int | None = None) -> bool:
        """A SET_ATTITUDE_TARGET body-rate setpoint (FRD rad/s, thrust lambda/max in [0, 1]).

        Invalid ones (non-finite, thrust outside [0, 1], |rate| > 100 rad/s) are rejected and
        counted, never acted on. Returns whether it was accepted (it then proves life; it is
        honoured only in OFFBOARD, from the next step). `at_us`: when it arrived (simulated
        time, inside the coming period): PX4's rate loop takes it from the first physics step
        starting at or after then (`arrival_substep`); None = at the period's start."""
        if not (_all_finite4(roll_rate, pitch_rate, yaw_rate, thrust_norm)
                and AK.rates_setpoint_ok(float(roll_rate), float(pitch_rate), float(yaw_rate),
                                         float(thrust_norm))):
            self.counters["setpoints_rejected"] += 1
            return False
        self.counters["setpoints_accepted"] += 1
        self.last_setpoint_time_boot_ms = time_boot_ms
        sub = 0 if at_us is None else arrival_substep(at_us - self.t_us, self.physics_rate_hz,
                                                       self.n_sub)
        self.autopilot.on_setpoint(self.t_us, float(roll_rate), float(pitch_rate),
                                   float(yaw_rate), float(thrust_norm), sub)
        return True

    def attitude_setpoint(self, q_wxyz, thrust_norm: float, yaw_rate_rad_s: float = math.nan,
                          ) -> bool:
        """A SET_ATTITUDE_TARGET attitude setpoint (wxyz body -> NED, normalised thrust; PX4's
        attitude controller flies it in OFFBOARD). Non-finite or a zero quaternion: rejected and
        counted. Thrust is held to [0, 1]. Returns whether it was accepted."""
        vals = (*q_wxyz, thrust_norm)
        if not all(_finite(v) for v in vals) or sum(c * c for c in q_wxyz) < 0.25:
            self.counters["setpoints_rejected"] += 1
            return False
        self.counters["setpoints_accepted"] += 1
        self.autopilot.on_attitude_setpoint(self.t_us, tuple(float(c) for c in q_wxyz),
                                            min(max(float(thrust_norm), 0.0), 1.0),
                                            float(yaw_rate_rad_s))
        return True

    def trajectory_setpoint(self, sp) -> bool:
        """A trajectory_setpoint (sitl_plant.setpoint.TrajectorySetpoint, NaN = unset; PX4's
        position controller flies it in OFFBOARD). An infinite component: rejected and counted."""
        vals = (*sp.position_ned_m, *sp.velocity_ned_m_s, *sp.acceleration_ned_m_s2, sp.yaw_rad,
                sp.yawspeed_rad_s)
        if any(math.isinf(v) for v in vals):
            self.counters["setpoints_rejected"] += 1
            return False
        self.counters["setpoints_accepted"] += 1
        self.autopilot.on_trajectory_setpoint(self.t_us, sp)
        return True

    def command(self, command_id: int, params, frame: int | None = None) -> tuple[int, str | None]:
        """A COMMAND_LONG / COMMAND_INT the autopilot itself answers -> (MAV_RESULT, text or None).

        400 COMPONENT_ARM_DISARM (p1 1/0, p2 21196 forces), 176 DO_SET_MODE (p1 base mode with the
        custom bit, p2 main, p3 sub), 21 NAV_LAND, 22 NAV_TAKEOFF (p7 altitude AMSL, NaN:
        MIS_TAKEOFF_ALT), 20 NAV_RETURN_TO_LAUNCH, 300 MISSION_START (p1 first item; arms),
        192 DO_REPOSITION (p1 ground speed, p2 bit 0 change mode, p4 yaw rad, p5/p6 lat/lon deg, p7 altitude AMSL,
        or above home with a relative-altitude COMMAND_INT `frame`), 224 DO_SET_MISSION_CURRENT.
        Anything else: UNSUPPORTED (the endpoint answers the link-level commands 511/512/520
        itself). A rejection's text is also in the events (sent once as STATUSTEXT)."""
        ap = self.autopilot
        p = list(params) + [0.0] * (7 - len(params))
        self.counters["commands"] += 1
        try:
            if command_id == MAV_CMD_COMPONENT_ARM_DISARM:
                force = _finite(p[1]) and int(round(p[1])) == FORCE_ARM_MAGIC
                if not _finite(p[0]):
                    return MAV_RESULT_DENIED, None
                if p[0] >= 0.5:
                    return ap.arm(self.t_us, force)
                return ap.disarm(self.t_us, force)
            if command_id == MAV_CMD_DO_SET_MODE:
                if not _finite(p[0]) or not (int(p[0]) & px4.BASE_MODE_CUSTOM_MODE_ENABLED):
                    return MAV_RESULT_UNSUPPORTED, None
                if not (_finite(p[1]) and _finite(p[2])):
                    return MAV_RESULT_DENIED, None
                ap.takeoff_goal_z_ned_m = None          # AUTO.TAKEOFF by mode: MIS_TAKEOFF_ALT
                return ap.set_mode(self.t_us, px4.mode_of_set_mode(p[1], p[2]))
            if command_id == MAV_CMD_NAV_LAND:
                return ap.set_mode(self.t_us, "LAND")
            if command_id == MAV_CMD_NAV_TAKEOFF:
                return self._takeoff(p[6])
            if command_id == MAV_CMD_NAV_RETURN_TO_LAUNCH:
                return ap.set_mode(self.t_us, "RTL")
            if command_id == MAV_CMD_MISSION_START:
                return self._mission_start(p[0])
            if command_id == MAV_CMD_DO_REPOSITION:
                return self._reposition(p, frame)
            if command_id == MAV_CMD_DO_SET_MISSION_CURRENT:
                ok = _finite(p[0]) and self.navigator.set_current(int(p[0]))
                return (MAV_RESULT_ACCEPTED if ok else MAV_RESULT_DENIED), None
            return MAV_RESULT_UNSUPPORTED, None
        finally:
            self._pull_autopilot_events()

    def _takeoff(self, alt_amsl_m: float):
        """NAV_TAKEOFF (commander -> AUTO.TAKEOFF; navigator Takeoff::set_takeoff_position): a
        finite param7 is the altitude AMSL, raised to MIS_TAKEOFF_ALT above the ground if lower;
        NaN takes MIS_TAKEOFF_ALT."""
        ap, nav = self.autopilot, self.navigator
        ap.takeoff_goal_z_ned_m = None
        if _finite(alt_amsl_m):
            z = nav.projection.to_ned(0.0, 0.0, alt_amsl_m)[2]     # z = origin alt - alt
            z_min = ap.takeoff_z_ned_m
            if z > z_min:
                if z > z_min + 0.1:
                    ap._event(SEV_CRITICAL, "mode", f"Using minimum takeoff altitude: "
                                                    f"{nav.params.MIS_TAKEOFF_ALT:.2f} m")
                z = z_min
            ap.takeoff_goal_z_ned_m = z
        return ap.set_mode(self.t_us, "TAKEOFF")

    def _mission_start(self, first: float):
        """MISSION_START (commander): DENIED without a valid mission or with a first item out of
        range; else AUTO.MISSION and arm."""
        ap, nav = self.autopilot, self.navigator
        if not nav.valid:
            text = "Mission start denied! No valid mission"
            ap._event(SEV_CRITICAL, "mode", text)
            return MAV_RESULT_DENIED, text
        if not (_finite(first) and -1 <= first < len(nav.items)):
            return MAV_RESULT_DENIED, None
        if first >= 0:
            nav.set_current(int(first))
        result, text = ap.set_mode(self.t_us, "MISSION")
        if result != MAV_RESULT_ACCEPTED:
            return result, text
        if not ap.armed:
            result, text = ap.arm(self.t_us)
            if result != MAV_RESULT_ACCEPTED:
                ap._event(SEV_CRITICAL, "mode", "Mission start denied")
                return MAV_RESULT_DENIED, text
        return MAV_RESULT_ACCEPTED, None

    def _reposition(self, p, frame):
        """DO_REPOSITION (commander: AUTO.LOITER when p2 has the change-mode bit and no other,
        else UNSUPPORTED; navigator: the new target, unset components from the vehicle's)."""
        ap, nav = self.autopilot, self.navigator
        flags = int(p[1]) if _finite(p[1]) else 0
        if not flags & MAV_DO_REPOSITION_FLAGS_CHANGE_MODE or flags & ~1:
            return MAV_RESULT_UNSUPPORTED, None
        result, text = ap.set_mode(self.t_us, "HOLD")
        if result != MAV_RESULT_ACCEPTED or not ap.armed:
            return result, text
        pos = self.estimate[0]
        n, e, z = float(pos[0]), float(pos[1]), float(pos[2])
        if _finite(p[4]) and _finite(p[5]):
            n, e, _ = nav.projection.to_ned(p[4], p[5], 0.0)
        if _finite(p[6]):
            if frame in _RELATIVE_ALT_FRAMES:
                z = self.home_ned_m[2] - p[6]
            else:
                z = nav.projection.to_ned(0.0, 0.0, p[6])[2]
        yaw = float(p[3]) if _finite(p[3]) else math.nan
        nav.activate("LOITER", self.t_us, self.estimate, ap.landed, target=(n, e, z),
                     yaw_rad=yaw, speed_m_s=float(p[0]) if _finite(p[0]) else math.nan)
        return MAV_RESULT_ACCEPTED, None

    # ------------------------------------------------------------------ outputs
    def drain_events(self) -> list[Event]:
        """The events since the last call (oldest first)."""
        ev = self.events
        self.events = []
        return ev

    def telemetry(self) -> Telemetry:
        """The published state at t_us (estimate, latest IMU and wrench samples, status)."""
        ap = self.autopilot
        gyro, accel, wt, force, torque, pos, vel, q, rate = self.sensors.readings()
        armed = ap.armed                   # each status property read once (per-step path)
        mode = ap.mode
        att_sp = q if (mode == "OFFBOARD" and ap.sp_kind == "rates") or not armed else ap.q_des
        return Telemetry(
            self.t_us, pos, vel, q, rate, gyro, accel, wt, force, torque,
            mode, ap.custom_mode, ap.base_mode, armed, ap.system_status, ap.failsafe,
            ap.landed, ap.landed_state, ap.estimate_valid(self.t_us), ap.wd_end,
            ap.setpoint_norm if armed else 0.0, att_sp, self.home_ned_m, ap.state_seq)

    @property
    def state_seq(self) -> int:
        return self.autopilot.state_seq

    def motor_outputs(self) -> tuple:
        """The four motor commands in [0, 1] (PX4's actuator_motors): the PX4 rate loop's
        allocation, or the collective thrust shared equally by the other rate loops."""
        if self.physics.rate_controller == "px4":
            return self.autopilot.px4_motor_commands()
        u = self.physics.thrust_n / self.physics.max_thrust_n
        return (u, u, u, u)

    def position_setpoint(self, quat_wxyz=None):
        """PX4's vehicle_local_position_setpoint: (x, y, z, vx, vy, vz, ax, ay, az, yaw,
        yaw rate) NED (NaN = unset) while armed and the position controller flies (not OFFBOARD
        with rate or attitude setpoints); disarmed in a mode the position controller runs (not
        OFFBOARD), with a valid estimate, the setpoint mc_pos_control publishes before a
        take-off (empty_trajectory_setpoint with a 100 m/s^2 downward acceleration "to make
        sure there's no thrust", the current yaw from `quat_wxyz`; PX4 SIH on the ground:
        type_mask 63, afz 100); else None."""
        ap = self.autopilot
        if not ap.armed:
            if ap.mode == "OFFBOARD" or quat_wxyz is None or not ap.estimate_valid(self.t_us):
                return None
            nan = math.nan
            return (nan, nan, nan, nan, nan, nan, 0.0, 0.0, 100.0, yaw_of(quat_wxyz), 0.0)
        if ap.mode == "OFFBOARD" and ap.sp_kind != "trajectory":
            return None
        return MC.setpoint_tuple(ap.SP)

    def intended_custom_mode(self) -> int:
        """The custom mode of the mode the user asked for last (CURRENT_MODE)."""
        return px4.custom_mode(self.autopilot.user_mode)

    def truth(self) -> dict:
        """The /truth record of docs/LOG.md at t_us (ground truth, plain floats and bools)."""
        row = self._truth_row
        K.pack_truth(self.physics.S, row)
        return K.truth_dict(self.t_us, row)
