"""The heading the controller plans for the push, shared by the controller (offboard.core) and
mission.feasibility: one formula for both (mission/ may not import offboard/). Angles rad, NED
world, FRD body; the heading psi is the yaw of R = Rz(psi) (level).

The go-to turns the vehicle to face the surface: the tool's horizontal axis (d1, d2) in body FRD
along the inward surface normal -n projected on the horizontal plane at the contact point. The
hybrid phases then hold that heading (nu3_mode = "yaw")."""

from __future__ import annotations

import math

from .surfaces import make_surface

MIN_HORIZONTAL = 0.05
"""Below this horizontal part |n_h| of the unit surface normal (a floor or a ceiling within
~3 deg of level), or this horizontal length of the tool offset (m; a tool straight down), no
heading faces the surface better than another: the start heading is kept."""


def wrap_pi(a: float) -> float:
    """a wrapped to [-pi, pi), rad."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def facing_yaw_rad(d_frd, n_ned, fallback_rad: float) -> float:
    """The heading psi (rad, wrapped) with Rz(psi) (d1, d2, 0) along -(n0, n1, 0): the tool's
    horizontal axis atan2(d2, d1) (body FRD) pointing into the surface whose outward unit normal
    is n (NED). psi = atan2(-n1, -n0) - atan2(d2, d1). fallback_rad (the start heading) when
    |n_h| < MIN_HORIZONTAL or |d_h| < MIN_HORIZONTAL m."""
    nh = math.hypot(n_ned[0], n_ned[1])
    dh = math.hypot(d_frd[0], d_frd[1])
    if nh < MIN_HORIZONTAL or dh < MIN_HORIZONTAL:
        return wrap_pi(fallback_rad)
    return wrap_pi(math.atan2(-n_ned[1], -n_ned[0]) - math.atan2(d_frd[1], d_frd[0]))


def planned_yaw_rad(mission, start_yaw_rad: float | None = None) -> float:
    """The heading the controller holds from the go-to on: facing_yaw_rad of the tool offset and
    the surface normal at the start tip's nearest surface point (where the approach makes
    contact). Without a go-to phase (the start pose is not planned) the start heading is kept.
    start_yaw_rad: the start heading (default [plant] start_yaw_rad; the controller passes the
    heading it measured)."""
    yaw0 = mission.plant.start_yaw_rad if start_yaw_rad is None else start_yaw_rad
    if "goto" not in mission.task.phases:
        return wrap_pi(yaw0)
    tip = mission.task.start_tip_ned_m
    _, n0, n1, n2 = make_surface(mission.surface).h_n(tip[0], tip[1], tip[2])
    return facing_yaw_rad(tuple(mission.tool.tip_offset_frd_m), (n0, n1, n2), yaw0)


MAX_CONTACT_OFFSET_RAD = math.radians(60.0)
"""`contact_facing_yaw_rad` turns the heading at most this far from facing the normal (a
friction angle atan(mu) of mu = 1.7; mu = 1 needs 45 deg)."""


def contact_facing_yaw_rad(d1: float, d2: float, f0: float, f1: float, n0: float, n1: float,
                           fallback_rad: float) -> float:
    """The heading that turns the tool's horizontal axis atan2(d2, d1) (body FRD) along the
    horizontal part of -f, f = (f0, f1, .) the force of the surface on the tip (NED, N: the
    normal force and the friction), so that the contact force has no moment about the body's
    vertical axis (d x R^T f about body z = |d_h| |f_h| sin of the angle between them): the
    friction moment mu f_d |d_h| that rotor drag cannot hold (issue 22) is not asked of the yaw.
    With no friction it is facing_yaw_rad. The turn from facing the normal n (NED, outward unit)
    is limited to +-MAX_CONTACT_OFFSET_RAD. fallback_rad (wrapped) where no heading faces the
    surface (|n_h| or |d_h| < MIN_HORIZONTAL, or no horizontal force). Scalar arguments: the
    controller's compiled step calls it, as does mission.feasibility."""
    nh = math.sqrt(n0 * n0 + n1 * n1)
    dh = math.sqrt(d1 * d1 + d2 * d2)
    fh = math.sqrt(f0 * f0 + f1 * f1)
    if nh < MIN_HORIZONTAL or dh < MIN_HORIZONTAL or fh < 1e-9:
        return wrap_pi(fallback_rad)
    tool = math.atan2(d2, d1)
    face = math.atan2(-n1, -n0)
    off = wrap_pi(math.atan2(-f1, -f0) - face)
    if off > MAX_CONTACT_OFFSET_RAD:
        off = MAX_CONTACT_OFFSET_RAD
    elif off < -MAX_CONTACT_OFFSET_RAD:
        off = -MAX_CONTACT_OFFSET_RAD
    return wrap_pi(face + off - tool)




HEADING_HELD, HEADING_NORMAL, HEADING_FORCE = 0, 1, 2
"""The push's heading (mission.feasibility.push_heading_mode decides, offboard.kernels flies it):
held at the planned one; facing the surface normal at the tip (a curved surface turns it);
along the contact force (the normal and the friction: no contact moment on yaw)."""
HEADING_MODE_NAMES = ("held", "facing the surface normal", "following the contact force")


def push_heading_rad(mode: int, d1: float, d2: float, f0: float, f1: float, n0: float,
                     n1: float, held_rad: float) -> float:
    """The push's heading in `mode` (HEADING_*): held_rad; facing_yaw_rad of the tool offset
    (d1, d2) and the surface normal (n0, n1) at the tip; contact_facing_yaw_rad of the force
    (f0, f1) of the surface on the tip (NED). held_rad is the fallback where no heading faces."""
    if mode == HEADING_FORCE:
        return contact_facing_yaw_rad(d1, d2, f0, f1, n0, n1, held_rad)
    if mode == HEADING_NORMAL:
        nh = math.sqrt(n0 * n0 + n1 * n1)
        dh = math.sqrt(d1 * d1 + d2 * d2)
        if nh < MIN_HORIZONTAL or dh < MIN_HORIZONTAL:
            return wrap_pi(held_rad)
        return wrap_pi(math.atan2(-n1, -n0) - math.atan2(d2, d1))
    return held_rad
