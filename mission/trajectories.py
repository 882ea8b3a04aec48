"""Desired tool-tip trajectories q_d(t) on the surface, in local surface coordinates (THEORY 3.2).

`make_trajectory` builds `[task] trajectory` (hold, line, sine, circle, waypoints) as smooth
offsets from the contact point; `Trajectory.at(t_s) -> (q, qdot, qddot)` in plain floats.
The shapes, their blending and units: docs/DEVNOTES.md "mission/". Pure: no I/O, no clock.
"""

from __future__ import annotations

import math
from typing import NamedTuple

__all__ = ["Trajectory", "Shape", "shape_at", "make_trajectory", "DEFAULT_BLEND_S", "KINDS"]

DEFAULT_BLEND_S = 1.0
"""Start/stop blend time of sine and circle (time-warp ramp), s (capped at half the duration)."""

KINDS = ("hold", "line", "sine", "circle", "waypoints")


def _mj(x: float):
    """Minimum-jerk s(x) = 10x^3 - 15x^4 + 6x^5 on [0, 1] with ds/dx, d2s/dx2 (clamped outside)."""
    if x <= 0.0:
        return 0.0, 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0, 0.0
    x2 = x * x
    return (x2 * x * (10.0 + x * (-15.0 + 6.0 * x)),
            30.0 * x2 * (1.0 - x) * (1.0 - x),
            60.0 * x * (1.0 + x * (-3.0 + 2.0 * x)))


def _mj_int(x: float) -> float:
    """Integral of s from 0 to x, x in [0, 1]: 2.5x^4 - 3x^5 + x^6."""
    x4 = x * x * x * x
    return x4 * (2.5 + x * (-3.0 + x))


class Shape(NamedTuple):
    """The numbers of one trajectory (a record numba compiles; `Trajectory.shape`)."""
    kind: int               # index into KINDS
    q0: tuple               # [2] start point, surface coordinates
    amplitude: tuple        # [2]
    duration_s: float
    blend_s: float          # time-warp ramp of sine / circle, s
    line_s: float           # line: min(period, duration), s
    omega: float            # 2 pi / period, rad/s
    tau_end: float          # total warped time, s


def _warp(duration_s: float, blend_s: float, tau_end: float, t: float):
    """(tau, tau', tau'') of the warped time (sine, circle)."""
    D, tb = duration_s, blend_s
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t >= D:
        return tau_end, 0.0, 0.0
    if tb <= 0.0:
        return t, 1.0, 0.0
    if t < tb:
        x = t / tb
        s, ds, _ = _mj(x)
        return tb * _mj_int(x), s, ds / tb
    if t > D - tb:
        x = (D - t) / tb
        s, ds, _ = _mj(x)
        return tau_end - tb * _mj_int(x), s, -ds / tb
    return t - 0.5 * tb, 1.0, 0.0


def shape_at(sh: Shape, waypoints, n_waypoints: int, t_s: float):
    """(q_d, qdot_d, qddot_d) of the trajectory `sh` at t_s since the start of the phase, each a
    2-tuple. waypoints: rows (offset0, offset1), the first n_waypoints used (tuples or an array).
    Compiled by offboard.kernels: plain floats and tuples only."""
    q0a, q0b = sh.q0
    kind = sh.kind
    if kind == 0:                                   # hold
        return (q0a, q0b), (0.0, 0.0), (0.0, 0.0)
    if kind == 1:                                   # line
        s, ds, dds = _mj(t_s / sh.line_s)
        L = sh.line_s
        A0, A1 = sh.amplitude
        return ((q0a + A0 * s, q0b + A1 * s), (A0 * ds / L, A1 * ds / L),
                (A0 * dds / (L * L), A1 * dds / (L * L)))
    if kind == 4:                                   # waypoints
        N = n_waypoints
        seg = sh.duration_s / N
        if t_s <= 0.0:
            return (q0a, q0b), (0.0, 0.0), (0.0, 0.0)
        i = min(int(t_s / seg), N - 1)
        if i > 0:
            a0, a1 = waypoints[i - 1][0], waypoints[i - 1][1]
        else:
            a0, a1 = 0.0, 0.0
        b0, b1 = waypoints[i][0], waypoints[i][1]
        s, ds, dds = _mj((t_s - i * seg) / seg)
        d0, d1 = b0 - a0, b1 - a1
        return ((q0a + a0 + d0 * s, q0b + a1 + d1 * s),
                (d0 * ds / seg, d1 * ds / seg),
                (d0 * dds / (seg * seg), d1 * dds / (seg * seg)))
    # sine, circle: f(tau) with tau warped; q' = f'(tau) tau', q'' = f''(tau) tau'^2 + f' tau''
    tau, w1, w2 = _warp(sh.duration_s, sh.blend_s, sh.tau_end, t_s)
    om = sh.omega
    sn, cs = math.sin(om * tau), math.cos(om * tau)
    if kind == 2:                                   # sine
        A0, A1 = sh.amplitude
        f0, f1 = A0 * sn, A1 * sn
        g0, g1 = A0 * om * cs, A1 * om * cs                     # df/dtau
        h0, h1 = -A0 * om * om * sn, -A1 * om * om * sn         # d2f/dtau2
    else:                                           # circle
        r = sh.amplitude[0]
        f0, f1 = r * (cs - 1.0), r * sn
        g0, g1 = -r * om * sn, r * om * cs
        h0, h1 = -r * om * om * cs, -r * om * om * sn
    return ((q0a + f0, q0b + f1), (g0 * w1, g1 * w1),
            (h0 * w1 * w1 + g0 * w2, h1 * w1 * w1 + g1 * w2))


class Trajectory:
    """q_d(t) = q0 + offset(t), t = 0 at the start of the force phase (s)."""

    def __init__(self, kind: str, q0, amplitude_q=(0.0, 0.0), period_s: float = 1.0,
                 waypoints_q=(), duration_s: float = 1.0, blend_s: float = DEFAULT_BLEND_S):
        if kind not in KINDS:
            raise ValueError(f"unknown trajectory kind {kind!r}")
        if duration_s <= 0.0 or period_s <= 0.0:
            raise ValueError("trajectory duration and period must be > 0")
        if kind == "waypoints" and not waypoints_q:
            raise ValueError("waypoints trajectory needs at least one waypoint")
        self.kind = kind
        self.q0 = (float(q0[0]), float(q0[1]))
        self.amplitude = (float(amplitude_q[0]), float(amplitude_q[1]))
        self.period_s = float(period_s)
        self.duration_s = float(duration_s)
        self.waypoints = tuple((float(w[0]), float(w[1])) for w in waypoints_q)
        self.blend_s = max(0.0, min(float(blend_s), 0.5 * self.duration_s))
        self.line_s = min(self.period_s, self.duration_s)
        self.omega = 2.0 * math.pi / self.period_s
        tb = self.blend_s
        self.tau_end = self.duration_s - tb        # total warped time (each blend loses tb / 2)
        self.shape = Shape(KINDS.index(kind), self.q0, self.amplitude, self.duration_s,
                           self.blend_s, self.line_s, self.omega, self.tau_end)

    def _warp(self, t: float):
        """(tau, tau', tau'') of the warped time."""
        return _warp(self.duration_s, self.blend_s, self.tau_end, t)

    def at(self, t_s: float):
        """(q_d, qdot_d, qddot_d) at time t_s since the start of the phase, each a 2-tuple."""
        return shape_at(self.shape, self.waypoints, len(self.waypoints), t_s)

    def final(self):
        """The point where the trajectory comes to rest (t >= duration)."""
        return self.at(self.duration_s + 1.0)[0]


def make_trajectory(task, q0, duration_s: float | None = None,
                    blend_s: float = DEFAULT_BLEND_S) -> Trajectory:
    """The `[task]` trajectory from q0 over the force phase (default duration: force_duration_s)."""
    return Trajectory(task.trajectory, q0, task.trajectory_amplitude_q, task.trajectory_period_s,
                      task.trajectory_waypoints_q,
                      task.force_duration_s if duration_s is None else duration_s, blend_s)
