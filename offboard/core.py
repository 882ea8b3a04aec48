"""The offboard controller's pure core: `OffboardCore(mission).step(Sample) -> Output`.

No sockets, files or clock: everything runs on the sample time stamps, so a lockstep run is
reproducible. The per-sample arithmetic is `offboard.kernels.ctrl_step`; this module is the
supervisor around it (phases, requests, events and their text), acting on the step's own named
state (`offboard.kernels.STATE`). The phases and the status fields are on `OffboardCore`; the
laws are THEORY 10, the function map DEVNOTES "offboard/", the status record `offboard.status`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from aerotool.mission.jit import ENABLED as JIT_ENABLED
from aerotool.mission.model import G_M_S2, MissionError
from aerotool.mission.surfaces import make_surface
from aerotool.mission.feasibility import internal_damping_for_tool, push_heading_mode
from aerotool.mission.heading import planned_yaw_rad, wrap_pi
from aerotool.mission.timing import goto_duration_s, move_duration_s
from aerotool.mission.trajectories import Shape, make_trajectory, shape_at
from aerotool.runlog.schemas import OFFBOARD_STATUS_FIELDS as STATUS_FIELDS

from . import control as C
from . import kernels as KN
from . import px4_model as PM
from .rules import (END_CONFIRM_TIMEOUT_S, HOLD_AFTER_HYBRID_S,
                    POSE_TOLERANCE_M, PREFLIGHT_TIMEOUT_S, REQUEST_RETRY_S,
                    TAKEOFF_SETTLE_TIMEOUT_S, request_due)
from .status import NAN as _NAN
from .status import record as status_record
from .status import record_of as status_of

__all__ = ["Sample", "Output", "OffboardCore", "HOLD_AFTER_HYBRID_S", "REQUEST_RETRY_S",
           "PREFLIGHT_TIMEOUT_S", "STATUS_FIELDS"]

_HYBRID = ("approach", "force", "retreat")


@dataclass
class Sample:
    """What the controller knows at one telemetry time."""
    t_us: int                       # ODOMETRY time stamp (plant simulated time), us
    position_ned_m: tuple           # [3] centre of mass
    velocity_ned_m_s: tuple         # [3]
    quaternion_wxyz: tuple          # [4] body FRD -> NED
    body_rates_frd_rad_s: tuple     # [3]
    wrench_time_us: int | None      # TOOL_WRENCH time_usec of the newest force sample (None: none)
    force_frd_n: tuple              # [3] force of the environment on the tool, body FRD, N
    torque_frd_nm: tuple            # [3] N m
    armed: bool
    mode: str | None                # "POSCTL" | "TAKEOFF" | "HOLD" | "LAND" | "OFFBOARD" | None
    landed: bool                    # EXTENDED_SYS_STATE landed_state == ON_GROUND


@dataclass
class Output:
    """What the controller answers to one sample."""
    rates_sp_frd_rad_s: tuple       # [3] body-rate setpoint, rad/s
    thrust_norm: float              # lambda / lambda_max clamped to [0, 1]
    requests: list = field(default_factory=list)   # "offboard" | "arm" | "hold" | "land" | "disarm"
    events: list = field(default_factory=list)     # (level, name, text)
    status: dict = field(default_factory=dict)     # the docs/LOG.md /offboard/status fields
    done: bool = False
    outcome: str | None = None      # "completed" | "aborted: <reason>"
    rates_intended_frd_rad_s: tuple | None = None   # [3] the rate the setpoint aims at by the end
    #                                 of its hold (PX4's loop: the inversion's w + a T; else the
    #                                 setpoint); None = the setpoint (offboard.predictor)


def _move_duration(p0, p1) -> float:
    """Duration of a minimum-jerk move with peak speed FREE_MAX_SPEED_M_S (>= 2 s)."""
    return move_duration_s(math.sqrt(sum((b - a) ** 2 for a, b in zip(p0, p1))))


class OffboardCore:
    """The hybrid force/motion controller and its task phases. Pure.

    Every step runs `offboard.kernels.ctrl_step`, the one implementation of what the controller
    computes per step; it stops with a reason code where the step needs the supervisor (a phase
    change, a law switch, a request, an event), which acts (`_handle`: plain Python, phases,
    events, strings) and runs the step again. `accel` True: the kernel compiled by numba (unless
    AEROTOOL_NUMBA=0); False: the same function interpreted (tests/offboard/test_offboard_kernels.py
    compares the two). The state is the step's own: `state` (offboard.kernels.STATE, one row of
    its table: numpy's compiled, a __slots__ object interpreted), read and written by name by
    the step and by the supervisor alike; `phase`, `law`, `omega_d`, ... are views of it.

    No sockets, files or clock: every timer, ramp and integrator runs on the sample time stamps
    (`Sample.t_us`, the plant's simulated time), so a lockstep run is reproducible. The MAVLink
    shell (`offboard.client`) builds a `Sample` from ODOMETRY + TOOL_WRENCH +
    HEARTBEAT/EXTENDED_SYS_STATE, sends `Output.rates_sp_frd_rad_s` / `thrust_norm` as
    SET_ATTITUDE_TARGET, turns `requests` into COMMAND_LONGs and logs `events` and `status` (docs/LOG.md
    /offboard/status).

    Phases (status "phase"): preflight -> [takeoff] -> [goto] -> [approach] -> [force] -> [retreat]
    -> hold -> [land] -> done; a failure anywhere -> abort. The [..] ones are those of `[task]
    phases`; "hold" (HOLD_AFTER_HYBRID_S of free flight, to damp the internal dynamics) follows the
    last hybrid phase.

    - preflight: zero-thrust setpoints (free-flight position hold instead if the vehicle is already
      airborne); after 1 s of stream, request "offboard" and "arm" (re-sent every REQUEST_RETRY_S
      until reflected). The mission starts once armed and in OFFBOARD (give up after
      PREFLIGHT_TIMEOUT_S).
    - takeoff / goto / hold: free-flight control of the centre of mass (`control.free_flight`):
      minimum-jerk position reference, level attitude at the start heading (the yaw when the mission
      started); goto turns (minimum-jerk, the position's progress, peak FREE_MAX_YAW_RATE_RAD_S)
      to the planned heading (`mission.heading.planned_yaw_rad`: the tool facing the surface),
      puts the tool tip at start_tip_ned_m at that heading and settles for goto_duration_s; the
      hybrid phases and the hold hold the planned heading.
    - approach / force / retreat: the hybrid controller, THEORY 10: decomposition at the tip,
      tangential (13), normal (14) or (15), u_d (16) (+ the optional damping injection `[controller]
      internal_damping_1_s`, `control.internal_damping`; 0 = the paper's laws), decoding (17) in
      closed form, nu3 per nu3_mode (yaw: with the feed-forward of nu3_ref), omegadot_d = Sigma
      nudot, integrated to omega_d (initialised to the measured omega when the hybrid law starts).
      Rate contract with the plant (which ramps from the previous setpoint to the new one over one
      period T): send sp_k = omega_d(t_k) + omegadot_d,k T.
      * approach: (13) holds q0 = q_l(start tip), (14) drives h toward h* (approach_h_star_m) along
        a shaped reference (`approach_reference`): minimum-jerk from the current h to h*, then a
        slow creep into the surface until the switch, so the switch does not depend on an impact
        (k_p |h*| alone is below contact_on_n with the default gains). Abort without contact within
        approach_timeout_s.
      * the contact switch uses the FORCE SENSOR only: f_h = n . (R f_frd) (THEORY 3.4). (14) ->
        (15) when f_h > contact_on_n for contact_debounce_s; (15) -> (14) when f_h < contact_off_n
        for contact_off_debounce_s (the first sample at or past the debounce time switches). At each
        switch into (15): I_f = 0 and f_d ramps to force_desired_n over force_ramp_time_s along a
        minimum-jerk S-curve, starting from the f_h measured at the switch (clamped to [0,
        force_desired_n]) so that u_h is continuous across the switch; the ramp restarts at every
        re-contact, not only after the first (a step would excite the internal dynamics, THEORY item
        9); |k_i I_f| <= force_integral_limit_n. A stale force stream (none yet, or the newest
        sample older than force_stale_s) is "no contact information": no switch into (15), friction
        compensation off, one warning per stale episode, and if it happens during (15) the law falls
        back to (14) at once (safest: (15) without force feedback would push blindly with the
        feed-forward -f_d, and its integral would wind up); the last (15) output is blended out over
        force_ramp_time_s on top of (14) (S-curve), because the surface is probably still pushing
        back and a step in u_h would kick the internal dynamics. A real contact loss (f_h <
        contact_off_n) switches without the blend: the surface force has already gone.
      * force: (13) with friction compensation from the measured f_l tracks q_d(t) = q_contact +
        trajectory offset (mission.trajectories), t from the first switch into (15), for
        force_duration_s.
      * retreat: if still pushing ((15)), first unload: f_d ramps down to 0 over force_ramp_time_s
        (the same S-curve); then (14) with a minimum-jerk reference from the current h to
        +retreat_distance_m over retreat_duration_s, holding the final q_d.
    - land: request "land" (AUTO.LAND lands and disarms); "completed" once landed and disarmed;
      land_timeout_s -> aborted. Without a land phase the mission ends with a "hold" request.
    - monitor (takeoff .. hold): |omega| > max_rate_rad_s, tilt > max_tilt_deg or |(nu1, nu2)| >
      max_nu_rad_s -> request "hold", abort with the reason.
    - the autopilot leaving OFFBOARD (or disarming) on its own during the mission -> abort.

    Status (docs/LOG.md /offboard/status, exactly STATUS_FIELDS): law is "approach" | "force" in the
    hybrid phases and None in free flight; force_normal_n is NaN (logged as null) when there is no
    fresh force sample or outside the hybrid phases; q_d_m is NaN outside the hybrid phases;
    force_desired_n is 0 unless (15) is in force; thrust_n is the lambda sent (clamped to [0,
    max_thrust_n]).

    After `done`, `step` keeps returning free-flight hold setpoints (honoured only in OFFBOARD). A
    sample whose t_us is not newer than the last one gets the previous setpoint again, with no
    requests or events, and changes no state.
    """

    def __init__(self, mission, accel: bool = False):
        self.mission = mission
        v, c, t = mission.vehicle, mission.controller, mission.task
        d = tuple(float(x) for x in mission.tool.tip_offset_frd_m)
        if abs(d[1]) > 1e-9:
            raise MissionError(f"{mission.path or '<mission>'}: [tool] tip_offset_frd_m: expected "
                               f"d2 = 0 (the tool tip in the body x-z plane; decoding (17) and "
                               f"Sigma (19) assume it), got {list(d)}")
        self.d = d
        self.d1, self.d3, self.alpha = C.sigma_consts(d)
        self.m = float(v.mass_kg)
        self.g = G_M_S2
        self.lam_max = float(v.max_thrust_n)
        # the autopilot's rate loop: stock PX4 (rate-loop inversion, thrust curve:
        # docs/px4_control.md) or the paper's (18) (the rate contract, lambda / lambda_max)
        self.px4_loop = mission.plant.rate_controller == "px4"
        self.c = c
        self.task = t
        self.surface = make_surface(mission.surface)
        self.q0 = self.surface.q_l(t.start_tip_ned_m)
        # the plan after pre-flight
        plan = [p for p in ("takeoff", "goto", "approach", "force", "retreat") if p in t.phases]
        if any(p in plan for p in _HYBRID):
            plan.append("hold")
        if "land" in t.phases:
            plan.append("land")
        self.plan = plan
        self.plan_i = -1
        # the kernel's tables (offboard.kernels: STATE, PARAMS, OUTPUT): numpy's for the compiled
        # step, lists of __slots__ objects for the interpreted one; the names are the state
        self.accelerated = bool(accel)
        self.compiled = bool(accel) and JIT_ENABLED
        comp = self.compiled
        self.ST = KN.STATE.table(2, comp)       # row 0 the state, row 1 the step's work copy
        self.PT = KN.PARAMS.table(1, comp)
        self.OT = KN.OUTPUT.table(1, comp)
        # the supervisor's way into them: a compiled table's fast view, an interpreted row itself
        if comp:
            self.x, self.p, self.o = (KN.STATE.view(self.ST), KN.PARAMS.view(self.PT),
                                      KN.OUTPUT.view(self.OT))
        else:
            self.x, self.p, self.o = self.ST[0], self.PT[0], self.OT[0]
        self._o_flat = self.OT.view(np.float64) if comp else None
        self.WP = np.zeros((max(KN.MAX_WAYPOINTS, len(t.trajectory_waypoints_q)), 2)) if comp \
            else []
        self._set_parameters(mission)
        self.set_period(1.0 / mission.plant.control_rate_hz)
        self.bails: dict[int, int] = {}  # reason code -> steps the supervisor acted in
        # the supervisor's own (not the step's): the outcome text, the last Output, reports
        self.outcome = None
        self.last_out = None
        self.collision = None            # the first collision the plant reported (note_collision)
        self.saturations: list[tuple[int, str]] = []   # (t_us, text) the plant reported
        x = self.x
        x.phase = KN.PREFLIGHT
        x.requested_us[:] = [_NAN] * len(KN.REQUESTS)
        x.entry_t_us = x.sup_t_us = x.stash_t_us = _NAN
        self._reset_hybrid()
        if comp:                         # compile (first use; cached on disk) now
            KN.ctrl_step(KN.STATE.table(2, True), self.PT, self.WP, _ZERO_READING,
                         KN.OUTPUT.table(1, True))

    def _set_parameters(self, mission) -> None:
        """PARAMS from the mission, by name."""
        P, c, t = self.p, self.c, self.task
        P.mass_kg, P.g_m_s2, P.max_thrust_n = self.m, self.g, self.lam_max
        P.tip_offset_frd_m[:] = self.d
        P.sigma_d1_m, P.sigma_d3_m, P.sigma_alpha = self.d1, self.d3, self.alpha
        P.surface_kind = self.surface.code
        P.surface_geometry[:] = self.surface.geometry()
        P.periodic_q1, P.periodic_q2 = {"plane": (False, False), "sphere": (False, True),
                                        "cylinder": (True, False)}[self.surface.kind]
        P.tangential_k, P.tangential_b = c.tangential_k, c.tangential_b
        P.tangential_ki = c.tangential_ki
        P.tangential_i_limit = (c.tangential_integral_limit_n / c.tangential_ki
                                if c.tangential_ki > 0.0 else 0.0)
        P.approach_kp, P.approach_kv = c.approach_kp, c.approach_kv
        P.approach_h_star_m = c.approach_h_star_m
        P.force_ki_1_s, P.force_b_n_s_m = c.force_ki_1_s, c.force_b_n_s_m
        P.i_f_limit = c.force_integral_limit_n / c.force_ki_1_s
        P.force_desired_n, P.force_ramp_time_s = c.force_desired_n, c.force_ramp_time_s
        P.contact_on_n, P.contact_off_n = c.contact_on_n, c.contact_off_n
        P.contact_on_us = int(round(c.contact_debounce_s * 1e6))
        P.contact_off_us = int(round(c.contact_off_debounce_s * 1e6))
        P.force_stale_us = int(round(c.force_stale_s * 1e6))
        P.nu3_mode = C.NU3_MODES.index(c.nu3_mode)
        P.nu3_eps, P.nu3_kappa_1_s, P.yaw_kp_1_s = c.nu3_eps, c.nu3_kappa_1_s, c.yaw_kp_1_s
        P.internal_damping_1_s = internal_damping_for_tool(self.mission)
        P.push_heading_mode = push_heading_mode(self.mission)
        P.drag_n_s_m = self.mission.vehicle.drag_n_s_m
        P.position_kp_1_s2, P.position_kd_1_s = c.position_kp_1_s2, c.position_kd_1_s
        P.attitude_gain_1_s = c.attitude_gain_1_s
        P.max_rate_rad_s, P.max_nu_rad_s = c.max_rate_rad_s, c.max_nu_rad_s
        P.max_tilt_rad = math.radians(c.max_tilt_deg)
        P.approach_timeout_us = int(t.approach_timeout_s * 1e6)
        P.approach_timeout_s = t.approach_timeout_s
        P.force_duration_us = int(t.force_duration_s * 1e6)
        P.retreat_duration_us = int(t.retreat_duration_s * 1e6)
        P.retreat_duration_s = t.retreat_duration_s
        P.retreat_distance_m = t.retreat_distance_m
        P.land_timeout_us = int(t.land_timeout_s * 1e6)
        P.start_tip_ned_m[:] = t.start_tip_ned_m
        P.px4_loop = self.px4_loop
        P.spread_g[:] = PM.spread_constants(mission)   # the torque's spread over the motors
        self.set_px4_parameters(mission)

    # ---------------------------------------------------------------- parameters from outside
    def set_period(self, T_s: float) -> None:
        """The control period T, s (the rate contract's T): the offboard sets the measured
        ODOMETRY interval here (offboard.period); default 1 / [plant] control_rate_hz."""
        self.T = float(T_s)
        self.T_us = int(round(1e6 * self.T))
        self.p.period_s = self.T

    def set_px4_parameters(self, mission) -> None:
        """The autopilot's PX4 rate-loop parameters (`mission` with the [px4] values read from
        it, offboard.client): the rate-loop inversion's constants and the thrust mapping from
        them, from the next step."""
        self.p.rinv_k[:] = PM.inversion_constants(mission)
        self.p.thrust_a = PM.thrust_mapping_factor(mission.px4.MPC_THR_HOVER,
                                                   self.m * self.g / self.lam_max)

    @property
    def rinv_k(self) -> tuple:
        """The rate-loop inversion's constants in use (px4_model.inversion_constants)."""
        return tuple(float(k) for k in self.p.rinv_k)

    # ---------------------------------------------------------------- the state, by name
    def tables(self) -> tuple:
        """The step's tables (state, parameters, waypoints, outputs: offboard.kernels' STATE,
        PARAMS, WP, OUTPUT), for a caller that runs `offboard.kernels.ctrl_step` itself (the
        fused loop, aerotool.inprocess.fastloop)."""
        return self.ST, self.PT, self.WP, self.OT

    @property
    def state(self):
        """The controller's state (offboard.kernels.STATE, one row: its fields by name)."""
        return self.x

    @property
    def phase(self) -> str:
        return KN.PHASE_NAMES[int(self.x.phase)]

    @property
    def law(self):
        return KN.LAW_NAMES[int(self.x.law)]

    @property
    def done(self) -> bool:
        return self.outcome is not None

    @property
    def t_us(self):
        """The last sample's time, us (None before the first)."""
        return int(self.x.t_us) if self.x.t_ok else None

    @property
    def omega_d(self):
        x = self.x
        return tuple(float(v) for v in x.omega_d) if x.omega_d_ok else None

    @property
    def wdot_prev(self) -> tuple:
        return tuple(float(v) for v in self.x.wdot_prev)

    @property
    def f_d(self) -> float:
        return float(self.x.f_d)

    @property
    def u_h_last(self) -> float:
        return float(self.x.u_h_last)

    @property
    def carry_u(self) -> float:
        return float(self.x.carry_u)

    @property
    def yaw0(self) -> float:
        return float(self.x.yaw0_rad)

    @yaw0.setter
    def yaw0(self, v: float) -> None:
        self.x.yaw0_rad = float(v)

    # ---------------------------------------------------------------- hybrid state
    def _reset_hybrid(self):
        x = self.x
        x.law = KN.LAW_NONE
        x.omega_d_ok = False
        x.wdot_prev[:] = (0.0, 0.0, 0.0)
        x.i_f = 0.0
        x.i_q[:] = (0.0, 0.0)            # (13)'s integral: from the approach's start on
        x.on_ok = x.off_ok = False
        x.ramp_t0_us = 0.0
        x.stale_warned = False
        x.contacted = False              # first switch into (15) happened
        x.traj_ok = False
        x.traj_t0_us = 0.0
        x.q_hold[:] = self.q0
        x.h_ref_ok = False               # retreat: the minimum-jerk h reference
        x.unload_from_n = 0.0
        x.unload_t0_us = _NAN
        x.h0_m = _NAN                    # approach reference start height (NaN: restart)
        x.h_t0_us = 0.0
        x.f_d = 0.0
        x.f_d0 = 0.0                     # f_d at the start of the ramp
        x.u_h_last = 0.0                 # the last u_h sent, N
        x.carry_from_ok = False          # u_h of (15) when a stale stream forced (14), N
        x.carry_u = 0.0                  # its remaining blend amplitude, N
        x.carry_t0_us = 0.0

    def _set_ref(self, p0, p1, t0_us: int, dur_s: float, yaw0: float, turn: float = 0.0) -> None:
        """The free-flight minimum-jerk line p0 -> p1 from t0_us over dur_s (rest at both ends),
        the heading yaw0 + turn s(t) with the same progress s (rad)."""
        x = self.x
        x.ref_ok = True
        x.ref_yaw0_rad = float(yaw0)
        x.ref_yaw_d_rad = float(turn)
        x.ref_p0[:] = tuple(p0)
        x.ref_d[:] = tuple(b - a for a, b in zip(p0, p1))
        x.ref_t0_us = t0_us
        x.ref_dur_s = dur_s

    def _set_hold(self, p) -> None:
        x = self.x
        x.hold_p_ok = True
        x.hold_p[:] = tuple(p)

    def _set_trajectory(self, tr, t0_us: int) -> None:
        """The force phase's trajectory (mission.trajectories.Trajectory) into the state and WP."""
        x = self.x
        x.traj_ok = True
        x.traj_t0_us = t0_us
        x.traj_kind = tr.shape.kind
        x.traj_q0[:] = tr.q0
        x.traj_amplitude[:] = tr.amplitude
        x.traj_duration_s, x.traj_blend_s = tr.duration_s, tr.blend_s
        x.traj_line_s, x.traj_omega, x.traj_tau_end = tr.line_s, tr.omega, tr.tau_end
        x.traj_n_waypoints = len(tr.waypoints)
        if self.compiled:
            self.WP[:] = 0.0
            for i, w in enumerate(tr.waypoints):
                self.WP[i] = w
        else:
            self.WP = list(tr.waypoints)

    def _trajectory_final(self):
        """Where the force phase's trajectory ends (Trajectory.final)."""
        x = self.x
        shape = Shape(int(x.traj_kind), (float(x.traj_q0[0]), float(x.traj_q0[1])),
                      (float(x.traj_amplitude[0]), float(x.traj_amplitude[1])),
                      float(x.traj_duration_s), float(x.traj_blend_s), float(x.traj_line_s),
                      float(x.traj_omega), float(x.traj_tau_end))
        n = int(x.traj_n_waypoints)
        wp = tuple((float(a), float(b)) for a, b in self.WP[:n])
        return shape_at(shape, wp, n, shape.duration_s + 1.0)[0]

    # ---------------------------------------------------------------- helpers
    def _request(self, out, name, t_us):
        i = KN.REQUESTS.index(name)
        if request_due(float(self.x.requested_us[i]), t_us):
            self.x.requested_us[i] = t_us
            out.requests.append(name)

    def _forget_request(self, name):
        self.x.requested_us[KN.REQUESTS.index(name)] = _NAN

    def _event(self, out, level, name, text):
        out.events.append((level, name, text))

    def _enter(self, out, phase, s, why=""):
        self.x.phase = KN.PHASE_CODES[phase]
        self.x.t_phase_us = s.t_us
        self._event(out, "info", "phase",
                    f"{phase} at t = {s.t_us * 1e-6:.3f} s" + (f" ({why})" if why else ""))

    def _abort(self, out, s, reason):
        x = self.x
        x.done = True
        self.outcome = f"aborted: {reason}"
        x.phase = KN.ABORT
        x.law = KN.LAW_NONE
        self._set_hold(s.position_ned_m)
        self._forget_request("hold")
        self._request(out, "hold", s.t_us)
        self._event(out, "error", "abort", f"t = {s.t_us * 1e-6:.3f} s: {reason}")

    def _finish(self, out, s):
        x = self.x
        x.done = True
        self.outcome = "completed"
        x.phase = KN.DONE
        x.law = KN.LAW_NONE
        self._event(out, "info", "phase", f"done at t = {s.t_us * 1e-6:.3f} s: completed")

    def note_saturation(self, text: str, t_us: int) -> None:
        """The plant reported an actuator at its limit (STATUSTEXT "<axis> saturated: ..."; the
        plant reports each axis's first step at the limit): an internal-dynamics abort later in
        the same phase names it, since it came first."""
        self.saturations.append((int(t_us), text))

    def _saturation_cause(self, t_us: int) -> str:
        """" (after <text>)" for the earliest saturation reported since the current phase began,
        else "" (the event log has its time)."""
        t_phase = self.x.t_phase_us
        for t, text in self.saturations:
            if t_phase <= t <= t_us:
                return f" (after {text})"
        return ""

    def note_collision(self, reason: str) -> None:
        """The plant reported a collision ("collision: ..."; the client reads it from STATUSTEXT):
        the next sample aborts into the failsafe unless [run] collision_aborts = false."""
        if self.collision is None and not self.done and \
                getattr(self.mission.run, "collision_aborts", True):
            self.collision = reason
            self.x.collision = True

    # ---------------------------------------------------------------- the step
    def _step_fn(self):
        fn = KN.ctrl_step
        return fn if self.accelerated else getattr(fn, "py_func", fn)

    def step(self, s: Sample) -> Output:
        """One control step for one telemetry sample: the kernel's step (offboard.kernels),
        with the supervisor's action (`_handle`) at each reason code it stops at."""
        smp = reading(s)
        out = Output((0.0, 0.0, 0.0), 0.0)
        fn = self._step_fn()
        ST, PT, WP, OT = self.ST, self.PT, self.WP, self.OT
        for _ in range(64):
            code = fn(ST, PT, WP, smp, OT)
            if code == 0:
                break
            self.bails[code] = self.bails.get(code, 0) + 1
            if code == KN.Y_DUPLICATE:
                lo = self.last_out
                return Output(lo.rates_sp_frd_rad_s, lo.thrust_norm, [], [], dict(lo.status),
                              lo.done, lo.outcome, lo.rates_intended_frd_rad_s)
            self._handle(code, out, s)
            WP = self.WP
        else:
            raise RuntimeError(f"offboard core: the step did not settle (reason {code})")
        self.output(s.t_us, out)
        out.done = self.outcome is not None
        out.outcome = self.outcome
        return out

    def outputs(self) -> list:
        """The last step's OUTPUT as floats, in OUTPUT's field order (offboard.status)."""
        if self._o_flat is not None:
            return self._o_flat.tolist()
        return _output_floats(self.o)

    def output(self, t_us: int, out=None, o=None):
        """The Output of the step the kernel finished (OUTPUT floats o: the last step's if None)
        into `out` (a new one if None: the fused loop's steps); it becomes last_out."""
        if o is None and not self.compiled:          # interpreted: the row's fields by name
            O = self.o
            r, ri = O.rates_sp_frd_rad_s, O.rates_intended_frd_rad_s
            rates, tn, status = (r[0], r[1], r[2]), O.thrust_norm, status_of(t_us, O)
            intended = (ri[0], ri[1], ri[2])
        else:
            if o is None:
                o = self.outputs()
            rates, tn = (o[_O_RATES], o[_O_RATES + 1], o[_O_RATES + 2]), o[_O_TN]
            intended = (o[_O_RI], o[_O_RI + 1], o[_O_RI + 2])
            status = status_record(t_us, o)
        if out is None:
            out = Output(rates, tn)
        else:
            out.rates_sp_frd_rad_s, out.thrust_norm = rates, tn
        out.rates_intended_frd_rad_s = intended
        out.status = status
        self.last_out = out
        return out

    # ---------------------------------------------------------------- the supervisor
    def _handle(self, code, out, s):
        """The discrete part of a step the kernel stopped at with reason `code` (its numbers in
        OUTPUT's x / xp): phases, requests, events and their text, on the state by name."""
        t = s.t_us
        xv = self.o.x
        x = (float(xv[0]), float(xv[1]))
        c = self.c
        st = self.x
        if code == KN.Y_STREAM:
            st.t_stream0_ok = True
            st.t_stream0_us = t
            if c.nu3_mode == "stabilize" and c.nu3_eps <= 1.0:
                self._event(out, "warning", "nu3_eps",
                            f"nu3_eps = {c.nu3_eps:g} <= 1: the nu3-action (26) cannot rotate "
                            f"(nu1, nu2) into the safe half-plane (THEORY 8)")
        elif code == KN.Y_COLLISION:
            self._abort(out, s, self.collision)
        elif code == KN.Y_MODE_LOST:
            self._abort(out, s, f"mode lost: the autopilot left OFFBOARD for {s.mode or 'unknown'}")
        elif code == KN.Y_DISARMED:
            self._abort(out, s, "disarmed during the mission")
        elif code in (KN.Y_RATE, KN.Y_TILT, KN.Y_NU):
            what = {KN.Y_RATE: f"|omega| = {x[0]:.2f} rad/s > max_rate_rad_s = "
                               f"{c.max_rate_rad_s:g}",
                    KN.Y_TILT: f"tilt = {math.degrees(x[0]):.1f} deg > max_tilt_deg = "
                               f"{c.max_tilt_deg:g}",
                    KN.Y_NU: f"|(nu1, nu2)| = {x[0]:.2f} rad/s > max_nu_rad_s = "
                             f"{c.max_nu_rad_s:g}"}[code]
            self._abort(out, s, f"internal dynamics: {what} in {self.phase}"
                                + self._saturation_cause(t))
        elif code == KN.Y_RESEND_HOLD:
            self._request(out, "hold", t)    # the abort's "hold" not reflected yet: re-send
        elif code == KN.Y_START:
            st.yaw0_rad = x[0]
            self._set_hold(s.position_ned_m)
            self._event(out, "info", "start", f"mission started at t = {t * 1e-6:.3f} s "
                                              f"(armed, OFFBOARD)")
            st.sup_t_us = t                  # no monitor in the step that starts the mission
            self._next_phase(out, s)
            self._entered(t)
        elif code == KN.Y_REQ_OFFBOARD:
            self._request(out, "offboard", t)
        elif code == KN.Y_REQ_ARM:
            self._request(out, "arm", t)
        elif code == KN.Y_PREFLIGHT_TIMEOUT:
            self._abort(out, s, f"not armed and in OFFBOARD within {PREFLIGHT_TIMEOUT_S:g} s "
                                f"(armed = {s.armed}, mode = {s.mode})")
        elif code in (KN.Y_END_DONE, KN.Y_LANDED):
            self._finish(out, s)
        elif code == KN.Y_END_REQUEST:
            self._request(out, self._end_kind(), t)
        elif code == KN.Y_END_TIMEOUT:
            self._abort(out, s, f"{self._end_kind()} not confirmed within "
                                f"{END_CONFIRM_TIMEOUT_S:g} s")
        elif code == KN.Y_REQ_LAND:
            self._request(out, "land", t)
        elif code == KN.Y_REQ_DISARM:
            self._request(out, "disarm", t)
        elif code == KN.Y_LAND_TIMEOUT:
            up = -s.position_ned_m[2] - self.mission.vehicle.landing_gear_height_m
            self._abort(out, s, f"landing did not finish within land_timeout_s = "
                                f"{self.task.land_timeout_s:g} s (gear {up:.3f} m above the "
                                f"ground, {'landed' if s.landed else 'not landed'}, "
                                f"{'armed' if s.armed else 'disarmed'})")
        elif code in (KN.Y_TAKEOFF_DONE, KN.Y_TAKEOFF_TIMEOUT, KN.Y_GOTO_END, KN.Y_HOLD_END):
            o = self.o
            self._set_hold(tuple(float(v) for v in o.xp))     # the reference point now
            err = x[0]
            if code == KN.Y_TAKEOFF_DONE:
                self._next_phase(out, s, "take-off altitude reached")
            elif code == KN.Y_TAKEOFF_TIMEOUT:
                self._event(out, "warning", "takeoff",
                            f"take-off not settled after {TAKEOFF_SETTLE_TIMEOUT_S:g} s "
                            f"(position error {err:.2f} m, speed {x[1]:.2f} m/s): going on")
                self._next_phase(out, s, f"take-off timed out {err:.3f} m short")
            elif code == KN.Y_GOTO_END:
                self._timer_ended(out, s, "goto", err, f"start pose reached, tip {err:.3f} m off",
                                  f"t = {t * 1e-6:.3f} s: the tool tip is {err:.3f} m from "
                                  f"start_tip_ned_m after goto_duration_s: going on")
            else:
                self._next_phase(out, s)
            if not self._entered(t):         # still free flight: this step's output stays
                st.stash_t_us = t
                r = o.rates_sp_frd_rad_s
                st.stash[:] = (float(r[0]), float(r[1]), float(r[2]), float(o.thrust_n))
        elif code == KN.Y_STALE:
            st.stale_warned = True
            wt = s.wrench_time_us
            age = "no force sample yet" if wt is None else \
                f"newest force sample {(t - wt) * 1e-6:.3f} s old"
            self._event(out, "warning", "force_stale",
                        f"t = {t * 1e-6:.3f} s: no contact information ({age} > "
                        f"force_stale_s = {c.force_stale_s:g} s)"
                        + (": back to (14)" if st.law == KN.LAW_FORCE else ""))
        elif code == KN.Y_STALE_FALLBACK:
            self._switch_to_approach(out, s, x[0], "force stream stale")
        elif code == KN.Y_CONTACT:
            xp = self.o.xp
            self._switch_to_force(out, s, x[0], (float(xp[0]), float(xp[1])))
        elif code == KN.Y_CONTACT_LOST:
            self._switch_to_approach(out, s, x[0], "contact lost")
        elif code in (KN.Y_APPROACH_TIMEOUT, KN.Y_FORCE_NO_CONTACT):
            self._abort(out, s, f"no contact within approach_timeout_s = "
                                f"{self.task.approach_timeout_s:g} s (h = {x[1]:.3f} m)")
        elif code == KN.Y_FORCE_END:
            self._next_phase(out, s, "force phase complete")
        elif code == KN.Y_UNLOADED:
            st.law = KN.LAW_APPROACH
            st.f_d = 0.0
            self._event(out, "info", "unloaded",
                        f"(15) -> (14) at t = {t * 1e-6:.3f} s: f_d ramped down to 0, retreating")
        elif code == KN.Y_RETREAT_END:
            h = x[1]
            self._timer_ended(out, s, "retreat", self.task.retreat_distance_m - h,
                              f"retreat complete, h = {h:.3f} m",
                              f"t = {t * 1e-6:.3f} s: h = {h:.3f} m after retreat_duration_s "
                              f"(retreat_distance_m = {self.task.retreat_distance_m:g} m)")
        elif code == KN.Y_SATURATED:
            st.sat_warned = True
            self._event(out, "warning", "thrust_saturated",
                        f"t = {t * 1e-6:.3f} s: lambda = {x[0]:.2f} N > max_thrust_n = "
                        f"{self.lam_max:g} N (clamped)")
        else:
            raise RuntimeError(f"offboard core: unknown reason code {code}")

    def _end_kind(self) -> str:
        return "disarm" if self.x.end_kind == KN.END_DISARM else "hold"

    def _timer_ended(self, out, s, name, short_m, reached, warning):
        """A phase that ends on its timer: on to the next one, with a warning if it is more than
        POSE_TOLERANCE_M short of its target."""
        if abs(short_m) <= POSE_TOLERANCE_M:
            self._next_phase(out, s, reached)
        else:
            self._event(out, "warning", name, warning)
            self._next_phase(out, s, f"{name} timed out {short_m:.3f} m short")

    def _entered(self, t_us) -> bool:
        """After a phase change: whether the hybrid law starts at this sample (dt = 0)."""
        x = self.x
        if x.phase in (KN.APPROACH, KN.FORCE, KN.RETREAT) and not x.done:
            x.entry_t_us = t_us
            return True
        return False

    # ---------------------------------------------------------------- phase sequencing
    def _next_phase(self, out, s, why=""):
        self.plan_i += 1
        if self.plan_i >= len(self.plan):
            self._end_plan(out, s, why)
            return
        ph = self.plan[self.plan_i]
        self._enter(out, ph, s, why)
        x = self.x
        p = tuple(s.position_ned_m)
        yaw0 = float(x.yaw0_rad)
        if ph == "takeoff":
            p1 = (p[0], p[1], -self.task.takeoff_altitude_m)
            self._set_ref(p, p1, s.t_us, _move_duration(p, p1), yaw0)
        elif ph == "goto":
            # turn to the planned heading (mission.heading: the tool facing the surface) on the
            # way to the start pose at that heading; the hybrid phases hold it from here on
            yaw1 = planned_yaw_rad(self.mission, yaw0)
            turn = wrap_pi(yaw1 - yaw0)
            x.yaw0_rad = yaw1
            dw = C.mat_vec(C.rz(yaw1), self.d)
            tip = self.task.start_tip_ned_m
            p1 = (tip[0] - dw[0], tip[1] - dw[1], tip[2] - dw[2])
            dur = goto_duration_s(math.sqrt(sum((b - a) ** 2 for a, b in zip(p, p1))), turn)
            self._set_ref(p, p1, s.t_us, dur, yaw0, turn)
            x.settle_until_us = s.t_us + int((dur + self.task.goto_duration_s) * 1e6)
        elif ph == "hold":
            R = C.quat_to_rot(s.quaternion_wxyz)
            y, _ = C.tip_state(p, s.velocity_ned_m_s, R, s.body_rates_frd_rad_s, self.d)
            dw = C.mat_vec(C.rz(yaw0), self.d)
            p1 = (y[0] - dw[0], y[1] - dw[1], y[2] - dw[2])   # keep the tip where it is
            self._set_ref(p1, p1, s.t_us, 1.0, yaw0)
            self._set_hold(p1)
            self._reset_hybrid()
        elif ph == "land":
            if not x.hold_p_ok:
                self._set_hold(p)
            self._forget_request("land")
            self._request(out, "land", s.t_us)
        elif ph == "approach":
            self._start_hybrid(s)
        elif ph == "force":
            if x.law == KN.LAW_NONE:
                self._start_hybrid(s)
        elif ph == "retreat":
            if x.law == KN.LAW_NONE:
                self._start_hybrid(s)
            if x.traj_ok:
                x.q_hold[:] = self._trajectory_final()
            x.traj_ok = False
            x.unload_t0_us = s.t_us if x.law == KN.LAW_FORCE else _NAN
            x.unload_from_n = float(x.f_d)
            x.h_ref_ok = False

    def _end_plan(self, out, s, why=""):
        """No phases left without a land phase: hand over to HOLD (or disarm on the ground)."""
        if why:                          # how the last phase ended (a timer says so)
            self._event(out, "info", "phase", f"hold at t = {s.t_us * 1e-6:.3f} s ({why})")
        x = self.x
        x.phase = KN.HOLD
        if not x.hold_p_ok:
            self._set_hold(s.position_ned_m)
        x.end_kind = KN.END_DISARM if s.landed else KN.END_HOLD
        x.t_phase_us = s.t_us
        self._request(out, self._end_kind(), s.t_us)

    def _start_hybrid(self, s):
        self._reset_hybrid()
        self.x.law = KN.LAW_APPROACH
        self.x.h0_m = _NAN

    # ---------------------------------------------------------------- the hybrid law's switches
    def _switch_to_force(self, out, s, f_h, q_l):
        x = self.x
        x.law = KN.LAW_FORCE
        x.i_f = 0.0
        x.on_ok = x.off_ok = False
        x.ramp_t0_us = s.t_us
        F = self.c.force_desired_n
        x.f_d0 = f_h if 0.0 < f_h < F else (F if f_h >= F else 0.0)
        x.f_d = x.f_d0
        first = not x.contacted
        self._event(out, "info", "contact",
                    f"(14) -> (15) at t = {s.t_us * 1e-6:.3f} s, f_h = {f_h:.3f} N"
                    + (" (first contact)" if first else ""))
        if first:
            x.contacted = True
            if x.phase == KN.APPROACH:
                if "force" in self.plan:
                    self._next_phase(out, s, "contact")
                else:
                    self._next_phase(out, s, "contact (no force phase)")
            if x.phase == KN.FORCE:
                self._set_trajectory(make_trajectory(self.task, q_l), s.t_us)

    def _switch_to_approach(self, out, s, f_h, why):
        x = self.x
        x.law = KN.LAW_APPROACH
        x.on_ok = x.off_ok = False
        x.h0_m = _NAN
        # a stale stream says nothing about the contact: blend the push out instead of dropping it
        x.carry_from_ok = why == "force stream stale"
        if x.carry_from_ok:
            x.carry_from = x.u_h_last
        x.carry_u = 0.0
        fh = "n/a" if f_h != f_h else f"{f_h:.3f} N"
        level = "info" if (x.phase == KN.RETREAT and why == "contact lost") else "warning"
        self._event(out, level, "contact_lost",
                    f"(15) -> (14) at t = {s.t_us * 1e-6:.3f} s, f_h = {fh} ({why})")


# ---------------------------------------------------------------------------------------------
# the sample and the outputs as the kernel has them

def reading(s) -> tuple:
    """Sample s as the kernel's Reading fields (a plain tuple, offboard.kernels.READING)."""
    wt = s.wrench_time_us
    f, tq = s.force_frd_n, s.torque_frd_nm
    p, v, q, w = s.position_ned_m, s.velocity_ned_m_s, s.quaternion_wxyz, s.body_rates_frd_rad_s
    return (float(s.t_us), (float(p[0]), float(p[1]), float(p[2])),
            (float(v[0]), float(v[1]), float(v[2])),
            (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            (float(w[0]), float(w[1]), float(w[2])), wt is not None,
            0.0 if wt is None else float(wt), (float(f[0]), float(f[1]), float(f[2])),
            (float(tq[0]), float(tq[1]), float(tq[2])), bool(s.armed),
            KN.MODES.get(s.mode, KN.MODE_NONE), bool(s.landed))


_ZERO_READING = (0.0, (0.0,) * 3, (0.0,) * 3, (1.0, 0.0, 0.0, 0.0), (0.0,) * 3, False, 0.0,
                 (0.0,) * 3, (0.0,) * 3, False, 0, False)
_O_RATES = KN.OUTPUT.offset("rates_sp_frd_rad_s")
_O_TN = KN.OUTPUT.offset("thrust_norm")
_O_RI = KN.OUTPUT.offset("rates_intended_frd_rad_s")


def _output_source() -> str:
    parts = []
    for f in KN.OUTPUT.fields:
        parts += [f"o.{f.name}[{k}]" for k in range(f.n)] if f.n else [f"o.{f.name}"]
    return "def _output_floats(o):\n    return [" + ", ".join(parts) + "]"


exec(compile(_output_source(), "<offboard.core._output_floats>", "exec"))   # noqa: S102
