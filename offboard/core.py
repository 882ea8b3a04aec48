"""The offboard controller's pure core: `OffboardCore(mission).step(Sample) -> Output`.

No sockets, files or clock: everything runs on the sample time stamps, so a lockstep run is
reproducible. The per-sample arithmetic is `offboard.kernels.ctrl_step`; this module is the
supervisor around it (phases, requests, events and their text) and the state's named view
(`CtrlAccel`). The phases and the status fields are on `OffboardCore`; the laws are THEORY 10,
the function map DEVNOTES "offboard/", the status topic LOG.md /offboard/status.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mission.jit import ENABLED as JIT_ENABLED
from mission.model import G_M_S2, MissionError
from mission.surfaces import make_surface
from mission.timing import move_duration_s
from mission.trajectories import make_trajectory

from . import control as C
from . import kernels as KN
from . import px4_model as PM
from .rules import (END_CONFIRM_TIMEOUT_S, HOLD_AFTER_HYBRID_S,
                    POSE_TOLERANCE_M, PREFLIGHT_TIMEOUT_S, REQUEST_RETRY_S,
                    TAKEOFF_SETTLE_TIMEOUT_S, request_due)

__all__ = ["Sample", "Output", "OffboardCore", "HOLD_AFTER_HYBRID_S", "REQUEST_RETRY_S",
           "PREFLIGHT_TIMEOUT_S", "STATUS_FIELDS"]

STATUS_FIELDS = ("t_s", "phase", "law", "force_desired_n", "force_normal_n", "q_l_m", "q_d_m",
                 "nu", "thrust_n", "rates_sp_frd_rad_s")

_NAN = float("nan")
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
    status: dict = field(default_factory=dict)     # the LOG.md /offboard/status fields
    done: bool = False
    outcome: str | None = None      # "completed" | "aborted: <reason>"
    rates_intended_frd_rad_s: tuple | None = None   # [3] the rate the setpoint aims at by the end
    #                                 of its hold (PX4's loop: the inversion's w + a T; else the
    #                                 setpoint); None = the setpoint (offboard.predictor)


class _MinJerk3:
    """Minimum-jerk straight line p0 -> p1 starting at t0_us over dur_s (rest at both ends)."""

    def __init__(self, p0, p1, t0_us: int, dur_s: float):
        self.p0 = tuple(p0)
        self.d = tuple(b - a for a, b in zip(p0, p1))
        self.t0_us = t0_us
        self.dur_s = dur_s

    @classmethod
    def along(cls, p0, d, t0_us: int, dur_s: float):
        """The line from p0 along d (as the kernel makes the retreat's h reference)."""
        ref = cls.__new__(cls)
        ref.p0, ref.d, ref.t0_us, ref.dur_s = tuple(p0), tuple(d), t0_us, dur_s
        return ref


def _move_duration(p0, p1) -> float:
    """Duration of a minimum-jerk move with peak speed FREE_MAX_SPEED_M_S (>= 2 s)."""
    return move_duration_s(math.sqrt(sum((b - a) ** 2 for a, b in zip(p0, p1))))


class OffboardCore:
    """The hybrid force/motion controller and its task phases. Pure.

    Every step runs `offboard.kernels.ctrl_step`, the one implementation of what the controller
    computes per step; it stops with a reason code where the step needs the supervisor (a phase
    change, a law switch, a request, an event), which acts (`_handle`: plain Python, phases,
    events, strings) and runs the step again. `accel` True: the kernel compiled by numba (unless
    AEROTOOL_NUMBA=0); False: the same function interpreted (tests/test_offboard_kernels.py
    compares the two). With accel the attributes the kernel changes (t_us, omega_d, I_f, f_d,
    ...) are held in its arrays between steps: call `sync()` before reading or changing them from
    outside; interpreted, they are current after every step (slower: a pack and a sync each).

    No sockets, files or clock: every timer, ramp and integrator runs on the sample time stamps
    (`Sample.t_us`, the plant's simulated time), so a lockstep run is reproducible. The MAVLink
    shell (`offboard.client`) builds a `Sample` from ODOMETRY + TOOL_WRENCH +
    HEARTBEAT/EXTENDED_SYS_STATE, sends `Output.rates_sp_frd_rad_s` / `thrust_norm` as
    SET_ATTITUDE_TARGET, turns `requests` into COMMAND_LONGs and logs `events` and `status` (LOG.md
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
      started). goto puts the tool tip at start_tip_ned_m and settles for goto_duration_s.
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

    Status (LOG.md /offboard/status, exactly STATUS_FIELDS): law is "approach" | "force" in the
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
        self.T = 1.0 / mission.plant.control_rate_hz
        # the autopilot's rate loop: stock PX4 (rate-loop inversion, thrust curve:
        # docs/px4_control.md) or the paper's (18) (the rate contract, lambda / lambda_max)
        self.px4_loop = mission.plant.rate_controller == "px4"
        self.rinv_k = PM.inversion_constants(mission)
        self.rinv_state = (0.0,) * 6   # the replica of PX4's rate integrator, int (w_d - w)
        self.thrust_a = PM.thrust_mapping_factor(mission.px4.MPC_THR_HOVER,
                                                 self.m * self.g / self.lam_max)
        self.spread_g = PM.spread_constants(mission)   # the torque's spread over the motors
        self.T_us = int(round(1e6 * self.T))
        self.c = c
        self.task = t
        self.surface = make_surface(mission.surface)
        kind = self.surface.kind
        self.periodic = {"plane": (False, False), "sphere": (False, True),
                         "cylinder": (True, False)}[kind]
        self.stale_us = int(round(c.force_stale_s * 1e6))
        self.on_us = int(round(c.contact_debounce_s * 1e6))
        self.off_us = int(round(c.contact_off_debounce_s * 1e6))
        self.if_limit = c.force_integral_limit_n / c.force_ki_1_s
        self.max_tilt = math.radians(c.max_tilt_deg)
        self.q0 = self.surface.q_l(t.start_tip_ned_m)
        # the plan after pre-flight
        plan = [p for p in ("takeoff", "goto", "approach", "force", "retreat") if p in t.phases]
        if any(p in plan for p in _HYBRID):
            plan.append("hold")
        if "land" in t.phases:
            plan.append("land")
        self.plan = plan
        self.plan_i = -1
        # state
        self.phase = "preflight"
        self.t_us = None                 # last sample time
        self.t_stream0_us = None
        self.t_phase_us = 0
        self.requested = {}              # request name -> last t_us sent
        self.done = False
        self.outcome = None
        self.last_out = None
        self.yaw0 = 0.0
        self.hold_p = None               # free-flight hold target (CoM), NED m
        self.ref = None                  # _MinJerk3 of the free-flight phases
        self.settle_until_us = 0
        self.landed_since_us = None
        self.end_kind = None             # what the final wait is for: "hold" | "disarm"
        self.sat_warned = False
        self.collision = None            # the first collision the plant reported (note_collision)
        self.saturations: list[tuple[int, str]] = []   # (t_us, text) the plant reported
        self._reset_hybrid()
        self._accel = CtrlAccel(self, compiled=bool(accel))

    @property
    def accelerated(self) -> bool:
        return self._accel.compiled

    def set_period(self, T_s: float) -> None:
        """The control period T, s (the rate contract's T): the offboard sets the measured
        ODOMETRY interval here (offboard.period); default 1 / [plant] control_rate_hz."""
        self.T = float(T_s)
        self.T_us = int(round(1e6 * self.T))
        self._accel.P[KN.P_T] = self.T       # the kernel's copy (CtrlAccel's CP)

    def set_px4_parameters(self, mission) -> None:
        """The autopilot's PX4 rate-loop parameters (`mission` with the [px4] values read from
        it, offboard.client): the rate-loop inversion's constants and the thrust mapping from
        them, from the next step (the compiled step's copy too)."""
        self.rinv_k = PM.inversion_constants(mission)
        self.thrust_a = PM.thrust_mapping_factor(mission.px4.MPC_THR_HOVER,
                                                 self.m * self.g / self.lam_max)
        self._accel.P[KN.P_RINV:KN.P_RINV + PM.N_CONSTANTS] = self.rinv_k
        self._accel.P[KN.P_THRA] = self.thrust_a

    def sync(self) -> None:
        """Bring the attributes up to date after compiled steps (see the class doc)."""
        self._accel.sync(self)

    # ---------------------------------------------------------------- hybrid state
    def _reset_hybrid(self):
        self.law = None                  # "approach" (14) | "force" (15) | None (free flight)
        self.omega_d = None
        self.wdot_prev = (0.0, 0.0, 0.0)
        self.I_f = 0.0
        self.on_since = None
        self.off_since = None
        self.ramp_t0_us = 0
        self.stale_warned = False
        self.contacted = False           # first switch into (15) happened
        self.traj = None
        self.traj_t0_us = 0
        self.q_hold = self.q0
        self.h_ref = None                # retreat: _MinJerk of h
        self.unload_from = 0.0
        self.unload_t0_us = None
        self.h0 = _NAN                   # approach reference start height (NaN: restart)
        self.h_t0_us = 0
        self.f_d = 0.0
        self.f_d0 = 0.0                  # f_d at the start of the ramp
        self.u_h_last = 0.0              # the last u_h sent, N
        self.carry_from = None           # u_h of (15) when a stale stream forced (14), N
        self.carry_u = 0.0               # its remaining blend amplitude, N
        self.carry_t0_us = 0

    # ---------------------------------------------------------------- helpers
    def _request(self, out, name, t_us):
        if request_due(_f(self.requested.get(name)), t_us):
            self.requested[name] = t_us
            out.requests.append(name)

    def _event(self, out, level, name, text):
        out.events.append((level, name, text))

    def _enter(self, out, phase, s, why=""):
        self.phase = phase
        self.t_phase_us = s.t_us
        self._event(out, "info", "phase",
                    f"{phase} at t = {s.t_us * 1e-6:.3f} s" + (f" ({why})" if why else ""))

    def _abort(self, out, s, reason):
        self.done = True
        self.outcome = f"aborted: {reason}"
        self.phase = "abort"
        self.law = None
        self.hold_p = tuple(s.position_ned_m)
        self.requested.pop("hold", None)
        self._request(out, "hold", s.t_us)
        self._event(out, "error", "abort", f"t = {s.t_us * 1e-6:.3f} s: {reason}")

    def _finish(self, out, s):
        self.done = True
        self.outcome = "completed"
        self.phase = "done"
        self.law = None
        self._event(out, "info", "phase", f"done at t = {s.t_us * 1e-6:.3f} s: completed")

    def note_saturation(self, text: str, t_us: int) -> None:
        """The plant reported an actuator at its limit (STATUSTEXT "<axis> saturated: ..."; the
        plant reports each axis's first step at the limit): an internal-dynamics abort later in
        the same phase names it, since it came first."""
        self.saturations.append((int(t_us), text))

    def _saturation_cause(self, t_us: int) -> str:
        """" (after <text>)" for the earliest saturation reported since the current phase began,
        else "" (the event log has its time)."""
        for t, text in self.saturations:
            if self.t_phase_us <= t <= t_us:
                return f" (after {text})"
        return ""

    def note_collision(self, reason: str) -> None:
        """The plant reported a collision ("collision: ..."; the client reads it from STATUSTEXT):
        the next sample aborts into the failsafe unless [run] collision_aborts = false."""
        if self.collision is None and not self.done and \
                getattr(self.mission.run, "collision_aborts", True):
            self.collision = reason

    # ---------------------------------------------------------------- the step
    def step(self, s: Sample) -> Output:
        """One control step for one telemetry sample: the kernel's step (offboard.kernels),
        with the supervisor's action (`_handle`) at each reason code it stops at."""
        acc = self._accel
        acc.collision(self.collision is not None)
        smp = acc.sample(s)
        out = Output((0.0, 0.0, 0.0), 0.0)
        for _ in range(64):
            code = acc.run(self, smp)
            if code == 0:
                break
            if code == KN.Y_DUPLICATE:
                lo = self.last_out
                return Output(lo.rates_sp_frd_rad_s, lo.thrust_norm, [], [], dict(lo.status),
                              lo.done, lo.outcome, lo.rates_intended_frd_rad_s)
            self._handle(code, out, s, acc)
            acc.pack(self)
        else:
            raise RuntimeError(f"offboard core: the step did not settle (reason {code})")
        acc.output(self, s.t_us, out)
        out.done = self.done
        out.outcome = self.outcome
        if not acc.compiled:
            acc.sync(self)                   # interpreted: the attributes stay current
        return out

    # ---------------------------------------------------------------- the supervisor
    def _handle(self, code, out, s, acc):
        """The discrete part of a step the kernel stopped at with reason `code` (its numbers in
        acc.OUT): phases, requests, events and their text. The attributes are in sync."""
        t = s.t_us
        x = acc.values(KN.O_X, 2)
        c = self.c
        if code == KN.Y_STREAM:
            self.t_stream0_us = t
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
            self.yaw0 = x[0]
            self.hold_p = tuple(s.position_ned_m)
            self._event(out, "info", "start", f"mission started at t = {t * 1e-6:.3f} s "
                                              f"(armed, OFFBOARD)")
            acc.sup_t = t                    # no monitor in the step that starts the mission
            self._next_phase(out, s)
            self._entered(acc, t)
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
            self._request(out, self.end_kind, t)
        elif code == KN.Y_END_TIMEOUT:
            self._abort(out, s, f"{self.end_kind} not confirmed within "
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
            o = acc.OUT
            self.hold_p = tuple(acc.values(KN.O_XP, 3))    # the reference point now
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
            if not self._entered(acc, t):    # still free flight: this step's output stays
                acc.stash_t = t
                acc.stash = (o[KN.O_R0], o[KN.O_R1], o[KN.O_R2], o[KN.O_LAM])
        elif code == KN.Y_STALE:
            self.stale_warned = True
            wt = s.wrench_time_us
            age = "no force sample yet" if wt is None else \
                f"newest force sample {(t - wt) * 1e-6:.3f} s old"
            self._event(out, "warning", "force_stale",
                        f"t = {t * 1e-6:.3f} s: no contact information ({age} > "
                        f"force_stale_s = {c.force_stale_s:g} s)"
                        + (": back to (14)" if self.law == "force" else ""))
        elif code == KN.Y_STALE_FALLBACK:
            self._switch_to_approach(out, s, x[0], "force stream stale")
        elif code == KN.Y_CONTACT:
            q_l = tuple(acc.values(KN.O_XP, 2))
            self._switch_to_force(out, s, x[0], q_l)
        elif code == KN.Y_CONTACT_LOST:
            self._switch_to_approach(out, s, x[0], "contact lost")
        elif code in (KN.Y_APPROACH_TIMEOUT, KN.Y_FORCE_NO_CONTACT):
            self._abort(out, s, f"no contact within approach_timeout_s = "
                                f"{self.task.approach_timeout_s:g} s (h = {x[1]:.3f} m)")
        elif code == KN.Y_FORCE_END:
            self._next_phase(out, s, "force phase complete")
        elif code == KN.Y_UNLOADED:
            self.law = "approach"
            self.f_d = 0.0
            self._event(out, "info", "unloaded",
                        f"(15) -> (14) at t = {t * 1e-6:.3f} s: f_d ramped down to 0, retreating")
        elif code == KN.Y_RETREAT_END:
            h = x[1]
            self._timer_ended(out, s, "retreat", self.task.retreat_distance_m - h,
                              f"retreat complete, h = {h:.3f} m",
                              f"t = {t * 1e-6:.3f} s: h = {h:.3f} m after retreat_duration_s "
                              f"(retreat_distance_m = {self.task.retreat_distance_m:g} m)")
        elif code == KN.Y_SATURATED:
            self.sat_warned = True
            self._event(out, "warning", "thrust_saturated",
                        f"t = {t * 1e-6:.3f} s: lambda = {x[0]:.2f} N > max_thrust_n = "
                        f"{self.lam_max:g} N (clamped)")
        else:
            raise RuntimeError(f"offboard core: unknown reason code {code}")

    def _timer_ended(self, out, s, name, short_m, reached, warning):
        """A phase that ends on its timer: on to the next one, with a warning if it is more than
        POSE_TOLERANCE_M short of its target."""
        if abs(short_m) <= POSE_TOLERANCE_M:
            self._next_phase(out, s, reached)
        else:
            self._event(out, "warning", name, warning)
            self._next_phase(out, s, f"{name} timed out {short_m:.3f} m short")

    def _entered(self, acc, t_us) -> bool:
        """After a phase change: whether the hybrid law starts at this sample (dt = 0)."""
        if self.phase in _HYBRID and not self.done:
            acc.entry_t = t_us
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
        p = tuple(s.position_ned_m)
        if ph == "takeoff":
            p1 = (p[0], p[1], -self.task.takeoff_altitude_m)
            self.ref = _MinJerk3(p, p1, s.t_us, _move_duration(p, p1))
        elif ph == "goto":
            dw = C.mat_vec(C.rz(self.yaw0), self.d)
            tip = self.task.start_tip_ned_m
            p1 = (tip[0] - dw[0], tip[1] - dw[1], tip[2] - dw[2])
            dur = _move_duration(p, p1)
            self.ref = _MinJerk3(p, p1, s.t_us, dur)
            self.settle_until_us = s.t_us + int((dur + self.task.goto_duration_s) * 1e6)
        elif ph == "hold":
            R = C.quat_to_rot(s.quaternion_wxyz)
            y, _ = C.tip_state(p, s.velocity_ned_m_s, R, s.body_rates_frd_rad_s, self.d)
            dw = C.mat_vec(C.rz(self.yaw0), self.d)
            p1 = (y[0] - dw[0], y[1] - dw[1], y[2] - dw[2])   # keep the tip where it is
            self.ref = _MinJerk3(p1, p1, s.t_us, 1.0)
            self.hold_p = p1
            self._reset_hybrid()
        elif ph == "land":
            self.hold_p = p if self.hold_p is None else self.hold_p
            self.requested.pop("land", None)
            self._request(out, "land", s.t_us)
        elif ph == "approach":
            self._start_hybrid(s)
        elif ph == "force":
            if self.law is None:
                self._start_hybrid(s)
        elif ph == "retreat":
            if self.law is None:
                self._start_hybrid(s)
            self.q_hold = self.traj.final() if self.traj is not None else self.q_hold
            self.traj = None
            self.unload_t0_us = s.t_us if self.law == "force" else None
            self.unload_from = self.f_d
            self.h_ref = None

    def _end_plan(self, out, s, why=""):
        """No phases left without a land phase: hand over to HOLD (or disarm on the ground)."""
        if why:                          # how the last phase ended (a timer says so)
            self._event(out, "info", "phase", f"hold at t = {s.t_us * 1e-6:.3f} s ({why})")
        self.phase = "hold"
        self.hold_p = tuple(s.position_ned_m) if self.hold_p is None else self.hold_p
        self.end_kind = "disarm" if s.landed else "hold"
        self.t_phase_us = s.t_us
        self._request(out, self.end_kind, s.t_us)

    def _start_hybrid(self, s):
        self._reset_hybrid()
        self.law = "approach"
        self.h0 = _NAN

    # ---------------------------------------------------------------- the hybrid law's switches
    def _switch_to_force(self, out, s, f_h, q_l):
        self.law = "force"
        self.I_f = 0.0
        self.on_since = self.off_since = None
        self.ramp_t0_us = s.t_us
        F = self.c.force_desired_n
        self.f_d0 = f_h if 0.0 < f_h < F else (F if f_h >= F else 0.0)
        self.f_d = self.f_d0
        first = not self.contacted
        self._event(out, "info", "contact",
                    f"(14) -> (15) at t = {s.t_us * 1e-6:.3f} s, f_h = {f_h:.3f} N"
                    + (" (first contact)" if first else ""))
        if first:
            self.contacted = True
            if self.phase == "approach":
                if "force" in self.plan:
                    self._next_phase(out, s, "contact")
                else:
                    self._next_phase(out, s, "contact (no force phase)")
            if self.phase == "force":
                self.traj = make_trajectory(self.task, q_l)
                self.traj_t0_us = s.t_us

    def _switch_to_approach(self, out, s, f_h, why):
        self.law = "approach"
        self.on_since = self.off_since = None
        self.h0 = _NAN
        # a stale stream says nothing about the contact: blend the push out instead of dropping it
        self.carry_from = self.u_h_last if why == "force stream stale" else None
        self.carry_u = 0.0
        fh = "n/a" if f_h != f_h else f"{f_h:.3f} N"
        level = "info" if (self.phase == "retreat" and why == "contact lost") else "warning"
        self._event(out, level, "contact_lost",
                    f"(15) -> (14) at t = {s.t_us * 1e-6:.3f} s, f_h = {fh} ({why})")


# ---------------------------------------------------------------------------------------------
# the state's named view: the attributes <-> the kernel's arrays (offboard.kernels' layouts)

def _f(x) -> float:
    return _NAN if x is None else float(x)


class CtrlAccel:
    """The kernel's arrays for one OffboardCore: CP (the mission's parameters), CS (the state,
    packed from the attributes when the kernel takes over after the supervisor, synced back
    before the supervisor acts: `owned` says CS holds it), OUT; the step's marks (entry_t,
    sup_t, stash_t / stash: kernels.CS); `bails` counts the reason codes. Compiled, the arrays
    are numpy's (the fused loop shares them); interpreted, Python lists (plain floats: faster
    than numpy scalars, the same IEEE numbers)."""

    def __init__(self, core, compiled: bool):
        self.compiled = compiled
        self.lists = not (compiled and JIT_ENABLED)
        c, t = core.c, core.task
        P = np.zeros(KN.CP_SIZE)
        P[KN.P_M], P[KN.P_G], P[KN.P_LMAX], P[KN.P_T] = core.m, core.g, core.lam_max, core.T
        P[KN.P_D:KN.P_D + 3] = core.d
        P[KN.P_SD1], P[KN.P_SD3], P[KN.P_AL] = core.d1, core.d3, core.alpha
        P[KN.P_SKIND] = core.surface.code
        P[KN.P_SURF:KN.P_SURF + 12] = core.surface.geometry()
        P[KN.P_PER0], P[KN.P_PER1] = (1.0 if v else 0.0 for v in core.periodic)
        P[KN.P_TK], P[KN.P_TB] = c.tangential_k, c.tangential_b
        P[KN.P_AKP], P[KN.P_AKV], P[KN.P_HSTAR] = c.approach_kp, c.approach_kv, c.approach_h_star_m
        P[KN.P_KI], P[KN.P_FB], P[KN.P_IFLIM] = c.force_ki_1_s, c.force_b_n_s_m, core.if_limit
        P[KN.P_F], P[KN.P_TRAMP] = c.force_desired_n, c.force_ramp_time_s
        P[KN.P_CON], P[KN.P_COFF] = c.contact_on_n, c.contact_off_n
        P[KN.P_ONUS], P[KN.P_OFFUS], P[KN.P_STALEUS] = core.on_us, core.off_us, core.stale_us
        P[KN.P_NU3] = C.NU3_MODES.index(c.nu3_mode)
        P[KN.P_EPS], P[KN.P_KAPPA], P[KN.P_YAWKP] = c.nu3_eps, c.nu3_kappa_1_s, c.yaw_kp_1_s
        P[KN.P_CDAMP] = c.internal_damping_1_s
        P[KN.P_KDV] = core.mission.vehicle.drag_n_s_m
        P[KN.P_PKP], P[KN.P_PKD], P[KN.P_ATT] = (c.position_kp_1_s2, c.position_kd_1_s,
                                                 c.attitude_gain_1_s)
        P[KN.P_MAXRATE], P[KN.P_MAXTILT], P[KN.P_MAXNU] = (c.max_rate_rad_s, core.max_tilt,
                                                           c.max_nu_rad_s)
        P[KN.P_APPTO_US] = int(t.approach_timeout_s * 1e6)
        P[KN.P_APPTO_S] = t.approach_timeout_s
        P[KN.P_FDUR_US] = int(t.force_duration_s * 1e6)
        P[KN.P_RDUR_US] = int(t.retreat_duration_s * 1e6)
        P[KN.P_RDUR_S] = t.retreat_duration_s
        P[KN.P_RDIST] = t.retreat_distance_m
        P[KN.P_LANDTO_US] = int(t.land_timeout_s * 1e6)
        P[KN.P_TIP0:KN.P_TIP0 + 3] = t.start_tip_ned_m
        P[KN.P_PX4LOOP] = 1.0 if core.px4_loop else 0.0
        P[KN.P_RINV:KN.P_RINV + PM.N_CONSTANTS] = core.rinv_k
        P[KN.P_THRA] = core.thrust_a
        P[KN.P_SPREAD:KN.P_SPREAD + PM.N_SPREAD] = core.spread_g
        if self.lists:
            self.P, self.S, self.WP, self.OUT = (P.tolist(), [0.0] * KN.CS_SIZE, [],
                                                 [0.0] * KN.OUT_SIZE)
        else:
            self.P, self.S, self.OUT = P, np.zeros(KN.CS_SIZE), np.zeros(KN.OUT_SIZE)
            self.WP = np.zeros((max(KN.MAX_WAYPOINTS, len(t.trajectory_waypoints_q)), 2))
        self.owned = False             # True: CS holds the state, the attributes are stale
        self.dirty = False             # a step changed CS since the pack
        self.bails: dict[int, int] = {}  # reason code -> steps the supervisor acted in
        self.entry_t = self.sup_t = self.stash_t = _NAN      # this step's marks
        self.stash = (0.0, 0.0, 0.0, 0.0)
        if not self.lists:             # compile (first use; cached on disk) now
            KN.ctrl_step(self.S.copy(), P, self.WP, (0.0,) * KN.SAMPLE_SIZE, self.OUT)

    def values(self, a: int, n: int) -> list:
        """OUT[a:a + n] as Python floats (the numbers of a reason code)."""
        v = self.OUT[a:a + n]
        return v if self.lists else v.tolist()

    def _step_fn(self):
        fn = KN.ctrl_step
        return fn if self.compiled else getattr(fn, "py_func", fn)

    # ---------------------------------------------------------------- state transfer
    def pack(self, core) -> None:
        """The core's attributes -> CS."""
        S = self.S
        S[:] = [0.0] * KN.CS_SIZE
        S[KN.C_PHASE] = KN.PHASE_CODES[core.phase]
        S[KN.C_LAW] = KN.LAWS[core.law]
        S[KN.C_T_OK] = 0.0 if core.t_us is None else 1.0
        S[KN.C_T] = _f(core.t_us)
        S[KN.C_TPH] = core.t_phase_us
        S[KN.C_YAW0] = core.yaw0
        if core.hold_p is not None:
            S[KN.C_HOLDP_OK] = 1.0
            S[KN.C_HOLDP:KN.C_HOLDP + 3] = core.hold_p
        ref = core.ref
        if ref is not None:
            S[KN.C_REF_OK] = 1.0
            S[KN.C_REF_P0:KN.C_REF_P0 + 3] = ref.p0
            S[KN.C_REF_D:KN.C_REF_D + 3] = ref.d
            S[KN.C_REF_T0] = ref.t0_us
            S[KN.C_REF_DUR] = ref.dur_s
        S[KN.C_SETTLE] = core.settle_until_us
        if core.landed_since_us is not None:
            S[KN.C_LS_OK] = 1.0
            S[KN.C_LS] = core.landed_since_us
        for i, name in enumerate(KN.REQUESTS):
            S[KN.C_REQ + i] = _f(core.requested.get(name))
        S[KN.C_SATW] = 1.0 if core.sat_warned else 0.0
        if core.omega_d is not None:
            S[KN.C_OD_OK] = 1.0
            S[KN.C_OD:KN.C_OD + 3] = core.omega_d
        S[KN.C_WDP:KN.C_WDP + 3] = core.wdot_prev
        S[KN.C_IF] = core.I_f
        S[KN.C_RINV:KN.C_RINV + 6] = core.rinv_state
        if core.on_since is not None:
            S[KN.C_ON_OK] = 1.0
            S[KN.C_ON] = core.on_since
        if core.off_since is not None:
            S[KN.C_OFF_OK] = 1.0
            S[KN.C_OFF] = core.off_since
        S[KN.C_RAMPT0] = core.ramp_t0_us
        S[KN.C_STALEW] = 1.0 if core.stale_warned else 0.0
        S[KN.C_CONTACTED] = 1.0 if core.contacted else 0.0
        tr = core.traj
        if tr is not None:
            S[KN.C_TRAJ_OK] = 1.0
            S[KN.C_TRAJ_T0] = core.traj_t0_us
            S[KN.C_TRAJ_KIND] = tr.shape.kind
            S[KN.C_TQ0:KN.C_TQ0 + 2] = tr.q0
            S[KN.C_TA:KN.C_TA + 2] = tr.amplitude
            S[KN.C_TDUR], S[KN.C_TBLEND] = tr.duration_s, tr.blend_s
            S[KN.C_TLINE], S[KN.C_TOM], S[KN.C_TTAUEND] = tr.line_s, tr.omega, tr.tau_end
            S[KN.C_TNWP] = len(tr.waypoints)
            if self.lists:
                self.WP = list(tr.waypoints)
            else:
                self.WP[:] = 0.0
                for i, w in enumerate(tr.waypoints):
                    self.WP[i] = w
        S[KN.C_QHOLD:KN.C_QHOLD + 2] = core.q_hold
        hr = core.h_ref
        if hr is not None:
            S[KN.C_HREF_OK] = 1.0
            S[KN.C_HREF_P0] = hr.p0[0]
            S[KN.C_HREF_D] = hr.d[0]
            S[KN.C_HREF_T0] = hr.t0_us
            S[KN.C_HREF_DUR] = hr.dur_s
        S[KN.C_UNLOAD_FROM] = core.unload_from
        S[KN.C_UNLOAD_T0] = _f(core.unload_t0_us)
        S[KN.C_H0] = core.h0
        S[KN.C_HT0] = core.h_t0_us
        S[KN.C_FD], S[KN.C_FD0], S[KN.C_UHL] = core.f_d, core.f_d0, core.u_h_last
        if core.carry_from is not None:
            S[KN.C_CARRY_FROM_OK] = 1.0
            S[KN.C_CARRY_FROM] = core.carry_from
        S[KN.C_CARRY_U] = core.carry_u
        S[KN.C_CARRY_T0] = core.carry_t0_us
        S[KN.C_DONE] = 1.0 if core.done else 0.0
        S[KN.C_ENDKIND] = KN.END_KINDS[core.end_kind]
        if core.t_stream0_us is not None:
            S[KN.C_TS0_OK] = 1.0
            S[KN.C_TS0] = core.t_stream0_us
        S[KN.C_COLL] = 0.0 if core.collision is None else 1.0
        S[KN.C_ENTRY_T], S[KN.C_SUP_T], S[KN.C_STASH_T] = self.entry_t, self.sup_t, self.stash_t
        S[KN.C_STASH:KN.C_STASH + 4] = self.stash
        self.owned = True
        self.dirty = False

    def sync(self, core) -> None:
        """CS -> the attributes the kernel's step changes (before the supervisor acts)."""
        if not self.owned:
            return
        self.owned = False
        if not self.dirty:
            return                      # no step since the pack: nothing changed
        self.dirty = False
        v = self.S if self.lists else self.S.tolist()
        core.t_us = int(v[KN.C_T])
        core.yaw0 = v[KN.C_YAW0]
        core.hold_p = (v[KN.C_HOLDP], v[KN.C_HOLDP + 1], v[KN.C_HOLDP + 2]) \
            if v[KN.C_HOLDP_OK] else None
        core.landed_since_us = int(v[KN.C_LS]) if v[KN.C_LS_OK] else None
        if not v[KN.C_LAW]:
            core.law = None
        core.omega_d = (v[KN.C_OD], v[KN.C_OD + 1], v[KN.C_OD + 2]) if v[KN.C_OD_OK] else None
        core.wdot_prev = (v[KN.C_WDP], v[KN.C_WDP + 1], v[KN.C_WDP + 2])
        core.I_f = v[KN.C_IF]
        core.rinv_state = tuple(v[KN.C_RINV:KN.C_RINV + 6])
        core.on_since = int(v[KN.C_ON]) if v[KN.C_ON_OK] else None
        core.off_since = int(v[KN.C_OFF]) if v[KN.C_OFF_OK] else None
        core.stale_warned = bool(v[KN.C_STALEW])
        h0 = v[KN.C_H0]
        core.h0 = h0
        if h0 == h0:
            core.h_t0_us = int(v[KN.C_HT0])
        core.f_d = v[KN.C_FD]
        core.u_h_last = v[KN.C_UHL]
        if not v[KN.C_CARRY_FROM_OK]:
            core.carry_from = None
        core.carry_u = v[KN.C_CARRY_U]
        core.carry_t0_us = int(v[KN.C_CARRY_T0])
        if v[KN.C_HREF_OK] and core.h_ref is None:      # the retreat's h reference, made there
            core.h_ref = _MinJerk3.along((v[KN.C_HREF_P0], 0.0, 0.0), (v[KN.C_HREF_D], 0.0, 0.0),
                                         int(v[KN.C_HREF_T0]), v[KN.C_HREF_DUR])

    # ---------------------------------------------------------------- one step
    def collision(self, pending: bool) -> None:
        """A collision the plant reported since the pack (note_collision): into CS."""
        if self.owned:
            self.S[KN.C_COLL] = 1.0 if pending else 0.0

    @staticmethod
    def sample(s) -> tuple:
        """Sample s as the kernel's sample tuple (kernels.S_*)."""
        wt = s.wrench_time_us
        f, tq = s.force_frd_n, s.torque_frd_nm
        p, v, q, w = s.position_ned_m, s.velocity_ned_m_s, s.quaternion_wxyz, \
            s.body_rates_frd_rad_s
        return (float(s.t_us), float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]),
                float(v[2]), float(q[0]), float(q[1]), float(q[2]), float(q[3]), float(w[0]),
                float(w[1]), float(w[2]), 0.0 if wt is None else 1.0,
                0.0 if wt is None else float(wt), float(f[0]), float(f[1]), float(f[2]),
                float(tq[0]), float(tq[1]), float(tq[2]), 1.0 if s.armed else 0.0,
                float(KN.MODES.get(s.mode, 0)), 1.0 if s.landed else 0.0)

    def run(self, core, smp) -> int:
        """The kernel's step on sample tuple smp: 0 (CS and OUT updated) or a reason code (the
        attributes then in sync for the supervisor)."""
        if not self.owned:
            self.pack(core)
        code = self._step_fn()(self.S, self.P, self.WP, smp, self.OUT)
        if code:
            self.bails[code] = self.bails.get(code, 0) + 1
            self.sync(core)
        else:
            self.dirty = True
        return code

    def output(self, core, t_us: int, out=None):
        """The Output of the step the kernel finished (its numbers in OUT) into `out` (a new
        one if None: the fused loop's steps); it becomes core.last_out."""
        o = self.OUT if self.lists else self.OUT.tolist()
        rates = (o[KN.O_R0], o[KN.O_R1], o[KN.O_R2])
        if out is None:
            out = Output(rates, o[KN.O_TN])
        else:
            out.rates_sp_frd_rad_s, out.thrust_norm = rates, o[KN.O_TN]
        out.rates_intended_frd_rad_s = (o[KN.O_RI], o[KN.O_RI + 1], o[KN.O_RI + 2])
        nan = _NAN              # one NaN object (dict == compares it by identity)
        f_h, qd0, qd1 = o[KN.O_FH], o[KN.O_QD], o[KN.O_QD + 1]
        out.status = {
            "t_s": t_us * 1e-6,
            "phase": core.phase,
            "law": KN.LAW_NAMES[int(o[KN.O_LAW])],
            "force_desired_n": o[KN.O_FD],
            "force_normal_n": f_h if f_h == f_h else nan,
            "q_l_m": [o[KN.O_QL], o[KN.O_QL + 1]],
            "q_d_m": [qd0 if qd0 == qd0 else nan, qd1 if qd1 == qd1 else nan],
            "nu": [o[KN.O_NU], o[KN.O_NU + 1], o[KN.O_NU + 2]],
            "thrust_n": o[KN.O_LAM],
            "rates_sp_frd_rad_s": [rates[0], rates[1], rates[2]],
        }
        core.last_out = out
        return out
