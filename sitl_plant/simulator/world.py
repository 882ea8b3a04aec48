"""What PX4's sensors see of one physics state (pure): the Earth's field in the body, the
atmosphere at the vehicle's altitude, its geodetic position about the mission's [origin].

World field: mission.magnetic.px4_wmm_field at [origin] (PX4's World Magnetic Model lookup) or
the fixed [simulator] mag_* values, constant over the flight (the work area is metres wide).
Pressure and temperature: PX4's ISA (sitl_plant.simulator.fields) at the altitude AMSL =
[origin] alt_amsl_m - z. NED <-> geodetic: mission.geo (PX4's MapProjection).
"""

from __future__ import annotations

from aerotool.mission import geo
from aerotool.mission.magnetic import MagField, field_ned_gauss, px4_wmm_field
from aerotool.mission.model import G_M_S2

from .fields import isa_pressure_pa, isa_temperature_c

__all__ = ["World", "body_from_ned"]


def body_from_ned(quat_wxyz, v_ned):
    """R^T v: a world NED vector in body FRD (q body FRD -> NED, w x y z)."""
    qw, qx, qy, qz = quat_wxyz
    x, y, z = v_ned
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    return (r00 * x + r10 * y + r20 * z, r01 * x + r11 * y + r21 * z,
            r02 * x + r12 * y + r22 * z)


def ned_from_body(quat_wxyz, v_frd):
    """R v: a body FRD vector in world NED."""
    qw, qx, qy, qz = quat_wxyz
    x, y, z = v_frd
    return ((1.0 - 2.0 * (qy * qy + qz * qz)) * x + 2.0 * (qx * qy - qw * qz) * y
            + 2.0 * (qx * qz + qw * qy) * z,
            2.0 * (qx * qy + qw * qz) * x + (1.0 - 2.0 * (qx * qx + qz * qz)) * y
            + 2.0 * (qy * qz - qw * qx) * z,
            2.0 * (qx * qz - qw * qy) * x + 2.0 * (qy * qz + qw * qx) * y
            + (1.0 - 2.0 * (qx * qx + qy * qy)) * z)


class World:
    """The mission's world as the sensors see it: `mag_field` (MagField), `mag_ned_gauss`,
    `projection` (geo.MapProjection about [origin])."""

    def __init__(self, mission):
        o, s = mission.origin, mission.simulator
        self.projection = geo.of_origin(o)
        if s.mag_field == "px4_wmm":
            self.mag_field = px4_wmm_field(o.lat_deg, o.lon_deg)
        else:
            self.mag_field = MagField(s.mag_declination_deg, s.mag_inclination_deg,
                                      s.mag_strength_gauss)
        self.mag_ned_gauss = field_ned_gauss(self.mag_field)
        self.alt0_amsl_m = float(o.alt_amsl_m)

    def mag_body_gauss(self, quat_wxyz):
        """The Earth's field in body FRD, gauss."""
        return body_from_ned(quat_wxyz, self.mag_ned_gauss)

    def altitude_amsl_m(self, pos_ned_m) -> float:
        return self.alt0_amsl_m - pos_ned_m[2]

    def pressure_pa(self, pos_ned_m) -> float:
        """Absolute (static) pressure at the vehicle, Pa."""
        return isa_pressure_pa(self.altitude_amsl_m(pos_ned_m))

    def temperature_c(self, pos_ned_m) -> float:
        return isa_temperature_c(self.altitude_amsl_m(pos_ned_m))

    def geodetic(self, pos_ned_m):
        """(lat_deg, lon_deg, alt_amsl_m) of a local NED position."""
        return self.projection.to_global(pos_ned_m)


def accel_ned_m_s2(quat_wxyz, specific_force_frd_m_s2):
    """The coordinate acceleration xddot, NED m/s^2, from the specific force R^T (xddot - g e3)."""
    a = ned_from_body(quat_wxyz, specific_force_frd_m_s2)
    return (a[0], a[1], a[2] + G_M_S2)
