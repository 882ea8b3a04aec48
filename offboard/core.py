"""The offboard controller's pure core: `OffboardCore(mission).step(Sample) -> Output`.

No sockets, files or clock: every timer, ramp and integrator runs on the sample time stamps
(`Sample.t_us`, the plant's simulated time), so a lockstep run is reproducible. The MAVLink shell
(`offboard.client`) builds a `Sample` from ODOMETRY + TOOL_WRENCH + HEARTBEAT/EXTENDED_SYS_STATE,
sends `Output.rates_sp_frd_rad_s` / `thrust_norm` as SET_ATTITUDE_TARGET, turns `requests` into
COMMAND_LONGs and logs `events` and `status` (LOG.md /offboard/status).

Phases (status "phase"): preflight -> [takeoff] -> [goto] -> [approach] -> [force] -> [retreat]
-> hold -> [land] -> done; a failure anywhere -> abort. The [..] ones are those of `[task] phases`;
"hold" (HOLD_AFTER_HYBRID_S of free flight, to damp the internal dynamics) follows the last hybrid
phase.

- preflight: zero-thrust setpoints (free-flight position hold instead if the vehicle is already
  airborne); after 1 s of stream, request "offboard" and "arm" (re-sent every REQUEST_RETRY_S
  until reflected). The mission starts once armed and in OFFBOARD (give up after
  PREFLIGHT_TIMEOUT_S).
- takeoff / goto / hold: free-flight control of the centre of mass (`control.free_flight`):
  minimum-jerk position reference, level attitude at the start heading (the yaw when the mission
  started). goto puts the tool tip at start_tip_ned_m and settles for goto_duration_s.
- approach / force / retreat: the hybrid controller, THEORY 10: decomposition at the tip,
  tangential (13), normal (14) or (15), u_d (16) (+ the optional damping injection
  `[controller] internal_damping_1_s`, `control.internal_damping`; 0 = the paper's laws),
  decoding (17) in closed form, nu3 per nu3_mode (yaw: with the feed-forward of nu3_ref),
  omegadot_d = Sigma nudot, integrated to omega_d (initialised to the measured omega when the
  hybrid law starts). Rate contract with the plant (which ramps from the previous setpoint to the
  new one over one period T): send sp_k = omega_d(t_k) + omegadot_d,k T.
  * approach: (13) holds q0 = q_l(start tip), (14) drives h toward h* (approach_h_star_m) along
    a shaped reference (`approach_reference`): minimum-jerk from the current h to h*, then a slow
    creep into the surface until the switch, so the switch does not depend on an impact
    (k_p |h*| alone is below contact_on_n with the default gains). Abort without contact within
    approach_timeout_s.
  * the contact switch uses the FORCE SENSOR only: f_h = n . (R f_frd) (THEORY 3.4).
    (14) -> (15) when f_h > contact_on_n for contact_debounce_s; (15) -> (14) when
    f_h < contact_off_n for contact_off_debounce_s (the first sample at or past the debounce time
    switches). At each switch into (15): I_f = 0 and f_d ramps to force_desired_n over
    force_ramp_time_s along a minimum-jerk S-curve, starting from the f_h measured at the switch
    (clamped to [0, force_desired_n]) so that u_h is continuous across the switch; the ramp
    restarts at every re-contact, not only after the first (a step would excite the internal
    dynamics, THEORY item 9); |k_i I_f| <= force_integral_limit_n.
    A stale force stream (none yet, or the newest sample older than force_stale_s) is "no contact
    information": no switch into (15), friction compensation off, one warning per stale episode,
    and if it happens during (15) the law falls back to (14) at once (safest: (15) without force
    feedback would push blindly with the feed-forward -f_d, and its integral would wind up); the
    last (15) output is blended out over force_ramp_time_s on top of (14) (S-curve), because the
    surface is probably still pushing back and a step in u_h would kick the internal dynamics. A
    real contact loss (f_h < contact_off_n) switches without the blend: the surface force has
    already gone.
  * force: (13) with friction compensation from the measured f_l tracks
    q_d(t) = q_contact + trajectory offset (mission.trajectories), t from the first switch into
    (15), for force_duration_s.
  * retreat: if still pushing ((15)), first unload: f_d ramps down to 0 over force_ramp_time_s
    (the same S-curve);
    then (14) with a minimum-jerk reference from the current h to +retreat_distance_m over
    retreat_duration_s, holding the final q_d.
- land: request "land" (AUTO.LAND lands and disarms); "completed" once landed and disarmed;
  land_timeout_s -> aborted. Without a land phase the mission ends with a "hold" request.
- monitor (takeoff .. hold): |omega| > max_rate_rad_s, tilt > max_tilt_deg or
  |(nu1, nu2)| > max_nu_rad_s -> request "hold", abort with the reason.
- the autopilot leaving OFFBOARD (or disarming) on its own during the mission -> abort.

Status (LOG.md /offboard/status, exactly STATUS_FIELDS): law is "approach" | "force" in the
hybrid phases and None in free flight; force_normal_n is NaN (logged as null) when there is no
fresh force sample or outside the hybrid phases; q_d_m is NaN outside the hybrid phases;
force_desired_n is 0 unless (15) is in force; thrust_n is the lambda sent (clamped to
[0, max_thrust_n]).

After `done`, `step` keeps returning free-flight hold setpoints (honoured only in OFFBOARD).
A sample whose t_us is not newer than the last one gets the previous setpoint again, with no
requests or events, and changes no state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mission import surfaces as SF
from mission.model import G_M_S2, MissionError
from mission.surfaces import make_surface
from mission.trajectories import make_trajectory

from . import control as C
from . import kernels as KN
from . import px4_model as PM
from .rules import (APPROACH_TIME_FRACTION, DISARM_AFTER_LANDED_S, FREE_MAX_SPEED_M_S,
                    FREE_MAX_TILT_RAD, HOLD_AFTER_HYBRID_S, NU3_LIMIT_RAD_S, OMEGA_D_MAX_GAP_S,
                    POSE_TOLERANCE_M, PREFLIGHT_TIMEOUT_S, REQUEST_RETRY_S,
                    STREAM_BEFORE_REQUEST_S, TAKEOFF_SETTLE_TIMEOUT_S, approach_reference,
                    carry_blend, debounce, force_integral, force_ramp, minjerk_at, unload_f_d,
                    unload_progress)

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

    def at(self, t_us: int):
        return minjerk_at(self.p0, self.d, self.t0_us, self.dur_s, t_us)


def _move_duration(p0, p1) -> float:
    """Duration of a minimum-jerk move with peak speed FREE_MAX_SPEED_M_S (>= 2 s)."""
    dist = math.sqrt(sum((b - a) ** 2 for a, b in zip(p0, p1)))
    return max(2.0, 1.875 * dist / FREE_MAX_SPEED_M_S)


class OffboardCore:
    """The hybrid force/motion controller and its task phases. Pure; see the module doc.

    `accel` True: the steady steps (between the discrete events of a phase) run in the compiled
    step `offboard.kernels.ctrl_step` (numba), the others here; both are made of the same
    functions (offboard.control, the pure functions of this module, mission.surfaces,
    mission.trajectories), compiled there and interpreted here, so the outputs are the same
    numbers (tests/test_offboard_kernels.py). While the kernel runs, the attributes the steady
    step changes (t_us, omega_d, I_f, f_d, ...) are held in its arrays: call `sync()` before
    reading or changing them from outside. Default False (the reference alone)."""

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
        self._accel = None
        if accel and _supported(self):
            self._accel = CtrlAccel(self)

    @property
    def accelerated(self) -> bool:
        return self._accel is not None

    def set_period(self, T_s: float) -> None:
        """The control period T, s (the rate contract's T): the offboard sets the measured
        ODOMETRY interval here (offboard.period); default 1 / [plant] control_rate_hz."""
        self.T = float(T_s)
        self.T_us = int(round(1e6 * self.T))
        if self._accel is not None:          # the compiled step's copy (CtrlAccel's CP)
            self._accel.P[KN.P_T] = self.T

    def set_px4_parameters(self, mission) -> None:
        """The autopilot's PX4 rate-loop parameters (`mission` with the [px4] values read from
        it, offboard.client): the rate-loop inversion's constants and the thrust mapping from
        them, from the next step (the compiled step's copy too)."""
        self.rinv_k = PM.inversion_constants(mission)
        self.thrust_a = PM.thrust_mapping_factor(mission.px4.MPC_THR_HOVER,
                                                 self.m * self.g / self.lam_max)
        if self._accel is not None:
            self._accel.P[KN.P_RINV:KN.P_RINV + PM.N_CONSTANTS] = self.rinv_k
            self._accel.P[KN.P_THRA] = self.thrust_a

    def sync(self) -> None:
        """Bring the attributes up to date after compiled steps (see the class doc)."""
        if self._accel is not None:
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
        last = self.requested.get(name)
        if last is None or t_us - last >= int(REQUEST_RETRY_S * 1e6):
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
        """One control step for one telemetry sample."""
        acc = self._accel
        if acc is not None:
            if self.collision is None or self.done:
                out = acc.step(self, s)
                if out is not None:
                    return out          # a steady step, compiled; else the reference below
            else:
                self.sync()             # the abort below runs in the reference
        if self.t_us is not None and s.t_us <= self.t_us:
            lo = self.last_out
            return Output(lo.rates_sp_frd_rad_s, lo.thrust_norm, [], [], dict(lo.status),
                          lo.done, lo.outcome, lo.rates_intended_frd_rad_s)
        dt_us = 0 if self.t_us is None else s.t_us - self.t_us
        self.t_us = s.t_us
        out = Output((0.0, 0.0, 0.0), 0.0)
        if self.t_stream0_us is None:
            self.t_stream0_us = s.t_us
            c = self.c
            if c.nu3_mode == "stabilize" and c.nu3_eps <= 1.0:
                self._event(out, "warning", "nu3_eps",
                            f"nu3_eps = {c.nu3_eps:g} <= 1: the nu3-action (26) cannot rotate "
                            f"(nu1, nu2) into the safe half-plane (THEORY 8)")
        R = C.quat_to_rot(s.quaternion_wxyz)
        w = s.body_rates_frd_rad_s
        nu = C.omega_to_nu(self.d1, self.d3, self.alpha, w)
        self._nu = nu
        self._st = (None, 0.0, _NAN, None, None)   # law, f_d, f_h, q_l, q_d (hybrid sets it)
        self._intended = None                      # the inversion's aim (hybrid, PX4's loop)
        self._torque_n = (0.0, 0.0, 0.0)           # ... and the normalised torque it asks for

        if not self.done and self.collision is not None:
            self._abort(out, s, self.collision)
        if not self.done:
            self._supervise(out, s, R, w, nu)
        elif self.phase == "abort" and s.mode == "OFFBOARD" and s.armed:
            self._request(out, "hold", s.t_us)   # the abort's "hold" not reflected yet: re-send
        if self.done:
            rates, lam = self._free_hold(s, R)
        elif self.phase == "preflight":
            rates, lam = self._preflight(out, s, R)
        elif self.phase in _HYBRID:
            rates, lam = self._hybrid(out, s, R, w, nu, dt_us)
        else:
            rates, lam = self._free(out, s, R)
            if self.done:                 # finished inside (end of plan)
                rates, lam = self._free_hold(s, R)
        if self.law is None:
            self.omega_d = None

        if lam > self.lam_max:
            if not self.sat_warned and self.phase != "preflight":
                self.sat_warned = True
                self._event(out, "warning", "thrust_saturated",
                            f"t = {s.t_us * 1e-6:.3f} s: lambda = {lam:.2f} N > max_thrust_n = "
                            f"{self.lam_max:g} N (clamped)")
            lam = self.lam_max
        elif lam < 0.0:
            lam = 0.0
        out.rates_sp_frd_rad_s = rates
        out.rates_intended_frd_rad_s = rates if self._intended is None else self._intended
        out.thrust_norm = PM.thrust_norm_spread(lam, self.lam_max, self.thrust_a, self.spread_g,
                                                *self._torque_n) if self.px4_loop \
            else lam / self.lam_max
        out.done = self.done
        out.outcome = self.outcome
        law, f_d, f_h, q_l, q_d = self._st
        if q_l is None:
            y, _ = C.tip_state(s.position_ned_m, s.velocity_ned_m_s, R, w, self.d)
            q_l = self.surface.q_l(y)
        out.status = {
            "t_s": s.t_us * 1e-6,
            "phase": self.phase,
            "law": law,
            "force_desired_n": f_d if law == "force" else 0.0,
            "force_normal_n": f_h,
            "q_l_m": [q_l[0], q_l[1]],
            "q_d_m": [q_d[0], q_d[1]] if q_d is not None else [_NAN, _NAN],
            "nu": [nu[0], nu[1], nu[2]],
            "thrust_n": lam,
            "rates_sp_frd_rad_s": [rates[0], rates[1], rates[2]],
        }
        self.last_out = out
        return out

    # ---------------------------------------------------------------- supervision
    def _supervise(self, out, s, R, w, nu):
        """Mode loss and the internal-dynamics monitor (before the phase logic)."""
        ph = self.phase
        if ph in ("preflight", "land") or self.end_kind is not None:
            return
        if s.mode != "OFFBOARD":
            self._abort(out, s, f"mode lost: the autopilot left OFFBOARD for {s.mode or 'unknown'}")
            return
        if not s.armed:
            self._abort(out, s, "disarmed during the mission")
            return
        c = self.c
        wn = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
        if wn > c.max_rate_rad_s:
            self._abort(out, s, f"internal dynamics: |omega| = {wn:.2f} rad/s > max_rate_rad_s "
                                f"= {c.max_rate_rad_s:g} in {ph}"
                                + self._saturation_cause(s.t_us))
            return
        tilt = C.tilt_rad(R)
        if tilt > self.max_tilt:
            self._abort(out, s, f"internal dynamics: tilt = {math.degrees(tilt):.1f} deg > "
                                f"max_tilt_deg = {c.max_tilt_deg:g} in {ph}"
                                + self._saturation_cause(s.t_us))
            return
        n12 = math.sqrt(nu[0] * nu[0] + nu[1] * nu[1])
        if n12 > c.max_nu_rad_s:
            self._abort(out, s, f"internal dynamics: |(nu1, nu2)| = {n12:.2f} rad/s > "
                                f"max_nu_rad_s = {c.max_nu_rad_s:g} in {ph}"
                                + self._saturation_cause(s.t_us))

    # ---------------------------------------------------------------- pre-flight
    def _preflight(self, out, s, R):
        t = s.t_us
        if s.armed and s.mode == "OFFBOARD":
            self.yaw0 = C.euler_zyx(R)[0]
            self.hold_p = tuple(s.position_ned_m)
            self._event(out, "info", "start", f"mission started at t = {t * 1e-6:.3f} s "
                                              f"(armed, OFFBOARD)")
            self._next_phase(out, s, R)
            if self.done:
                return self._free_hold(s, R)
            if self.phase in _HYBRID:
                return self._hybrid(out, s, R, s.body_rates_frd_rad_s, self._nu, 0)
            return self._free(out, s, R)
        elapsed = t - self.t_stream0_us
        if elapsed >= int(STREAM_BEFORE_REQUEST_S * 1e6):
            if s.mode != "OFFBOARD":
                self._request(out, "offboard", t)
            if not s.armed:
                self._request(out, "arm", t)
        if elapsed > int(PREFLIGHT_TIMEOUT_S * 1e6):
            self._abort(out, s, f"not armed and in OFFBOARD within {PREFLIGHT_TIMEOUT_S:g} s "
                                f"(armed = {s.armed}, mode = {s.mode})")
            return self._free_hold(s, R)
        if s.landed:
            self.hold_p = None
            return (0.0, 0.0, 0.0), 0.0
        if self.hold_p is None:                  # airborne (start = hover): hold where we are
            self.hold_p = tuple(s.position_ned_m)
            self.yaw0 = C.euler_zyx(R)[0]
        return self._free_hold(s, R)

    # ---------------------------------------------------------------- phase sequencing
    def _next_phase(self, out, s, R, why=""):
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

    # ---------------------------------------------------------------- free-flight phases
    def _free_hold(self, s, R):
        p = self.hold_p if self.hold_p is not None else tuple(s.position_ned_m)
        c = self.c
        return C.free_flight(s.position_ned_m, s.velocity_ned_m_s, R, p, (0.0, 0.0, 0.0),
                             (0.0, 0.0, 0.0), self.yaw0, self.m, self.g, c.position_kp_1_s2,
                             c.position_kd_1_s, c.attitude_gain_1_s, FREE_MAX_TILT_RAD)

    def _free(self, out, s, R):
        t = s.t_us
        ph = self.phase
        if self.end_kind is not None:                # waiting for HOLD / disarm after the plan
            ok = (s.mode == "HOLD") if self.end_kind == "hold" else (not s.armed)
            if ok:
                self._finish(out, s)
            else:
                self._request(out, self.end_kind, t)
                if t - self.t_phase_us > int(10e6):
                    self._abort(out, s, f"{self.end_kind} not confirmed within 10 s")
            return self._free_hold(s, R)
        if ph == "land":
            if s.landed and not s.armed:
                self._finish(out, s)
                return self._free_hold(s, R)
            if s.mode != "LAND" and not s.landed:
                self._request(out, "land", t)
            if s.landed and s.armed:
                if self.landed_since_us is None:
                    self.landed_since_us = t
                elif t - self.landed_since_us >= int(DISARM_AFTER_LANDED_S * 1e6):
                    self._request(out, "disarm", t)
            else:
                self.landed_since_us = None
            if t - self.t_phase_us > int(self.task.land_timeout_s * 1e6):
                up = -s.position_ned_m[2] - self.mission.vehicle.landing_gear_height_m
                self._abort(out, s, f"landing did not finish within land_timeout_s = "
                                    f"{self.task.land_timeout_s:g} s (gear {up:.3f} m above the "
                                    f"ground, {'landed' if s.landed else 'not landed'}, "
                                    f"{'armed' if s.armed else 'disarmed'})")
            return self._free_hold(s, R)
        p_sp, v_sp, a_ff = self.ref.at(t)
        c = self.c
        rates, lam = C.free_flight(s.position_ned_m, s.velocity_ned_m_s, R, p_sp, v_sp, a_ff,
                                   self.yaw0, self.m, self.g, c.position_kp_1_s2,
                                   c.position_kd_1_s, c.attitude_gain_1_s, FREE_MAX_TILT_RAD)
        self.hold_p = p_sp
        ref_end = self.ref.t0_us + int(self.ref.dur_s * 1e6)
        if ph == "takeoff" and t >= ref_end:
            p, v = s.position_ned_m, s.velocity_ned_m_s
            err = math.sqrt(sum((a - b) ** 2 for a, b in zip(p, p_sp)))
            spd = math.sqrt(sum(a * a for a in v))
            if err < 0.15 and spd < 0.3:
                self._next_phase(out, s, R, "take-off altitude reached")
            elif t - ref_end > int(TAKEOFF_SETTLE_TIMEOUT_S * 1e6):
                self._event(out, "warning", "takeoff",
                            f"take-off not settled after {TAKEOFF_SETTLE_TIMEOUT_S:g} s "
                            f"(position error {err:.2f} m, speed {spd:.2f} m/s): going on")
                self._next_phase(out, s, R, f"take-off timed out {err:.3f} m short")
        elif ph == "goto" and t >= self.settle_until_us:
            y, _ = C.tip_state(s.position_ned_m, s.velocity_ned_m_s, R, s.body_rates_frd_rad_s,
                               self.d)
            goal = self.task.start_tip_ned_m
            err = math.sqrt(sum((a - b) ** 2 for a, b in zip(y, goal)))
            if err <= POSE_TOLERANCE_M:
                self._next_phase(out, s, R, f"start pose reached, tip {err:.3f} m off")
            else:
                self._event(out, "warning", "goto",
                            f"t = {t * 1e-6:.3f} s: the tool tip is {err:.3f} m from "
                            f"start_tip_ned_m after goto_duration_s: going on")
                self._next_phase(out, s, R, f"goto timed out {err:.3f} m short")
        elif ph == "hold" and t - self.t_phase_us >= int(HOLD_AFTER_HYBRID_S * 1e6):
            self._next_phase(out, s, R)
        if self.phase in _HYBRID and not self.done:  # entered the hybrid law in this step
            return self._hybrid(out, s, R, s.body_rates_frd_rad_s, self._nu, 0)
        return rates, lam

    # ---------------------------------------------------------------- hybrid phases
    def _hybrid(self, out, s, R, w, nu, dt_us):
        t = s.t_us
        c = self.c
        m = self.m
        ph = self.phase
        y, yd = C.tip_state(s.position_ned_m, s.velocity_ned_m_s, R, w, self.d)
        dec = self.surface.decompose(y, yd, m)

        # ---- force sensor: f_e = R f_frd (force on the tool), f_h = n . f_e, f_l = Delta_T^T f_e
        wt = s.wrench_time_us
        fresh = wt is not None and t - wt <= self.stale_us
        if fresh:
            f_h, f_l = C.force_components(R, s.force_frd_n, dec.n, dec.t1, dec.t2)
        else:
            f_h = _NAN
            f_l = (0.0, 0.0)

        # ---- the contact switch (force sensor only)
        if not fresh:
            self.on_since = self.off_since = None
            if not self.stale_warned:
                self.stale_warned = True
                age = "no force sample yet" if wt is None else \
                    f"newest force sample {(t - wt) * 1e-6:.3f} s old"
                self._event(out, "warning", "force_stale",
                            f"t = {t * 1e-6:.3f} s: no contact information ({age} > "
                            f"force_stale_s = {c.force_stale_s:g} s)"
                            + (": back to (14)" if self.law == "force" else ""))
            if self.law == "force":
                self._switch_to_approach(out, s, f_h, "force stream stale")
        else:
            self.stale_warned = False
            if self.law == "approach" and ph in ("approach", "force"):
                ok, since, fire = debounce(self.on_since is not None, self.on_since or 0,
                                           f_h > c.contact_on_n, t, self.on_us)
                self.on_since = since if ok else None
                if fire:
                    self._switch_to_force(out, s, R, f_h, dec)
            elif self.law == "force":
                ok, since, fire = debounce(self.off_since is not None, self.off_since or 0,
                                           f_h < c.contact_off_n, t, self.off_us)
                self.off_since = since if ok else None
                if fire:
                    self._switch_to_approach(out, s, f_h, "contact lost")
        ph = self.phase                          # a switch may have changed the phase
        if self.done or ph not in _HYBRID:
            return self._free(out, s, R) if not self.done else self._free_hold(s, R)

        # ---- phase timing
        if ph == "approach" and not self.contacted and \
                t - self.t_phase_us > int(self.task.approach_timeout_s * 1e6):
            self._abort(out, s, f"no contact within approach_timeout_s = "
                                f"{self.task.approach_timeout_s:g} s (h = {dec.h_m:.3f} m)")
            return self._free_hold(s, R)
        if ph == "force":
            if not self.contacted and t - self.t_phase_us > int(self.task.approach_timeout_s * 1e6):
                self._abort(out, s, f"no contact within approach_timeout_s = "
                                    f"{self.task.approach_timeout_s:g} s (h = {dec.h_m:.3f} m)")
                return self._free_hold(s, R)
            if self.contacted and t - self.traj_t0_us >= int(self.task.force_duration_s * 1e6):
                self._next_phase(out, s, R, "force phase complete")
                ph = self.phase
                if ph not in _HYBRID:
                    return self._free(out, s, R)

        # ---- references
        if self.traj is not None:
            q_d, qd_d, qdd_d = self.traj.at((t - self.traj_t0_us) * 1e-6)
        else:
            q_d, qd_d, qdd_d = self.q_hold, (0.0, 0.0), (0.0, 0.0)

        # ---- laws (13) and (14) / (15)
        u_l = C.tangential_u_l(dec, q_d, qd_d, qdd_d, f_l, m, c.tangential_k, c.tangential_b,
                               self.periodic)
        if ph == "retreat":
            u_h = self._retreat_u_h(out, s, R, dec, f_h, dt_us)
            if self.phase not in _HYBRID:        # retreat finished in this step
                return self._free(out, s, R)
        elif self.law == "force":
            u_h = self._force_u_h(s, dec, f_h, dt_us)
        else:
            if self.h0 != self.h0:               # (re)start of the approach reference
                self.h0 = dec.h_m
                self.h_t0_us = t
            h_r, hd_r, hdd_r = approach_reference(self.h0, c.approach_h_star_m,
                                                  (t - self.h_t0_us) * 1e-6, c.approach_kp,
                                                  c.contact_on_n, APPROACH_TIME_FRACTION *
                                                  self.task.approach_timeout_s)
            u_h = C.approach_u_h(dec, h_r, c.approach_kp, c.approach_kv, hd_r, hdd_r, m)
            u_h += self._carry(t, u_h)
        self.u_h_last = u_h
        u_d = C.compose_u(dec, u_l, u_h)

        # ---- (+ damping), decoding (17), nu3, Sigma
        wdot, lam = C.body_command(R, w, nu, u_d, C.NU3_MODES.index(c.nu3_mode), self.yaw0,
                                   self.d1, self.d3, self.alpha, m, self.g,
                                   c.internal_damping_1_s, c.nu3_kappa_1_s, c.yaw_kp_1_s,
                                   c.nu3_eps, NU3_LIMIT_RAD_S)

        # ---- omega_d integration (THEORY 9) and the rate contract
        od = self.omega_d
        restart = od is None or dt_us > int(OMEGA_D_MAX_GAP_S * 1e6)
        od = C.omega_d_next(od is not None, od, self.wdot_prev, w, dt_us,
                            int(OMEGA_D_MAX_GAP_S * 1e6))
        self.omega_d = od
        self.wdot_prev = wdot
        if self.px4_loop:                # (A1)-(A4): the setpoint PX4's PID turns into tau
            if restart:
                self.rinv_state = (0.0,) * 6
            tc = PM.contact_torque(*self.d, *s.force_frd_n, *s.torque_frd_nm) if fresh else \
                (0.0, 0.0, 0.0)
            r = PM.rate_inversion(self.rinv_k, *od, *wdot, *w, *tc, *self.rinv_state, self.T,
                                  dt_us * 1e-6)
            rates = (r[0], r[1], r[2])
            self.rinv_state = r[3:]
            self._intended = PM.intended_rate(self.rinv_k, *od, *wdot, *w, *r[6:9], self.T)
            self._torque_n = PM.wanted_torque_n(self.rinv_k, *od, *wdot, *w, *tc, *r[6:9])
        else:
            rates = C.rate_setpoint(od, wdot, self.T)
        self._st = (self.law, self.f_d, f_h, dec.q_l, q_d)
        return rates, lam

    def _switch_to_force(self, out, s, R, f_h, dec):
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
                    self._next_phase(out, s, R, "contact")
                else:
                    self._next_phase(out, s, R, "contact (no force phase)")
            if self.phase == "force":
                self.traj = make_trajectory(self.task, dec.q_l)
                self.traj_t0_us = s.t_us

    def _carry(self, t, u_h14):
        """After a stale-stream fallback: the last (15) output blended out over force_ramp_time_s
        (S-curve) on top of (14), so u_h is continuous while the surface still pushes back."""
        if self.carry_from is not None:          # first (14) step after the fallback
            self.carry_u = self.carry_from - u_h14
            self.carry_t0_us = t
            self.carry_from = None
        du, self.carry_u = carry_blend(self.carry_u, t, self.carry_t0_us,
                                       self.c.force_ramp_time_s)
        return du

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

    def _force_u_h(self, s, dec, f_h, dt_us):
        c = self.c
        self.f_d = force_ramp(s.t_us, self.ramp_t0_us, c.force_ramp_time_s, self.f_d0,
                              c.force_desired_n)
        return self._integrate_and_u15(dec, f_h, dt_us)

    def _integrate_and_u15(self, dec, f_h, dt_us):
        c = self.c
        self.I_f = force_integral(self.I_f, f_h, self.f_d, dt_us, self.if_limit)
        return C.force_u_h(dec, self.f_d, c.force_ki_1_s * self.I_f, c.force_b_n_s_m)

    def _retreat_u_h(self, out, s, R, dec, f_h, dt_us):
        """Unload (15) with f_d -> 0, then (14) on a minimum-jerk h_ref to +retreat_distance_m."""
        c = self.c
        t = s.t_us
        if self.law == "force":
            x = unload_progress(t, self.unload_t0_us if self.unload_t0_us is not None else 0,
                                c.force_ramp_time_s, self.unload_from)
            if x < 1.0:
                self.f_d = unload_f_d(x, self.unload_from)
                return self._integrate_and_u15(dec, f_h, dt_us)
            self.law = "approach"
            self.f_d = 0.0
            self._event(out, "info", "unloaded",
                        f"(15) -> (14) at t = {t * 1e-6:.3f} s: f_d ramped down to 0, retreating")
        if self.h_ref is None:
            self.h_ref = _MinJerk3((dec.h_m, 0.0, 0.0), (self.task.retreat_distance_m, 0.0, 0.0),
                                   t, self.task.retreat_duration_s)
        if t - self.h_ref.t0_us >= int(self.task.retreat_duration_s * 1e6):
            short = self.task.retreat_distance_m - dec.h_m
            if abs(short) <= POSE_TOLERANCE_M:
                self._next_phase(out, s, R, f"retreat complete, h = {dec.h_m:.3f} m")
            else:
                self._event(out, "warning", "retreat",
                            f"t = {t * 1e-6:.3f} s: h = {dec.h_m:.3f} m after retreat_duration_s "
                            f"(retreat_distance_m = {self.task.retreat_distance_m:g} m)")
                self._next_phase(out, s, R, f"retreat timed out {short:.3f} m short")
            return 0.0
        (h_r, _, _), (hd_r, _, _), (hdd_r, _, _) = self.h_ref.at(t)
        u_h = C.approach_u_h(dec, h_r, c.approach_kp, c.approach_kv, hd_r, hdd_r, self.m)
        return u_h + self._carry(t, u_h)


# ---------------------------------------------------------------------------------------------
# the compiled step's Python side: the state's view (offboard.kernels' layouts)

def _f(x) -> float:
    return _NAN if x is None else float(x)


def _supported(core) -> bool:
    """Whether the kernel can take this core's steady steps (the stock classes)."""
    return (isinstance(core, OffboardCore)
            and type(core.surface) in (SF.Plane, SF.Sphere, SF.Cylinder)
            and core.c.nu3_mode in C.NU3_MODES
            and len(core.task.trajectory_waypoints_q) <= KN.MAX_WAYPOINTS)


class CtrlAccel:
    """The compiled steady step for one OffboardCore (see the module doc)."""

    def __init__(self, core):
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
        P[KN.P_PKP], P[KN.P_PKD], P[KN.P_ATT] = c.position_kp_1_s2, c.position_kd_1_s, c.attitude_gain_1_s
        P[KN.P_MAXRATE], P[KN.P_MAXTILT], P[KN.P_MAXNU] = c.max_rate_rad_s, core.max_tilt, c.max_nu_rad_s
        P[KN.P_APPTO_US] = int(t.approach_timeout_s * 1e6)
        P[KN.P_APPTO_S] = t.approach_timeout_s
        P[KN.P_FDUR_US] = int(t.force_duration_s * 1e6)
        P[KN.P_RDUR_US] = int(t.retreat_duration_s * 1e6)
        P[KN.P_LANDTO_US] = int(t.land_timeout_s * 1e6)
        P[KN.P_PX4LOOP] = 1.0 if core.px4_loop else 0.0
        P[KN.P_RINV:KN.P_RINV + PM.N_CONSTANTS] = core.rinv_k
        P[KN.P_THRA] = core.thrust_a
        P[KN.P_SPREAD:KN.P_SPREAD + 6] = core.spread_g
        self.P = P
        self.S = np.zeros(KN.CS_SIZE)
        self.WP = np.zeros((KN.MAX_WAYPOINTS, 2))
        self.OUT = np.zeros(KN.OUT_SIZE)
        self.owned = False             # True: CS holds the state, the attributes are stale
        self.dirty = False             # a compiled step changed CS since the pack
        self.bails: dict[int, int] = {}  # reason code -> steps handed to the reference
        # compile (first use; cached on disk) now
        KN.ctrl_step(self.S.copy(), P, self.WP, (0.0,) * KN.SAMPLE_SIZE, self.OUT)

    # ---------------------------------------------------------------- state transfer
    def pack(self, core) -> None:
        """The core's attributes -> CS."""
        S = self.S
        S[:] = 0.0
        S[KN.C_PHASE] = KN.PHASES.get(core.phase, 0)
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
        S[KN.C_REQ_LAND] = _f(core.requested.get("land"))
        S[KN.C_REQ_DISARM] = _f(core.requested.get("disarm"))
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
        S[KN.C_CARRY_FROM_OK] = 0.0 if core.carry_from is None else 1.0
        S[KN.C_CARRY_U] = core.carry_u
        S[KN.C_CARRY_T0] = core.carry_t0_us
        S[KN.C_DONE] = 1.0 if core.done else 0.0
        S[KN.C_ENDKIND] = 0.0 if core.end_kind is None else 1.0
        self.owned = True

    def sync(self, core) -> None:
        """CS -> the core's attributes the steady step changes (before Python steps again)."""
        if not self.owned:
            return
        self.owned = False
        if not self.dirty:
            return                      # no compiled step since the pack: nothing changed
        self.dirty = False
        v = self.S.tolist()
        core.t_us = int(v[KN.C_T])
        if v[KN.C_HOLDP_OK]:
            core.hold_p = (v[KN.C_HOLDP], v[KN.C_HOLDP + 1], v[KN.C_HOLDP + 2])
        core.landed_since_us = int(v[KN.C_LS]) if v[KN.C_LS_OK] else None
        if not v[KN.C_LAW]:
            core.law = None
        core.omega_d = (v[KN.C_OD], v[KN.C_OD + 1], v[KN.C_OD + 2]) if v[KN.C_OD_OK] else None
        core.wdot_prev = (v[KN.C_WDP], v[KN.C_WDP + 1], v[KN.C_WDP + 2])
        core.I_f = v[KN.C_IF]
        core.rinv_state = tuple(float(x) for x in v[KN.C_RINV:KN.C_RINV + 6])
        core.on_since = int(v[KN.C_ON]) if v[KN.C_ON_OK] else None
        core.off_since = int(v[KN.C_OFF]) if v[KN.C_OFF_OK] else None
        core.stale_warned = bool(v[KN.C_STALEW])
        h0 = v[KN.C_H0]
        core.h0 = h0
        if h0 == h0:
            core.h_t0_us = int(v[KN.C_HT0])
        core.f_d = v[KN.C_FD]
        core.u_h_last = v[KN.C_UHL]
        core.carry_u = v[KN.C_CARRY_U]

    # ---------------------------------------------------------------- one step
    def step(self, core, s):
        """The Output of a steady step for Sample s, or None (then the reference must run, and
        the attributes are in sync for it)."""
        if not self.owned:
            self.pack(core)
        wt = s.wrench_time_us
        f, tq = s.force_frd_n, s.torque_frd_nm
        p, v, q, w = s.position_ned_m, s.velocity_ned_m_s, s.quaternion_wxyz, \
            s.body_rates_frd_rad_s
        smp = (float(s.t_us), float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]),
               float(v[2]), float(q[0]), float(q[1]), float(q[2]), float(q[3]), float(w[0]),
               float(w[1]), float(w[2]), 0.0 if wt is None else 1.0,
               0.0 if wt is None else float(wt), float(f[0]), float(f[1]), float(f[2]),
               float(tq[0]), float(tq[1]), float(tq[2]), 1.0 if s.armed else 0.0,
               float(KN.MODES.get(s.mode, 0)), 1.0 if s.landed else 0.0)
        code = KN.ctrl_step(self.S, self.P, self.WP, smp, self.OUT)
        if code:
            self.bails[code] = self.bails.get(code, 0) + 1
            self.sync(core)
            return None
        self.dirty = True
        return self.output(core, s.t_us)

    def output(self, core, t_us: int):
        o = self.OUT.tolist()
        rates = (o[KN.O_R0], o[KN.O_R1], o[KN.O_R2])
        law = KN.LAW_NAMES[int(o[KN.O_LAW])]
        out = Output(rates, o[KN.O_TN])
        out.rates_intended_frd_rad_s = (o[KN.O_RI], o[KN.O_RI + 1], o[KN.O_RI + 2])
        nan = _NAN              # the reference's NaN object (dict == compares it by identity)
        f_h, qd0, qd1 = o[KN.O_FH], o[KN.O_QD], o[KN.O_QD + 1]
        out.status = {
            "t_s": t_us * 1e-6,
            "phase": core.phase,
            "law": law,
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
