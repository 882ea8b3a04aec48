"""Latency compensation: the telemetry sample predicted forward to when its answer takes effect.

`LatencyEstimate` (tau from TIMESYNC, no clock offset: docs/DEVNOTES.md "Link faults and
latency") and `Predictor` (the model and what it leaves out: the same section,
docs/px4_control.md 4). Pure math, no I/O; tau = 0 on a perfect lockstep link.
"""

from __future__ import annotations

import math
from collections import deque

__all__ = ["Predictor", "LatencyEstimate", "flown_sample", "MAX_PREDICT_S"]

MAX_PREDICT_S = 0.25
"""A measured latency above this is not compensated (the prediction would be guesswork)."""


def flown_sample(s, predictor, latency, px4_loop: bool, period_us: int):
    """The sample the controller steps on (offboard.client; aerotool.inprocess.linkloop the same): `s`
    predicted to when its answer acts, PX4's rate loop taking a setpoint when it arrives (tau
    as measured) and the paper's at its control steps (tau in whole periods); `s` itself
    without compensation (`predictor` None), with no latency, or above MAX_PREDICT_S."""
    if predictor is None:
        return s
    tau_us = latency.tau_us if px4_loop else latency.steps * period_us
    if 0 < tau_us <= MAX_PREDICT_S * 1e6:
        return predictor.predict_us(s, tau_us)
    return s


def _quat_mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def _quat_exp_body(q, w, dt):
    """q (body FRD -> NED) after rotating with body rates w (rad/s) for dt (s)."""
    wx, wy, wz = w
    n = math.sqrt(wx * wx + wy * wy + wz * wz)
    a = 0.5 * n * dt
    if n < 1e-12:
        dq = (1.0, 0.5 * wx * dt, 0.5 * wy * dt, 0.5 * wz * dt)
    else:
        s = math.sin(a) / n
        dq = (math.cos(a), wx * s, wy * s, wz * s)
    r = _quat_mul(q, dq)
    k = 1.0 / math.sqrt(sum(v * v for v in r))
    return (r[0] * k, r[1] * k, r[2] * k, r[3] * k)


def _body_to_world(q, v):
    w, x, y, z = q
    vx, vy, vz = v
    # R(q) v, R row-major as offboard.control.quat_to_rot
    return ((1 - 2 * (y * y + z * z)) * vx + 2 * (x * y - w * z) * vy + 2 * (x * z + w * y) * vz,
            2 * (x * y + w * z) * vx + (1 - 2 * (x * x + z * z)) * vy + 2 * (y * z - w * x) * vz,
            2 * (x * z - w * y) * vx + 2 * (y * z + w * x) * vy + (1 - 2 * (x * x + y * y)) * vz)


class LatencyEstimate:
    """tau from TIMESYNC answers: the median of the last `window` (us), and the whole number of
    control periods it spans (the autopilot acts on setpoints at its control steps)."""

    def __init__(self, period_us: int, window: int = 9):
        self.period_us = int(period_us)
        self.samples: deque[int] = deque(maxlen=window)

    def add(self, tc1_ns: int, ts1_ns: int) -> bool:
        """One TIMESYNC answer; False (ignored) when it makes no sense (negative or > 1 s)."""
        tau_us = (int(tc1_ns) - int(ts1_ns)) // 1000
        if not 0 <= tau_us <= 1_000_000:
            return False
        self.samples.append(tau_us)
        return True

    @property
    def tau_us(self) -> int:
        if not self.samples:
            return 0
        s = sorted(self.samples)
        return s[len(s) // 2]

    @property
    def steps(self) -> int:
        return int(round(self.tau_us / self.period_us))


class Predictor:
    """The setpoints sent (by the stamp of the sample they answer, with the rate each aims at)
    and the forward model."""

    def __init__(self, mass_kg: float, g_m_s2: float, max_thrust_n: float, period_us: int,
                 history: int = 128, drag_n_s_m: float = 0.0):
        self.m = float(mass_kg)
        self.g = float(g_m_s2)
        self.lam_max = float(max_thrust_n)
        # [vehicle] drag_n_s_m: the linear drag -k v on the centre of mass (docs/drag.md);
        # the angular damping is not modelled (PX4's rate loop absorbs it, as the rate ramp
        # is the commanded one)
        self.c_1_s = float(drag_n_s_m) / self.m
        self.period_us = int(period_us)
        # (stamp_us, rates_frd_rad_s, thrust_norm, intended_rates_frd_rad_s)
        self.sent: deque = deque(maxlen=history)

    def record(self, stamp_us: int, rates_frd_rad_s, thrust_norm: float,
               intended_frd_rad_s=None) -> None:
        """The setpoint just sent in answer to the sample stamped stamp_us, with the rate it
        aims at by the end of its hold (None: the setpoint itself, the paper's rate contract;
        under PX4's rate loop the inversion's w + a T, offboard.px4_model.intended_rate)."""
        rates = tuple(rates_frd_rad_s)
        self.sent.append((int(stamp_us), rates, float(thrust_norm),
                          rates if intended_frd_rad_s is None else tuple(intended_frd_rad_s)))

    def _applied(self, stamp_us: int):
        """The newest setpoint answering a sample stamped <= stamp_us (what the autopilot holds
        at that point) and the stamp of the one after it (None: none sent yet), or None."""
        nxt = None
        for rec in reversed(self.sent):
            if rec[0] <= stamp_us:
                return rec, nxt
            nxt = rec[0]
        return None

    def predict(self, s, steps: int):
        """`s` predicted `steps` whole control periods ahead (`predict_us`)."""
        return self.predict_us(s, steps * self.period_us)

    def predict_us(self, s, tau_us: int):
        """`s` (an offboard.core.Sample) predicted tau_us ahead, to when its answer acts; `s`
        itself when there is nothing to predict (tau_us <= 0, landed, disarmed, no setpoint
        sent yet, or none known for part of the interval).

        The autopilot applies the answer to the sample stamped t_j from t_j + tau_us on (and
        holds it until the next one's turn), so time c in [t, t + tau_us] flies the newest one
        with t_j <= c - tau_us. While it acts, the body rate goes linearly from the rate at
        its start to the rate it aims at, reached at t_j + tau_us + T (the paper's rate ramp
        to its setpoint; through PX4's held setpoint, the inversion's intended rate), the
        attitude integrates the mean rate, the centre of mass the thrust along -z body,
        gravity and the measured environment force (body FRD, held constant) and the linear
        drag -k v (exactly: dv/dt = a - (k / m) v with a the segment's mean of the rest)."""
        if tau_us <= 0 or s.landed or not s.armed or not self.sent:
            return s
        T_us = self.period_us
        p = list(s.position_ned_m)
        v = list(s.velocity_ned_m_s)
        q = tuple(s.quaternion_wxyz)
        w = tuple(s.body_rates_frd_rad_s)
        f_body = s.force_frd_n if s.wrench_time_us is not None else (0.0, 0.0, 0.0)
        m, g, lam_max = self.m, self.g, self.lam_max
        t0 = s.t_us
        c = t0
        end = t0 + tau_us
        while c < end:
            got = self._applied(c - tau_us)
            if got is None:
                return s                        # nothing known about this stretch
            (st, _sp, thrust, aim), nxt = got
            seg_end = end if nxt is None else min(end, nxt + tau_us)
            if seg_end <= c:                    # (two answers to one stamp) the next one
                seg_end = min(end, c + T_us)
            reach_us = st + tau_us + T_us - c   # until the aimed rate is reached
            if 0 < reach_us < seg_end - c:
                seg_end = c + reach_us          # then held there
            h_us = seg_end - c
            h = h_us * 1e-6
            x = 1.0 if reach_us <= h_us else h_us / reach_us
            w1 = (w[0] + (aim[0] - w[0]) * x, w[1] + (aim[1] - w[1]) * x,
                  w[2] + (aim[2] - w[2]) * x)
            w_avg = ((w[0] + w1[0]) * 0.5, (w[1] + w1[1]) * 0.5, (w[2] + w1[2]) * 0.5)
            lam = thrust * lam_max
            a0 = self._accel(q, lam, f_body, m, g)
            q1 = _quat_exp_body(q, w_avg, h)
            a1 = self._accel(q1, lam, f_body, m, g)
            c_d = self.c_1_s
            if c_d > 0.0:
                e = math.exp(-c_d * h)
                for j in range(3):
                    a = 0.5 * (a0[j] + a1[j])
                    v_inf = a / c_d                         # the terminal velocity of a
                    p[j] += v_inf * h + (v[j] - v_inf) * (1.0 - e) / c_d
                    v[j] = v_inf + (v[j] - v_inf) * e
            else:
                for j in range(3):
                    a = 0.5 * (a0[j] + a1[j])
                    p[j] += v[j] * h + 0.5 * a * h * h
                    v[j] += a * h
            q, w = q1, w1
            c = seg_end
        return type(s)(
            t_us=end, position_ned_m=tuple(p), velocity_ned_m_s=tuple(v),
            quaternion_wxyz=q, body_rates_frd_rad_s=tuple(w), wrench_time_us=s.wrench_time_us,
            force_frd_n=s.force_frd_n, torque_frd_nm=s.torque_frd_nm, armed=s.armed,
            mode=s.mode, landed=s.landed)

    @staticmethod
    def _accel(q, lam, f_body, m, g):
        """Centre-of-mass acceleration, NED m/s^2: gravity, thrust lam (N) along -z body, the
        environment force on the tool f_body (body FRD, N)."""
        fx, fy, fz = _body_to_world(q, (f_body[0], f_body[1], f_body[2] - lam))
        return (fx / m, fy / m, g + fz / m)
