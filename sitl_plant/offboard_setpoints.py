"""PX4's reading of the offboard setpoint messages (mavlink_receiver.cpp, v1.14), pure.

SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT and SET_ATTITUDE_TARGET fields in, a setpoint or the
reason PX4 drops the message out: docs/DEVNOTES.md "Where PX4's code corrects WIRE.md"
("Offboard setpoints") and "PX4 in the plant".
"""

from __future__ import annotations

import math

from .setpoint import NAN, TrajectorySetpoint

__all__ = ["local_ned_setpoint", "global_int_setpoint", "attitude_target_kind", "has_rate_setpoint",
           "MAV_FRAME_LOCAL_NED", "MAV_FRAME_BODY_NED", "MAV_FRAME_GLOBAL_INT",
           "MAV_FRAME_GLOBAL_RELATIVE_ALT_INT"]

MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_NED = 8

# POSITION_TARGET_TYPEMASK
X_IGNORE, Y_IGNORE, Z_IGNORE = 1, 2, 4
VX_IGNORE, VY_IGNORE, VZ_IGNORE = 8, 16, 32
AX_IGNORE, AY_IGNORE, AZ_IGNORE = 64, 128, 256
FORCE_SET, YAW_IGNORE, YAW_RATE_IGNORE = 512, 1024, 2048

# ATTITUDE_TARGET_TYPEMASK
ROLL_RATE_IGNORE, PITCH_RATE_IGNORE, YAW_RATE_IGNORE_ATT = 1, 2, 4
THRUST_BODY_SET, THRUST_IGNORE, ATTITUDE_IGNORE = 32, 64, 128


def _take(mask: int, bits, values):
    return tuple(NAN if mask & b else float(v) for b, v in zip(bits, values))


def _all_nan(v) -> bool:
    return all(math.isnan(c) for c in v)


def _yaws(mask: int, yaw: float, yaw_rate: float):
    return (NAN if mask & YAW_IGNORE else float(yaw),
            NAN if mask & YAW_RATE_IGNORE else float(yaw_rate))


def _finish(mask: int, pos, vel, acc, yaw, yaw_rate):
    has_acc = not _all_nan(acc)
    if has_acc and mask & FORCE_SET:
        return None, "force not supported"
    if _all_nan(pos) and _all_nan(vel) and not has_acc:
        return None, "no position, velocity or acceleration"
    y, yr = _yaws(mask, yaw, yaw_rate)
    return TrajectorySetpoint(pos, vel, acc, y, yr), None


def local_ned_setpoint(mask: int, frame: int, xyz, vxyz, axyz, yaw: float, yaw_rate: float,
                       heading_rad: float):
    """SET_POSITION_TARGET_LOCAL_NED -> (TrajectorySetpoint, None) or (None, why PX4 drops it).

    heading_rad: the vehicle's current heading (for MAV_FRAME_BODY_NED)."""
    pos = _take(mask, (X_IGNORE, Y_IGNORE, Z_IGNORE), xyz)
    vel = _take(mask, (VX_IGNORE, VY_IGNORE, VZ_IGNORE), vxyz)
    acc = _take(mask, (AX_IGNORE, AY_IGNORE, AZ_IGNORE), axyz)
    if frame == MAV_FRAME_LOCAL_NED:
        pass
    elif frame == MAV_FRAME_BODY_NED:
        c, s = math.cos(heading_rad), math.sin(heading_rad)
        pos = (NAN, NAN, NAN)
        vel = (c * vel[0] - s * vel[1], s * vel[0] + c * vel[1], vel[2])
        acc = (c * acc[0] - s * acc[1], s * acc[0] + c * acc[1], acc[2])
    else:
        return None, f"coordinate frame {frame} unsupported"
    return _finish(mask, pos, vel, acc, yaw, yaw_rate)


def global_int_setpoint(mask: int, frame: int, lat_int: int, lon_int: int, alt_m: float, vxyz,
                        axyz, yaw: float, yaw_rate: float, to_local, home_alt_m: float):
    """SET_POSITION_TARGET_GLOBAL_INT -> (TrajectorySetpoint, None) or (None, why).

    to_local(lat_deg, lon_deg, alt_amsl_m) -> local NED (m); home_alt_m: home altitude AMSL
    (MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)."""
    if frame == MAV_FRAME_GLOBAL_INT:
        alt_amsl = float(alt_m)
    elif frame == MAV_FRAME_GLOBAL_RELATIVE_ALT_INT:
        alt_amsl = float(alt_m) + home_alt_m
    else:
        return None, f"coordinate frame {frame} unsupported"
    if mask & (X_IGNORE | Y_IGNORE | Z_IGNORE) == (X_IGNORE | Y_IGNORE | Z_IGNORE):
        pos = (NAN, NAN, NAN)
    else:
        n, e, d = to_local(lat_int * 1e-7, lon_int * 1e-7, alt_amsl)
        pos = (NAN if mask & X_IGNORE else n, NAN if mask & Y_IGNORE else e,
               NAN if mask & Z_IGNORE else d)
    vel = _take(mask, (VX_IGNORE, VY_IGNORE, VZ_IGNORE), vxyz)
    acc = _take(mask, (AX_IGNORE, AY_IGNORE, AZ_IGNORE), axyz)
    return _finish(mask, pos, vel, acc, yaw, yaw_rate)


def attitude_target_kind(mask: int) -> str | None:
    """What PX4 makes of a SET_ATTITUDE_TARGET: "attitude", "rates" or None (ignored)."""
    if not mask & ATTITUDE_IGNORE:
        return "attitude"
    if not mask & ROLL_RATE_IGNORE and not mask & PITCH_RATE_IGNORE:
        return "rates"
    return None


def attitude_thrust(mask: int, thrust: float, thrust_body) -> float:
    """The normalised collective thrust of an attitude setpoint (a multicopter: -thrust_body z)."""
    if mask & THRUST_BODY_SET and thrust_body is not None:
        return -float(thrust_body[2])
    return float(thrust)


SET_ATTITUDE_TARGET_ID = 82


def has_rate_setpoint(items) -> bool:
    """A datagram's decoded items (wire.fastlink dicts of SET_ATTITUDE_TARGET, or pymavlink
    messages) hold a SET_ATTITUDE_TARGET that PX4 takes as body rates."""
    for it in items:
        if type(it) is dict:
            if attitude_target_kind(it["type_mask"]) == "rates":
                return True
        elif it.get_msgId() == SET_ATTITUDE_TARGET_ID and \
                attitude_target_kind(it.type_mask) == "rates":
            return True
    return False
