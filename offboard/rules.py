"""The offboard controller's pure rules: its timing constants, the minimum-jerk references, the
approach reference, the force ramp / integral and (13)'s integral with anti-windup, the unloading,
the carry-over blend and the contact switch's debounce.

Plain functions in the style numba compiles unchanged: `offboard.core` (the supervisor) and
`offboard.kernels` (the step) both use them, from here, so the module graph is a DAG
(tests/test_imports.py). The phases they serve: offboard.core's module doc; THEORY 3.3, 9, 10.
Times in integer microseconds (held in floats), forces N, lengths m.
"""

from __future__ import annotations

import math

from aerotool.mission.timing import (APPROACH_SPEED_M_S, APPROACH_TIME_FRACTION,  # noqa: F401
                            CREEP_SPEED_M_S, DISARM_AFTER_LANDED_S, FREE_MAX_SPEED_M_S,
                            FREE_MAX_TILT_RAD,
                            HOLD_AFTER_HYBRID_S, STREAM_BEFORE_REQUEST_S,
                            TAKEOFF_SETTLE_TIMEOUT_S, approach_duration_s)

REQUEST_RETRY_S = 1.0
"""A request not yet reflected in the samples is sent again after this much sample time, s."""
PREFLIGHT_TIMEOUT_S = 20.0
"""Give up when not armed and in OFFBOARD this long after the stream started, s."""
NU3_LIMIT_RAD_S = 3.0
"""Clamp of the nu3 reference in nu3_mode = yaw, rad/s."""
SMOOTH_RAMP = True
"""f_d follows a minimum-jerk S-curve over force_ramp_time_s (zero rate at both ends) instead of a
straight line: a ramp whose rate jumps still kicks the undamped internal dynamics."""
OMEGA_D_MAX_GAP_S = 0.05
"""omega_d integrates the commanded angular acceleration over the real time between samples (THEORY
9), also across lost samples: a setpoint the autopilot missed is caught up by the next one. With
h capped at one period instead, each lost sample dropped u T from omega_d for good (open-loop
integrator), and 20 % sample loss raised the tangential RMS error from 2.7 to 8.6 mm in-process
(tests/offboard/test_offboard_core.py). A gap longer than this restarts omega_d from the measured rate, s."""
POSE_TOLERANCE_M = 0.05
"""A phase that ends on its timer (goto's settle time, the retreat's duration) says it reached its
target only within this; otherwise "timed out <x> m short", with a warning event, m."""
END_CONFIRM_TIMEOUT_S = 10.0
"""After the plan: the autopilot must reflect the final "hold" / "disarm" within this, s."""
REQUEST_RETRY_US = float(int(REQUEST_RETRY_S * 1e6))


def request_due(last_us: float, t_us: float) -> bool:
    """Whether a request last sent at last_us (NaN: never) goes out (again) at t_us."""
    return last_us != last_us or t_us - last_us >= REQUEST_RETRY_US


def distance_m(a, b) -> float:
    """|a - b| of two 3-vectors, m (the phase-end checks)."""
    e0, e1, e2 = a[0] - b[0], a[1] - b[1], a[2] - b[2]
    return math.sqrt(0.0 + e0 * e0 + e1 * e1 + e2 * e2)



def s_curve(x: float) -> float:
    """The minimum-jerk S-curve 10x^3 - 15x^4 + 6x^5 (x in [0, 1])."""
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def minjerk_progress(t_us: float, t0_us: float, dur_s: float):
    """(s, ds/dt 1/s, d2s/dt2 1/s^2) of a minimum-jerk move starting at t0_us over dur_s (rest
    outside [0, 1])."""
    x = (t_us - t0_us) * 1e-6 / dur_s
    if x <= 0.0:
        return 0.0, 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0, 0.0
    return (x * x * x * (10.0 + x * (-15.0 + 6.0 * x)),
            30.0 * x * x * (1.0 - x) * (1.0 - x) / dur_s,
            60.0 * x * (1.0 + x * (-3.0 + 2.0 * x)) / (dur_s * dur_s))


def minjerk_at(p0, d, t0_us: float, dur_s: float, t_us: float):
    """(p, v, a) at t_us of the minimum-jerk straight line p0 -> p0 + d starting at t0_us over
    dur_s (3-tuples: m, m/s, m/s^2)."""
    s, ds, dds = minjerk_progress(t_us, t0_us, dur_s)
    return ((p0[0] + d[0] * s, p0[1] + d[1] * s, p0[2] + d[2] * s),
            (d[0] * ds, d[1] * ds, d[2] * ds), (d[0] * dds, d[1] * dds, d[2] * dds))


def debounce(active: bool, since_us: float, condition: bool, t_us: float, hold_us: float):
    """The contact switch's debounce: (active, since_us, fire). The condition holding since
    since_us (started now if not active) fires at the first sample at or past hold_us; a sample
    without it resets (active False)."""
    if not condition:
        return False, since_us, False
    if not active:
        since_us = t_us
    return True, since_us, t_us - since_us >= hold_us


def force_ramp(t_us: float, t0_us: float, ramp_s: float, f_from_n: float, f_to_n: float):
    """f_d on the ramp from f_from_n (at t0_us) to f_to_n over ramp_s (S-curve if SMOOTH_RAMP), N."""
    x = 1.0 if ramp_s <= 0.0 else min(1.0, (t_us - t0_us) * 1e-6 / ramp_s)
    if SMOOTH_RAMP:
        x = s_curve(x)
    return f_from_n + (f_to_n - f_from_n) * x


def unload_progress(t_us: float, t0_us: float, ramp_s: float, unload_from_n: float) -> float:
    """The retreat's unloading: time fraction x of the ramp down from unload_from_n (>= 1: done)."""
    if ramp_s <= 0.0 or unload_from_n <= 0.0:
        return 1.0
    return (t_us - t0_us) * 1e-6 / ramp_s


def unload_f_d(x: float, unload_from_n: float) -> float:
    """f_d at fraction x < 1 of the unloading ramp, N."""
    if SMOOTH_RAMP:
        x = s_curve(x)
    return unload_from_n * (1.0 - x)


def force_integral(I_f: float, f_h: float, f_d: float, dt_us: float, limit: float) -> float:
    """I_f + (f_h - f_d) dt with anti-windup |I_f| <= limit (no update without a force: f_h NaN),
    N s."""
    if dt_us > 0 and f_h == f_h:
        I_f += (f_h - f_d) * dt_us * 1e-6
        if I_f > limit:
            I_f = limit
        elif I_f < -limit:
            I_f = -limit
    return I_f


def tangential_integral(I_q: float, e: float, dt_us: float, limit: float) -> float:
    """I_q + e dt of one surface coordinate (its error e = q_l - q_d, m or rad) with anti-windup
    |I_q| <= limit (no update for dt <= 0 or a NaN error), unit of q times s: the integral of (13)
    (`[controller] tangential_ki`)."""
    if dt_us > 0 and e == e:
        I_q += e * dt_us * 1e-6
        if I_q > limit:
            I_q = limit
        elif I_q < -limit:
            I_q = -limit
    return I_q


def carry_blend(carry_u: float, t_us: float, t0_us: float, ramp_s: float):
    """After a stale-stream fallback: (the blended-out part of the last (15) output now N, the
    carry amplitude left: 0 once the blend is over)."""
    if carry_u == 0.0:
        return 0.0, carry_u
    x = 1.0 if ramp_s <= 0.0 else (t_us - t0_us) * 1e-6 / ramp_s
    if x >= 1.0:
        return 0.0, 0.0
    return carry_u * (1.0 - s_curve(x)), carry_u


CREEP_FORCE_FACTOR = 4.0
"""The creep stops at h* - CREEP_FORCE_FACTOR * contact_on_n / k_p (about that many times the
switch threshold of contact force); the approach timeout then aborts."""


def approach_reference(h0_m: float, h_star_m: float, t_s: float, kp: float, contact_on_n: float,
                       max_duration_s: float = math.inf):
    """The normal reference of (14) in the approach: (h_ref, hdot_ref, hddot_ref), m, m/s, m/s^2.

    A minimum-jerk move from h0 (the tip height when the approach started) to h* with peak speed
    APPROACH_SPEED_M_S (so the tip touches the surface slowly; but lasting at most max_duration_s,
    the core passes APPROACH_TIME_FRACTION of approach_timeout_s), then a creep into the surface at
    CREEP_SPEED_M_S, down to h* - CREEP_FORCE_FACTOR * contact_on_n / k_p. With a stiff surface the
    creep builds the contact force quasi-statically (about k_p CREEP_SPEED per second), so the
    contact switch does not depend on an impact transient: the paper's constant h* alone gives
    only k_p |h*| of force (THEORY 3.3), which the default gains put below contact_on_n.
    """
    dist = h0_m - h_star_m
    if dist <= 0.0:                              # already at/below h*: creep from where we are
        t_a, dist = 0.0, 0.0
        h_star_m = h0_m
    else:
        t_a = approach_duration_s(dist, max_duration_s)
    if t_s < t_a:
        x = t_s / t_a
        s = x * x * x * (10.0 + x * (-15.0 + 6.0 * x))
        ds = 30.0 * x * x * (1.0 - x) * (1.0 - x) / t_a
        dds = 60.0 * x * (1.0 + x * (-3.0 + 2.0 * x)) / (t_a * t_a)
        return h0_m - dist * s, -dist * ds, -dist * dds
    h_floor = h_star_m - CREEP_FORCE_FACTOR * contact_on_n / kp
    h = h_star_m - CREEP_SPEED_M_S * (t_s - t_a)
    if h <= h_floor:
        return h_floor, 0.0, 0.0
    return h, -CREEP_SPEED_M_S, 0.0
