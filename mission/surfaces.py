"""Work surfaces h(y) = 0 as signed distance functions, shared by plant and offboard.

Signed distance h (n = grad h toward the free side, y world NED m), the passive decomposition and
the local coordinates q_l: docs/THEORY.md 2.1-2.4 and 3.1. Plain floats (per-step
path, docs/PERFORMANCE.md rule 1); the API and tuple layouts: docs/DEVNOTES.md "mission/".
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .model import Surface

__all__ = ["Plane", "Sphere", "Cylinder", "Decomposition", "make_surface", "decompose_at", "q_l_at",
           "KIND_CODES"]


class Decomposition(NamedTuple):
    """The passive decomposition at one tool-tip state (THEORY 2.2-2.4, 3.1); plain floats."""
    h_m: float              # signed distance, m (> 0 free side)
    n: tuple                # [3] unit normal grad h toward the free side, NED (= Delta_perp)
    t1: tuple               # [3] first tangent column of Delta_T, NED
    t2: tuple               # [3] second tangent column of Delta_T, NED
    v_l: tuple              # [2] Delta_T^T ydot, m/s
    v_h: float              # n^T ydot = hdot, m/s
    q_l: tuple              # [2] local surface coordinates (units per surface kind)
    B: tuple                # 2x2 rows: v_l = B qdot_l
    Bdot: tuple             # 2x2 rows: dB/dt
    Q_l: tuple              # 2x2 rows: m Delta_T^T Deltadot_T (skew), kg/s
    Q_lh: tuple             # [2] m Delta_T^T ndot, kg/s
    Q_hl: tuple             # [2] (row) m n^T Deltadot_T = -Q_lh^T, kg/s


_I2 = ((1.0, 0.0), (0.0, 1.0))
_Z2 = ((0.0, 0.0), (0.0, 0.0))
_Z = (0.0, 0.0)
_TINY = 1e-12
_PAD8 = (0.0,) * 8


# ------------------------------------------------------------------ the decomposition, once
# Plain floats and tuples: these functions are also what offboard.kernels compiles (numba).
# g is the surface's `geometry()` (12 floats): plane (n, t1, t2, p), sphere / cylinder (centre,
# radius, zeros).

def plane_decompose(g, y, ydot, mass_kg: float) -> Decomposition:
    """Plane: h = n^T (y - p), q_l = Delta_T^T (y - p); constant frame (B = I, Q = 0)."""
    n, a, b = (g[0], g[1], g[2]), (g[3], g[4], g[5]), (g[6], g[7], g[8])
    y0, y1, y2 = y
    u0, u1, u2 = ydot
    p0, p1, p2 = y0 - g[9], y1 - g[10], y2 - g[11]
    return Decomposition(
        n[0] * p0 + n[1] * p1 + n[2] * p2, n, a, b,
        (a[0] * u0 + a[1] * u1 + a[2] * u2, b[0] * u0 + b[1] * u1 + b[2] * u2),
        n[0] * u0 + n[1] * u1 + n[2] * u2,
        (a[0] * p0 + a[1] * p1 + a[2] * p2, b[0] * p0 + b[1] * p1 + b[2] * p2),
        _I2, _Z2, _Z2, _Z, _Z)


def sphere_decompose(g, y, ydot, mass_kg: float) -> Decomposition:
    """Sphere: h = |y - c| - r, q_l = (polar angle from +e3, azimuth)."""
    p0, p1, p2 = y[0] - g[0], y[1] - g[1], y[2] - g[2]
    rxy = math.sqrt(p0 * p0 + p1 * p1)
    rho = math.sqrt(rxy * rxy + p2 * p2)
    if rho < _TINY:
        rho = _TINY
    vt = math.atan2(rxy, p2)
    vp = math.atan2(p1, p0)
    st, ct = rxy / rho, p2 / rho            # sin vt >= 0, cos vt
    if rxy > _TINY:
        sp, cp = p1 / rxy, p0 / rxy
    else:                                   # on the polar axis: vp = atan2(0, +-0)
        sp, cp = math.sin(vp), math.cos(vp)
    n = (st * cp, st * sp, ct)
    e_t = (ct * cp, ct * sp, -st)
    e_p = (-sp, cp, 0.0)
    u0, u1, u2 = ydot
    vl1 = e_t[0] * u0 + e_t[1] * u1 + e_t[2] * u2
    vl2 = e_p[0] * u0 + e_p[1] * u1
    vh = n[0] * u0 + n[1] * u1 + n[2] * u2
    sts = st if st > 1e-9 else 1e-9         # pole guard (B is singular there)
    vt_dot = vl1 / rho
    vp_dot = vl2 / (rho * sts)
    m = mass_kg
    ql = m * ct * vp_dot
    return Decomposition(
        rho - g[3], n, e_t, e_p, (vl1, vl2), vh, (vt, vp),
        ((rho, 0.0), (0.0, rho * st)),
        ((vh, 0.0), (0.0, vh * st + rho * ct * vt_dot)),
        ((0.0, -ql), (ql, 0.0)),
        (m * vt_dot, m * st * vp_dot),
        (-m * vt_dot, -m * st * vp_dot))


def cylinder_decompose(g, y, ydot, mass_kg: float) -> Decomposition:
    """Vertical cylinder: h = |(y1-c1, y2-c2)| - r, q_l = (azimuth, y3)."""
    p0, p1 = y[0] - g[0], y[1] - g[1]
    rho = math.sqrt(p0 * p0 + p1 * p1)
    if rho < _TINY:
        c, s, rho = 1.0, 0.0, _TINY
    else:
        c, s = p0 / rho, p1 / rho
    u0, u1, u2 = ydot
    vl1 = -s * u0 + c * u1
    vh = c * u0 + s * u1
    vp_dot = vl1 / rho
    m = mass_kg
    return Decomposition(
        rho - g[3], (c, s, 0.0), (-s, c, 0.0), (0.0, 0.0, 1.0), (vl1, u2), vh,
        (math.atan2(p1, p0), y[2]),
        ((rho, 0.0), (0.0, 1.0)), ((vh, 0.0), (0.0, 0.0)), _Z2,
        (m * vp_dot, 0.0), (-m * vp_dot, 0.0))


KIND_CODES = {"plane": 0, "sphere": 1, "cylinder": 2}
"""Surface kind -> the integer `decompose_at` / `q_l_at` dispatch on."""


def decompose_at(kind: int, g, y, ydot, mass_kg: float) -> Decomposition:
    """The decomposition of surface kind (KIND_CODES) with geometry g at tip y, ydot."""
    if kind == 0:
        return plane_decompose(g, y, ydot, mass_kg)
    if kind == 1:
        return sphere_decompose(g, y, ydot, mass_kg)
    return cylinder_decompose(g, y, ydot, mass_kg)


def q_l_at(kind: int, g, y):
    """The local coordinates q_l(y) of surface kind (KIND_CODES) with geometry g."""
    if kind == 0:
        p0, p1, p2 = y[0] - g[9], y[1] - g[10], y[2] - g[11]
        return (g[3] * p0 + g[4] * p1 + g[5] * p2, g[6] * p0 + g[7] * p1 + g[8] * p2)
    if kind == 1:
        p0, p1, p2 = y[0] - g[0], y[1] - g[1], y[2] - g[2]
        return (math.atan2(math.sqrt(p0 * p0 + p1 * p1), p2), math.atan2(p1, p0))
    return (math.atan2(y[1] - g[1], y[0] - g[0]), float(y[2]))


class Plane:
    """h = n^T (y - p), n unit normal toward the free side."""

    kind = "plane"
    code = 0                # KIND_CODES

    def __init__(self, point_ned_m, normal_ned):
        nx, ny, nz = (float(c) for c in normal_ned)
        s = math.sqrt(nx * nx + ny * ny + nz * nz)
        self.n = (nx / s, ny / s, nz / s)
        self.p = tuple(float(c) for c in point_ned_m)
        self.c = self.n[0] * self.p[0] + self.n[1] * self.p[1] + self.n[2] * self.p[2]
        # tangent basis (THEORY 2.4): t1 = (n x a)/|n x a|, a = e3 (or e1 when n is near vertical)
        n0, n1, n2 = self.n
        a = (1.0, 0.0, 0.0) if abs(n2) > 0.9 else (0.0, 0.0, 1.0)
        c0, c1, c2 = n1 * a[2] - n2 * a[1], n2 * a[0] - n0 * a[2], n0 * a[1] - n1 * a[0]
        s = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        self.t1 = (c0 / s, c1 / s, c2 / s)
        t0, t1_, t2_ = self.t1
        self.t2 = (n1 * t2_ - n2 * t1_, n2 * t0 - n0 * t2_, n0 * t1_ - n1 * t0)
        self._g = (*self.n, *self.t1, *self.t2, *self.p)

    def h_n(self, y0: float, y1: float, y2: float):
        n0, n1, n2 = self.n
        return n0 * y0 + n1 * y1 + n2 * y2 - self.c, n0, n1, n2

    def q_l(self, y):
        """Local coordinates Delta_T^T (y - p), m."""
        return q_l_at(0, self._g, y)

    def geometry(self):
        """The numbers of `decompose_at` / `q_l_at` (n, t1, t2, p: 12 floats)."""
        return self._g

    def decompose(self, y, ydot, mass_kg: float) -> Decomposition:
        """The decomposition at tip position y, velocity ydot (NED); mass_kg is m."""
        return plane_decompose(self._g, y, ydot, mass_kg)

    def frame(self, q):
        """(n, t1, t2) at local coordinates q (constant for a plane)."""
        return self.n, self.t1, self.t2

    def point(self, q, h_m: float = 0.0):
        """p + t1 q1 + t2 q2 + n h_m: the point of local coordinates q at height h_m, NED m."""
        a, b, n, p = self.t1, self.t2, self.n, self.p
        q0, q1 = q
        return tuple(p[i] + a[i] * q0 + b[i] * q1 + n[i] * h_m for i in range(3))


class Sphere:
    """h = |y - c| - r (outward normal)."""

    kind = "sphere"
    code = 1

    def __init__(self, center_ned_m, radius_m):
        self.center = tuple(float(c) for c in center_ned_m)
        self.r = float(radius_m)
        self._g = (*self.center, self.r) + _PAD8

    def h_n(self, y0: float, y1: float, y2: float):
        c0, c1, c2 = self.center
        p0, p1, p2 = y0 - c0, y1 - c1, y2 - c2
        rho = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
        if rho < 1e-12:  # the centre: any direction is a normal
            return -self.r, 0.0, 0.0, -1.0
        return rho - self.r, p0 / rho, p1 / rho, p2 / rho

    def q_l(self, y):
        """(polar angle from +e3, azimuth), rad."""
        return q_l_at(1, self._g, y)

    def geometry(self):
        """The numbers of `decompose_at` / `q_l_at`: centre, radius (12 floats, zero-padded)."""
        return self._g

    def decompose(self, y, ydot, mass_kg: float) -> Decomposition:
        """The decomposition at tip position y, velocity ydot (NED); mass_kg is m."""
        return sphere_decompose(self._g, y, ydot, mass_kg)

    def frame(self, q):
        """(n, e_vt, e_vp) at local coordinates q = (polar angle, azimuth)."""
        st, ct, sp, cp = math.sin(q[0]), math.cos(q[0]), math.sin(q[1]), math.cos(q[1])
        return (st * cp, st * sp, ct), (ct * cp, ct * sp, -st), (-sp, cp, 0.0)

    def point(self, q, h_m: float = 0.0):
        """c + (r + h_m) n(q): the point of local coordinates q at height h_m, NED m."""
        n, _, _ = self.frame(q)
        s = self.r + h_m
        c = self.center
        return (c[0] + s * n[0], c[1] + s * n[1], c[2] + s * n[2])


class Cylinder:
    """Vertical cylinder (axis along e3 through (c1, c2)): h = |(y1-c1, y2-c2)| - r."""

    kind = "cylinder"
    code = 2

    def __init__(self, center_ned_m, radius_m):
        self.center = tuple(float(c) for c in center_ned_m)
        self.r = float(radius_m)
        self._g = (*self.center, self.r) + _PAD8

    def h_n(self, y0: float, y1: float, y2: float):
        p0, p1 = y0 - self.center[0], y1 - self.center[1]
        rho = math.sqrt(p0 * p0 + p1 * p1)
        if rho < 1e-12:
            return -self.r, 1.0, 0.0, 0.0
        return rho - self.r, p0 / rho, p1 / rho, 0.0

    def q_l(self, y):
        """(azimuth atan2(p2, p1) rad, y3 m)."""
        return q_l_at(2, self._g, y)

    def geometry(self):
        """The numbers of `decompose_at` / `q_l_at`: centre, radius (12 floats, zero-padded)."""
        return self._g

    def decompose(self, y, ydot, mass_kg: float) -> Decomposition:
        """The decomposition at tip position y, velocity ydot (NED); mass_kg is m."""
        return cylinder_decompose(self._g, y, ydot, mass_kg)

    def frame(self, q):
        """(n, e_vp, e3) at local coordinates q = (azimuth, y3)."""
        c, s = math.cos(q[0]), math.sin(q[0])
        return (c, s, 0.0), (-s, c, 0.0), (0.0, 0.0, 1.0)

    def point(self, q, h_m: float = 0.0):
        """The point of local coordinates q = (azimuth, y3) at height h_m, NED m."""
        c, s = math.cos(q[0]), math.sin(q[0])
        k = self.r + h_m
        return (self.center[0] + k * c, self.center[1] + k * s, float(q[1]))


def make_surface(cfg: Surface):
    """The surface object for a mission's [surface] section."""
    if cfg.kind == "plane":
        return Plane(cfg.point_ned_m, cfg.normal_ned)
    if cfg.kind == "sphere":
        return Sphere(cfg.center_ned_m, cfg.radius_m)
    if cfg.kind == "cylinder":
        return Cylinder(cfg.center_ned_m, cfg.radius_m)
    raise ValueError(f"unknown surface kind {cfg.kind!r}")
