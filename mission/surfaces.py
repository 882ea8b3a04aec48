"""Work surfaces h(y) = 0 as signed distance functions (THEORY.md 2.4), shared by plant and offboard.

Convention (THEORY 2.1): h is a signed distance, |grad h| = 1, grad h = n points to the FREE side,
h > 0 in free space, h < 0 is penetration. Points y are world NED, metres.

`h_n(y0, y1, y2) -> (h_m, n0, n1, n2)` takes and returns plain floats: it sits in the plant's
per-step hot path (PERFORMANCE.md rule 1: no small-array numpy there).
"""

from __future__ import annotations

import math

from .model import Surface

__all__ = ["Plane", "Sphere", "Cylinder", "make_surface"]


class Plane:
    """h = n^T (y - p), n unit normal toward the free side."""

    kind = "plane"

    def __init__(self, point_ned_m, normal_ned):
        nx, ny, nz = (float(c) for c in normal_ned)
        s = math.sqrt(nx * nx + ny * ny + nz * nz)
        self.n = (nx / s, ny / s, nz / s)
        self.p = tuple(float(c) for c in point_ned_m)
        self.c = self.n[0] * self.p[0] + self.n[1] * self.p[1] + self.n[2] * self.p[2]

    def h_n(self, y0: float, y1: float, y2: float):
        n0, n1, n2 = self.n
        return n0 * y0 + n1 * y1 + n2 * y2 - self.c, n0, n1, n2


class Sphere:
    """h = |y - c| - r (outward normal)."""

    kind = "sphere"

    def __init__(self, center_ned_m, radius_m):
        self.center = tuple(float(c) for c in center_ned_m)
        self.r = float(radius_m)

    def h_n(self, y0: float, y1: float, y2: float):
        c0, c1, c2 = self.center
        p0, p1, p2 = y0 - c0, y1 - c1, y2 - c2
        rho = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
        if rho < 1e-12:  # the centre: any direction is a normal
            return -self.r, 0.0, 0.0, -1.0
        return rho - self.r, p0 / rho, p1 / rho, p2 / rho


class Cylinder:
    """Vertical cylinder (axis along e3 through (c1, c2)): h = |(y1-c1, y2-c2)| - r."""

    kind = "cylinder"

    def __init__(self, center_ned_m, radius_m):
        self.center = tuple(float(c) for c in center_ned_m)
        self.r = float(radius_m)

    def h_n(self, y0: float, y1: float, y2: float):
        p0, p1 = y0 - self.center[0], y1 - self.center[1]
        rho = math.sqrt(p0 * p0 + p1 * p1)
        if rho < 1e-12:
            return -self.r, 1.0, 0.0, 0.0
        return rho - self.r, p0 / rho, p1 / rho, 0.0


def make_surface(cfg: Surface):
    """The surface object for a mission's [surface] section."""
    if cfg.kind == "plane":
        return Plane(cfg.point_ned_m, cfg.normal_ned)
    if cfg.kind == "sphere":
        return Sphere(cfg.center_ned_m, cfg.radius_m)
    if cfg.kind == "cylinder":
        return Cylinder(cfg.center_ned_m, cfg.radius_m)
    raise ValueError(f"unknown surface kind {cfg.kind!r}")
