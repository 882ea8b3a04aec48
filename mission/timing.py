"""The offboard controller's phase timing, which mission.feasibility plans with: one source for
both (offboard.rules imports these; mission/ may not import offboard/). Times s, speeds m/s.
The phases: offboard.core's module doc; THEORY 3.3."""

from __future__ import annotations

import math

STREAM_BEFORE_REQUEST_S = 1.0
"""Setpoint stream length before requesting OFFBOARD / arming (PX4 needs >= 1 s), s."""
TAKEOFF_SETTLE_TIMEOUT_S = 5.0
"""Take-off proceeds after the reference ends + this even if not settled (with a warning), s."""
FREE_MAX_SPEED_M_S = 0.75
"""Peak speed of the free-flight minimum-jerk references (take-off, go-to), m/s."""
FREE_MAX_YAW_RATE_RAD_S = 0.5
"""Peak yaw rate of the free-flight minimum-jerk heading turn (the go-to's), rad/s."""
FREE_MAX_TILT_RAD = math.radians(30.0)
"""Tilt limit of the free-flight controller, rad."""
HOLD_AFTER_HYBRID_S = 2.0
"""Free-flight hold after the hybrid phases, before landing, s."""
DISARM_AFTER_LANDED_S = 3.0
"""In land: still armed this long after touching down -> request "disarm", s."""
APPROACH_SPEED_M_S = 0.15
"""Peak normal speed of the minimum-jerk approach reference, m/s."""
CREEP_SPEED_M_S = 0.05
"""After the approach reference has reached h*, it creeps on into the surface at this speed until
the contact switch, m/s (quasi-static contact: the force builds at about k_p times this)."""
APPROACH_TIME_FRACTION = 0.6
"""The minimum-jerk part of the approach lasts at most this fraction of approach_timeout_s (the
speed rises for far start points), leaving the rest for the creep."""


def move_duration_s(dist_m: float) -> float:
    """Duration of a minimum-jerk move of dist_m with peak speed FREE_MAX_SPEED_M_S (>= 2 s)."""
    return max(2.0, 1.875 * dist_m / FREE_MAX_SPEED_M_S)


def goto_duration_s(dist_m: float, turn_rad: float) -> float:
    """Duration of the go-to's minimum-jerk move of dist_m and heading turn turn_rad (one
    progress for both): the longer of move_duration_s and the turn at peak yaw rate
    FREE_MAX_YAW_RATE_RAD_S, s."""
    return max(move_duration_s(dist_m), 1.875 * abs(turn_rad) / FREE_MAX_YAW_RATE_RAD_S)


def approach_duration_s(dist_m: float, max_duration_s: float) -> float:
    """The approach's minimum-jerk time for dist_m > 0 at peak APPROACH_SPEED_M_S (>= 1 s, at most
    max_duration_s), s."""
    return max(1.0, min(1.875 * dist_m / APPROACH_SPEED_M_S, max_duration_s))
