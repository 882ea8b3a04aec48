"""The setpoint between a flight mode and PX4's multicopter position controller.

PX4's flight tasks (and offboard) publish `trajectory_setpoint`: position, velocity and
acceleration in local NED, each component NaN when not set, and a yaw / yaw rate, also NaN when not
set; `mc_pos_control` (PositionControl.cpp) turns it into an attitude and a collective thrust. The
plant's modes (Hold, Takeoff, Land, RTL, Mission, Offboard position/velocity/acceleration) speak to
the position controller the same way, through this one type.
"""

from __future__ import annotations

import math
from typing import NamedTuple

NAN = math.nan
_NAN3 = (NAN, NAN, NAN)

__all__ = ["TrajectorySetpoint", "NAN"]


class TrajectorySetpoint(NamedTuple):
    """PX4 `trajectory_setpoint`: local NED (m, m/s, m/s^2), yaw rad (NED heading), NaN = unset."""

    position_ned_m: tuple[float, float, float] = _NAN3
    velocity_ned_m_s: tuple[float, float, float] = _NAN3
    acceleration_ned_m_s2: tuple[float, float, float] = _NAN3
    yaw_rad: float = NAN
    yawspeed_rad_s: float = NAN

    @classmethod
    def hold(cls, position_ned_m, yaw_rad: float) -> "TrajectorySetpoint":
        """Stay at a point: position set, velocity and acceleration zero (feed-forward)."""
        p = tuple(float(x) for x in position_ned_m)
        return cls(p, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), float(yaw_rad), NAN)
