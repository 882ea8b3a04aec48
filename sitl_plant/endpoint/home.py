"""The plant's home position: commander's HomePosition (HomePosition.cpp) as the plant needs it,
on the mission's `[origin]` (mission.geo).

When PX4 sets home: docs/DEVNOTES.md "Parameters, missions and home". Pure: `update(tel)`
once per published bundle.
"""

from __future__ import annotations

import math

from aerotool.mission import geo

__all__ = ["HomePosition", "MIN_CHANGE_EPH_M", "MIN_CHANGE_EPV_M"]

MIN_CHANGE_EPH_M = 1.0      # HomePosition.hpp kMinHomePositionChangeEPH
MIN_CHANGE_EPV_M = 1.5      # kMinHomePositionChangeEPV


class HomePosition:
    """Home (local NED, geodetic, attitude, time) of one plant on the projection `proj`."""

    def __init__(self, proj: geo.MapProjection):
        self.proj = proj
        self.valid = False
        self.ned_m = (math.nan, math.nan, math.nan)
        self.lat_deg = self.lon_deg = self.alt_amsl_m = math.nan
        self.q_wxyz = (math.nan, math.nan, math.nan, math.nan)
        self.t_us = 0
        self.update_count = 0
        self._was_armed = False

    def update(self, tel) -> bool:
        """Follow the vehicle's state `tel` (sitl_plant.core.Telemetry); True if home was set."""
        armed = bool(tel.armed)
        arming = armed and not self._was_armed
        self._was_armed = armed
        if not tel.estimate_valid:
            return False
        if arming:
            return self._set(tel)
        if not armed and tel.landed:
            if not self.valid or self._moved(tel.position_ned_m):
                return self._set(tel)
            return False
        if not self.valid:                   # in the air without a home: here
            return self._set(tel)
        return False

    def _moved(self, p) -> bool:
        h = self.ned_m
        dxy = math.hypot(p[0] - h[0], p[1] - h[1])
        return dxy > MIN_CHANGE_EPH_M or abs(p[2] - h[2]) > MIN_CHANGE_EPV_M

    def _set(self, tel) -> bool:
        p = tuple(float(c) for c in tel.position_ned_m)
        self.ned_m = p
        self.lat_deg, self.lon_deg, self.alt_amsl_m = self.proj.to_global(p)
        if tel.landed or not self.valid:
            self.q_wxyz = tuple(float(c) for c in tel.quaternion_wxyz)
        self.t_us = int(tel.t_us)
        self.valid = True
        self.update_count += 1
        return True
