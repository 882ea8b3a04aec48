"""The plant's navigator: mission storage and the AUTO modes' setpoints (PX4's navigator and
FlightTaskAuto), pure: state in, `setpoint.TrajectorySetpoint` out; simulated time in integer us.

AUTO.MISSION, AUTO.RTL and AUTO.LOITER (goto), PositionSmoothing-like trajectories; PX4 source,
rules and simplifications: docs/DEVNOTES.md "PX4 in the plant" and "Where PX4's code corrects".
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass, fields
from typing import NamedTuple

from .setpoint import NAN, TrajectorySetpoint

__all__ = [
    "Navigator", "NavParams", "MissionItem", "PositionSmoothing", "check_item", "mission_crc32",
    "max_speed_from_distance", "max_speed_in_waypoint", "default_projection", "rtl_altitudes",
    "MAV_MISSION_ACCEPTED", "MAV_MISSION_ERROR", "MAV_MISSION_UNSUPPORTED_FRAME",
    "MAV_MISSION_UNSUPPORTED", "MAV_MISSION_NO_SPACE", "MAV_MISSION_INVALID",
    "MAV_MISSION_INVALID_PARAM1", "MAV_MISSION_OPERATION_CANCELLED",
    "MAV_MISSION_TYPE_MISSION", "MAV_MISSION_TYPE_FENCE", "MAV_MISSION_TYPE_RALLY",
    "MAV_MISSION_TYPE_ALL",
]

# MAV_MISSION_RESULT
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_ERROR = 1
MAV_MISSION_UNSUPPORTED_FRAME = 2
MAV_MISSION_UNSUPPORTED = 3
MAV_MISSION_NO_SPACE = 4
MAV_MISSION_INVALID = 5
MAV_MISSION_INVALID_PARAM1 = 6
MAV_MISSION_INVALID_SEQUENCE = 13
MAV_MISSION_DENIED = 14
MAV_MISSION_OPERATION_CANCELLED = 15

# MAV_MISSION_TYPE
MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY = 0, 1, 2
MAV_MISSION_TYPE_ALL = 255

# MAV_FRAME
FRAME_GLOBAL, FRAME_MISSION, FRAME_GLOBAL_RELATIVE_ALT = 0, 2, 3
FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT = 5, 6
GLOBAL_FRAMES = (FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_INT,
                 FRAME_GLOBAL_RELATIVE_ALT_INT)
RELATIVE_FRAMES = (FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT)

# MAV_CMD (the ones the navigator flies)
NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH = 16, 17, 19, 20
NAV_LAND, NAV_TAKEOFF, NAV_LOITER_TO_ALT, DO_CHANGE_SPEED = 21, 22, 31, 178
POSITION_COMMANDS = (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF,
                     NAV_LOITER_TO_ALT)
FENCE_RALLY_COMMANDS = (5001, 5002, 5003, 5004, 5100)
# parse_mavlink_mission_item: the commands PX4 takes with a global position ...
GLOBAL_COMMANDS = frozenset((16, 17, 19, 21, 22, 31, 80, 201, 195, 84, 85, 4501, 5000, 5001,
                             5002, 5003, 5004, 5100))
# ... and without one (MAV_FRAME_MISSION)
MISSION_FRAME_COMMANDS = frozenset((177, 80, 201, 42600, 211, 178, 179, 189, 203, 2003, 206, 204,
                                    205, 1000, 532, 1001, 2000, 2001, 2500, 2501, 200, 206, 260,
                                    214, 530, 534, 3000, 93, 20, 195, 197, 112, 114, 187))

MAX_COUNT = {MAV_MISSION_TYPE_MISSION: 500, MAV_MISSION_TYPE_FENCE: 63, MAV_MISSION_TYPE_RALLY: 7}
"""PX4's MavlinkMissionManager::MAX_COUNT (dataman: NUM_MISSIONS_SUPPORTED 500, fence 64 - 1,
safe points 8 - 1)."""


class MissionItem(NamedTuple):
    """One stored item as MISSION_ITEM_INT carries it (x, y: lat / lon in degrees for global
    frames, whatever the client sent (int or float mode); the raw values otherwise)."""
    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: float
    y: float
    z: float
    mission_type: int = MAV_MISSION_TYPE_MISSION


def check_item(item: MissionItem) -> int:
    """MavlinkMissionManager::parse_mavlink_mission_item's verdict: MAV_MISSION_ACCEPTED, or
    UNSUPPORTED_FRAME / UNSUPPORTED / INVALID_PARAM1 / ERROR (fence or rally in a mission)."""
    cmd = item.command
    if item.frame in GLOBAL_FRAMES:
        if cmd not in GLOBAL_COMMANDS:
            return MAV_MISSION_UNSUPPORTED
        if cmd == 201 and int(item.param1) not in (0, 3):          # NAV_ROI: location / none
            return MAV_MISSION_INVALID_PARAM1
    elif item.frame == FRAME_MISSION:
        if cmd not in MISSION_FRAME_COMMANDS:
            return MAV_MISSION_UNSUPPORTED
        if cmd == 201 and int(item.param1) not in (0, 1, 2):        # ROI none / wpnext / wpindex
            return MAV_MISSION_INVALID_PARAM1
    else:
        return MAV_MISSION_UNSUPPORTED_FRAME
    if item.mission_type == MAV_MISSION_TYPE_MISSION and cmd in FENCE_RALLY_COMMANDS:
        return MAV_MISSION_ERROR                      # hardening against wrong clients
    return MAV_MISSION_ACCEPTED


def int32_of(x: float) -> int:
    """A float as an int32 word (NaN -> 0, clamped): what a MISSION_ITEM_INT field can carry."""
    if not math.isfinite(x):
        return 0
    return int(max(-2 ** 31, min(2 ** 31 - 1, round(x))))


def _crc32_part(data: bytes, crc: int) -> int:
    """PX4's crc32part (lib/crc: the reflected 0xEDB88320 table, no pre/post inversion)."""
    return (~zlib.crc32(data, (~crc) & 0xFFFFFFFF)) & 0xFFFFFFFF


def mission_crc32(items, int_mode: bool = True) -> int:
    """MavlinkMissionManager::crc32_for_mission_item over the items (the packed CrcMissionItem_t:
    frame u8, command u16, autocontinue u8, param1-4, x, y, z as float32; in int mode x and y are
    the int32 words as the message carries them)."""
    crc = 0
    for it in items:
        if int_mode and it.frame in GLOBAL_FRAMES:
            xy = struct.pack("<ii", int32_of(it.x * 1e7), int32_of(it.y * 1e7))
        elif int_mode:
            xy = struct.pack("<ii", int32_of(it.x), int32_of(it.y))
        else:
            xy = struct.pack("<ff", it.x, it.y)
        raw = (struct.pack("<BHB", it.frame & 0xFF, it.command & 0xFFFF, it.autocontinue & 0xFF)
               + struct.pack("<ffff", it.param1, it.param2, it.param3, it.param4) + xy
               + struct.pack("<f", it.z))
        crc = _crc32_part(raw, crc)
    return crc


@dataclass
class NavParams:
    """The PX4 parameters the navigator uses (PX4's names, units and defaults), m, m/s, m/s^2."""
    MIS_TAKEOFF_ALT: float = 2.5
    NAV_ACC_RAD: float = 2.0
    NAV_MC_ALT_RAD: float = 0.8
    MPC_XY_CRUISE: float = 5.0
    MPC_XY_VEL_MAX: float = 12.0
    MPC_Z_V_AUTO_UP: float = 3.0
    MPC_Z_V_AUTO_DN: float = 1.5
    MPC_ACC_HOR: float = 3.0
    MPC_ACC_UP_MAX: float = 4.0
    MPC_ACC_DOWN_MAX: float = 3.0
    MPC_JERK_AUTO: float = 4.0
    MPC_XY_ERR_MAX: float = 2.0
    MPC_XY_TRAJ_P: float = 0.5
    MPC_TKO_SPEED: float = 1.5
    MPC_LAND_SPEED: float = 0.7
    MPC_YAWRAUTO_MAX: float = 60.0            # deg/s (multicopter_autonomous_params.c)
    RTL_RETURN_ALT: float = 30.0              # rc.mc_defaults (multicopter; rtl_params.c: 60)
    RTL_DESCEND_ALT: float = 10.0             # rc.mc_defaults (rtl_params.c: 30)
    RTL_MIN_DIST: float = 10.0
    RTL_CONE_ANG: float = 45.0                # deg
    RTL_LAND_DELAY: float = 0.0               # s (< 0: loiter forever)

    @classmethod
    def of_mission(cls, mission) -> "NavParams":
        """PX4's defaults, with the take-off height and landing speed the plant models
        ([task] takeoff_altitude_m, [plant] land_speed_m_s: the parameter table's values) and
        any of these parameters the mission's [px4] section has (MPC_XY_VEL_MAX, ...)."""
        from dataclasses import fields
        px4 = getattr(mission, "px4", None)
        given = {f.name: float(getattr(px4, f.name)) for f in fields(cls)
                 if px4 is not None and hasattr(px4, f.name)}
        return cls(**dict(given, MIS_TAKEOFF_ALT=float(mission.task.takeoff_altitude_m),
                          MPC_LAND_SPEED=float(mission.plant.land_speed_m_s)))


def max_speed_from_distance(jerk: float, accel: float, distance: float,
                            final_speed: float) -> float:
    """TrajMath computeMaxSpeedFromDistance: the highest speed from which a jerk- and
    acceleration-limited braking reaches final_speed within `distance` (m/s)."""
    b = 4.0 * accel * accel / jerk
    c = -2.0 * accel * max(distance, 0.0) - final_speed * final_speed
    v = 0.5 * (-b + math.sqrt(b * b - 4.0 * c))
    return max(v, final_speed)


def max_speed_in_waypoint(alpha_rad: float, accel: float, radius: float) -> float:
    """TrajMath computeMaxSpeedInWaypoint: the speed through a corner of angle alpha between the
    legs (pi = straight on) within the acceptance radius (m/s)."""
    return math.sqrt(max(accel * radius * math.tan(alpha_rad / 2.0), 0.0))


def _norm2(x: float, y: float) -> float:
    return math.hypot(x, y)


class PositionSmoothing:
    """The jerk-limited trajectory toward a target (see the module docstring): state p, v, a
    (NED); `update` returns them after dt."""

    def __init__(self, params: NavParams):
        self.params = params
        self.p = [0.0, 0.0, 0.0]
        self.v = [0.0, 0.0, 0.0]
        self.a = [0.0, 0.0, 0.0]
        self.cruise_m_s = params.MPC_XY_CRUISE
        self.max_z_up_m_s = params.MPC_Z_V_AUTO_UP
        self.unsmoothed_v = (0.0, 0.0, 0.0)

    def reset(self, p, v=(0.0, 0.0, 0.0), a=(0.0, 0.0, 0.0)) -> None:
        self.p = [float(c) for c in p]
        self.v = [float(c) for c in v]
        self.a = [float(c) for c in a]

    def _xy_speed(self, target, next_target, accept_rad: float) -> float:
        """computeXYSpeedFromWaypoints for (trajectory, target, next): the speed allowed now."""
        pr = self.params
        acc, jerk = pr.MPC_ACC_HOR, pr.MPC_JERK_AUTO
        cruise = min(self.cruise_m_s, pr.MPC_XY_VEL_MAX)
        dx, dy = target[0] - self.p[0], target[1] - self.p[1]
        d = _norm2(dx, dy)
        final = 0.0
        if next_target is not None:
            nx, ny = next_target[0] - target[0], next_target[1] - target[1]
            dn = _norm2(nx, ny)
            if dn > 1e-3 and d > 1e-3:
                cos_a = max(-1.0, min(1.0, -(dx * nx + dy * ny) / (d * dn)))
                alpha = math.acos(cos_a)          # angle between the legs at the target
                final = min(max_speed_in_waypoint(alpha, acc * pr.MPC_XY_TRAJ_P, accept_rad),
                            max_speed_from_distance(jerk, acc, dn, 0.0), cruise)
        return min(cruise, max_speed_from_distance(jerk, acc, d, final))

    def _z_speed(self, target) -> float:
        pr = self.params
        dz = target[2] - self.p[2]
        up = dz < 0.0
        vmax = self.max_z_up_m_s if up else pr.MPC_Z_V_AUTO_DN
        acc = pr.MPC_ACC_UP_MAX if up else pr.MPC_ACC_DOWN_MAX
        return min(vmax, max_speed_from_distance(pr.MPC_JERK_AUTO, acc, abs(dz), 0.0))

    def velocity_setpoint(self, target, next_target=None, accept_rad: float | None = None):
        """PositionSmoothing::_generateVelocitySetpoint (3-D target): NED m/s."""
        pr = self.params
        r = pr.NAV_ACC_RAD if accept_rad is None else accept_rad
        ex, ey, ez = (target[0] - self.p[0], target[1] - self.p[1], target[2] - self.p[2])
        n = math.sqrt(ex * ex + ey * ey + ez * ez)
        if n < 1e-9:
            return (0.0, 0.0, 0.0)
        ux, uy, uz = ex / n, ey / n, ez / n
        vxy = self._xy_speed(target, next_target, r)
        vz = self._z_speed(target)
        s = math.sqrt(vxy * vxy + vz * vz)
        vx, vy, vzz = ux * s, uy * s, uz * s
        h = _norm2(vx, vy)
        if h > vxy:                               # clampToXYNorm
            k = vxy / h
            vx, vy, vzz = vx * k, vy * k, vzz * k
        if abs(vzz) > vz:                         # clampToZNorm
            k = vz / abs(vzz)
            vx, vy, vzz = vx * k, vy * k, vzz * k
        return (vx, vy, vzz)

    def update(self, dt_s: float, position, velocity_sp) -> tuple:
        """Advance the trajectory by dt toward velocity_sp (NED m/s) -> (p, v, a). The horizontal
        time runs slower while the vehicle at `position` lags the trajectory (MPC_XY_ERR_MAX)."""
        pr = self.params
        self.unsmoothed_v = tuple(velocity_sp)
        p, v = self.p, self.v
        ex, ey = p[0] - position[0], p[1] - position[1]
        stretch = 1.0
        if pr.MPC_XY_ERR_MAX > 1e-6 and ex * v[0] + ey * v[1] >= 0.0:
            stretch = 1.0 - min(max(_norm2(ex, ey) / pr.MPC_XY_ERR_MAX, 0.0), 1.0)
        jerk = pr.MPC_JERK_AUTO
        self._integrate((0, 1), dt_s * stretch, velocity_sp, pr.MPC_ACC_HOR, jerk)
        acc_z = pr.MPC_ACC_UP_MAX if velocity_sp[2] < 0.0 else pr.MPC_ACC_DOWN_MAX
        self._integrate((2,), dt_s, velocity_sp, acc_z, jerk)
        return tuple(self.p), tuple(self.v), tuple(self.a)

    def _integrate(self, axes, dt: float, v_sp, acc_max: float, jerk_max: float) -> None:
        if dt <= 0.0:
            for i in axes:
                self.a[i] = 0.0
            return
        p, v, a = self.p, self.v, self.a
        # velocity still to come from ramping the present acceleration to zero at full jerk
        e = [v_sp[i] - v[i] for i in axes]
        an = math.sqrt(sum(a[i] * a[i] for i in axes))
        e2 = [e[k] - a[i] * an / (2.0 * jerk_max) for k, i in enumerate(axes)]
        en = math.sqrt(sum(c * c for c in e2))
        if en > 1e-12:
            mag = min(acc_max, math.sqrt(2.0 * jerk_max * en))
            a_des = [c / en * mag for c in e2]
        else:
            a_des = [0.0 for _ in axes]
        j = [(a_des[k] - a[i]) / dt for k, i in enumerate(axes)]
        jn = math.sqrt(sum(c * c for c in j))
        if jn > jerk_max:
            s = jerk_max / jn
            j = [c * s for c in j]
        for k, i in enumerate(axes):
            jk = j[k]
            p[i] += v[i] * dt + a[i] * dt * dt / 2.0 + jk * dt ** 3 / 6.0
            v[i] += a[i] * dt + jk * dt * dt / 2.0
            a[i] += jk * dt


class _Leg(NamedTuple):
    """One piece of work: fly to `target` (NED) or land at its x, y."""
    kind: str                    # "pos" | "takeoff" | "land" | "loiter"
    target: tuple
    accept_m: float
    hold_s: float
    yaw_rad: float               # NaN: toward the target
    seq: int                     # the mission item it belongs to (-1: none)
    stop: bool = True            # stop at the target (else fly through toward the next)


def default_projection(mission):
    """PX4's MapProjection about the mission's [origin] (mission.geo)."""
    from aerotool.mission import geo  # noqa: PLC0415
    return geo.of_origin(mission.origin)


def rtl_altitudes(home_ned_m, pos_ned_m, pr: NavParams) -> tuple[float, float]:
    """RTL::calculate_return_alt_from_cone_half_angle and RtlDirect's loiter altitude, as NED z:
    (return z, descend-to z). AMSL up = -z."""
    h = home_ned_m
    dist = math.hypot(pos_ned_m[0] - h[0], pos_ned_m[1] - h[1])
    home_up, cur_up = -h[2], -float(pos_ned_m[2])
    ret = home_up + pr.RTL_RETURN_ALT
    if dist <= pr.NAV_ACC_RAD:
        ret = home_up + 2.0 * dist
    else:
        if dist <= pr.RTL_MIN_DIST:
            cone = math.radians(min(max(pr.RTL_CONE_ANG, 1.0), 89.0))
            ret = min(dist / math.tan(cone) + home_up, ret)
        ret = max(ret, home_up + 2.0 * pr.NAV_ACC_RAD)
    ret = max(ret, cur_up)
    loiter_up = min(home_up + pr.RTL_DESCEND_ALT, ret)
    return -ret, -loiter_up


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class Navigator:
    """Mission storage and the AUTO modes (see the module docstring).

    The autopilot calls `activate(mode, t_us, est, landed)` on entering MISSION, RTL or a
    repositioned HOLD, then `update(t_us, est, landed)` each control period, which returns the
    TrajectorySetpoint. `request_mode` (None or a mode name) asks the autopilot for a mode change
    (a mission's RTL item); `events` holds (severity, text) for STATUSTEXT. `seq_current`,
    `seq_reached`, `finished` are PX4's mission_result; `result_seq` increases with each change.
    """

    def __init__(self, params: NavParams, projection, home_ned_m):
        self.params = params
        self.projection = projection
        self.home_ned_m = tuple(float(c) for c in home_ned_m)
        self.items: list[MissionItem] = []
        self.mission_crc = 0
        self.seq_current = 0
        self.seq_reached = -1
        self.finished = False
        self.result_seq = 0
        self.traj = PositionSmoothing(params)
        self.mode: str | None = None       # "MISSION" | "RTL" | "LOITER" while active
        self.legs: list[_Leg] = []
        self.leg_started = False
        self.hold_since_us: int | None = None
        self.yaw_sp = 0.0
        self.last_t_us: int | None = None
        self.request_mode: str | None = None
        self.events: list[tuple[int, str]] = []
        self.last_target: tuple | None = None
        self.landing = False
        self.landed_done = False
        self.rtl_land_said = False

    # ------------------------------------------------------------------ parameters
    def parameter_updated(self, name: str, value: float) -> None:
        """The NavParams parameter `name` is `value` from now on: RTL's altitudes when an RTL
        starts, the trajectory's cruise and climb speeds at once."""
        setattr(self.params, name, float(value))
        if name == "MPC_XY_CRUISE":
            self.traj.cruise_m_s = float(value)
        elif name == "MPC_Z_V_AUTO_UP":
            self.traj.max_z_up_m_s = float(value)

    def parameters_updated(self, px4) -> None:
        """A mission's [px4] section changed: the NavParams it holds (MPC_XY_VEL_MAX, ...) are
        read from it (the trajectory's speeds keep theirs, as before a PARAM_SET of them)."""
        for f in fields(self.params):
            if hasattr(px4, f.name):
                setattr(self.params, f.name, float(getattr(px4, f.name)))

    # ------------------------------------------------------------------ mission storage
    @property
    def valid(self) -> bool:
        """A mission is there to fly (PX4's auto_mission_available, without the feasibility
        checks: every stored item already passed check_item)."""
        return len(self.items) > 0

    def set_mission(self, items, current_seq: int = -1, crc: int = 0) -> None:
        """A completed upload (or a clear: no items). current_seq: an item marked current, else 0."""
        self.items = list(items)
        self.mission_crc = crc
        self.seq_current = current_seq if 0 <= current_seq < len(self.items) else 0
        self.seq_reached = -1
        self.finished = False
        self.result_seq += 1
        if self.mode == "MISSION":
            self._mission_legs(None, False)

    def set_current(self, seq: int) -> bool:
        """MISSION_SET_CURRENT / MISSION_START param1: whether seq is in the mission."""
        if not 0 <= seq < len(self.items):
            return False
        self.seq_current = seq
        self.finished = False
        self.result_seq += 1
        if self.mode == "MISSION":
            self.legs = []
            self.leg_started = False
        return True

    # ------------------------------------------------------------------ geodesy
    def item_ned(self, it: MissionItem, est_pos) -> tuple:
        """An item's position in local NED (lat/lon 0 or NaN: here; altitude per its frame)."""
        lat, lon, alt = it.x, it.y, it.z
        if not (math.isfinite(lat) and math.isfinite(lon)) or (lat == 0.0 and lon == 0.0):
            n, e = float(est_pos[0]), float(est_pos[1])
        else:
            n, e, _ = self.projection.to_ned(lat, lon, 0.0)
        if not math.isfinite(alt):
            z = float(est_pos[2])
        elif it.frame in RELATIVE_FRAMES:
            z = self.home_ned_m[2] - alt
        else:
            z = self.projection.to_ned(lat if math.isfinite(lat) else 0.0,
                                       lon if math.isfinite(lon) else 0.0, alt)[2]
        return (n, e, z)

    # ------------------------------------------------------------------ activation
    def activate(self, mode: str, t_us: int, est, landed: bool, target=None,
                 yaw_rad: float = NAN, speed_m_s: float = NAN) -> None:
        """Start MISSION, RTL, or LOITER toward `target` (NED, at speed_m_s if > 0: DO_REPOSITION's
        ground speed) from the vehicle's state."""
        pos, vel, q, _ = est
        self.mode = mode
        self.traj.reset(pos, vel if not landed else (0.0, 0.0, 0.0))
        self.traj.cruise_m_s = self.params.MPC_XY_CRUISE
        self.traj.max_z_up_m_s = self.params.MPC_Z_V_AUTO_UP
        w, x, y, z = q
        self.yaw_sp = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        self.last_t_us = t_us
        self.request_mode = None
        self.legs = []
        self.leg_started = False
        self.hold_since_us = None
        self.landing = False
        self.landed_done = False
        self.last_target = (float(pos[0]), float(pos[1]), float(pos[2]))
        if mode == "LOITER":
            if math.isfinite(speed_m_s) and speed_m_s > 0.0:
                self.traj.cruise_m_s = min(speed_m_s, self.params.MPC_XY_VEL_MAX)
            self.legs = [_Leg("loiter", tuple(target), self.params.NAV_ACC_RAD, math.inf,
                              yaw_rad, -1)]
        elif mode == "RTL":
            self._rtl_legs(pos)
        elif mode == "MISSION":
            if self.finished and landed:              # a finished mission restarts on the ground
                self.seq_current, self.seq_reached, self.finished = 0, -1, False
                self.result_seq += 1
            if not self.finished:
                self._mission_legs(pos, landed)

    def deactivate(self) -> None:
        self.mode = None
        self.legs = []

    def _event(self, severity: int, text: str) -> None:
        self.events.append((severity, text))

    def _rtl_legs(self, pos) -> None:
        """RtlDirect: climb, return, descend, land (see rtl_altitudes)."""
        pr = self.params
        h = self.home_ned_m
        z_ret, z_loiter = rtl_altitudes(h, pos, pr)
        ret, home_up = -z_ret, -h[2]
        # RtlDirect::on_activation's text (AMSL and above the destination, rounded up)
        alt0 = self.projection.alt0_amsl_m
        self.rtl_land_said = False
        self._event(6, f"RTL: start return at {math.ceil(alt0 + ret - 1e-6):d} m "
                       f"({math.ceil(ret - home_up - 1e-6):d} m above destination)")
        legs = [_Leg("pos", (float(pos[0]), float(pos[1]), z_ret), pr.NAV_ACC_RAD, 0.0,
                     NAN, -1),
                _Leg("pos", (h[0], h[1], z_ret), pr.NAV_ACC_RAD, 0.0, NAN, -1)]
        if z_loiter > z_ret + 1e-6:
            legs.append(_Leg("pos", (h[0], h[1], z_loiter), pr.NAV_ACC_RAD, 0.0, NAN, -1))
        delay = pr.RTL_LAND_DELAY
        legs.append(_Leg("pos", (h[0], h[1], z_loiter), 0.5, math.inf if delay < 0 else delay,
                         NAN, -1))
        legs.append(_Leg("land", (h[0], h[1], z_loiter), 0.5, 0.0, NAN, -1))
        self.legs = legs

    def _mission_legs(self, pos, landed: bool) -> None:
        """The legs of the current item (DO items pass at once; RTL asks for the mode)."""
        pr = self.params
        self.legs = []
        self.leg_started = False
        if pos is None:
            pos = self.last_target
        while self.seq_current < len(self.items):
            it = self.items[self.seq_current]
            cmd = it.command
            if cmd == DO_CHANGE_SPEED:
                if math.isfinite(it.param2) and it.param2 > 0.0:
                    if int(it.param1) == 2:                      # climb speed
                        self.traj.max_z_up_m_s = it.param2
                    elif int(it.param1) != 3:                    # descent speed: not modelled
                        self.traj.cruise_m_s = min(it.param2, pr.MPC_XY_VEL_MAX)
                elif it.param2 == -1.0:
                    self.traj.cruise_m_s = pr.MPC_XY_CRUISE
                self._reached(self.seq_current)
                self.seq_current += 1
                continue
            if cmd == NAV_RETURN_TO_LAUNCH:
                self.request_mode = "RTL"
                return
            if it.frame not in GLOBAL_FRAMES or cmd not in POSITION_COMMANDS:
                self._reached(self.seq_current)          # DO / CONDITION items: nothing to fly
                self.seq_current += 1
                continue
            break
        else:
            self._finish()
            return
        self.result_seq += 1
        tgt = self.item_ned(it, pos)
        acc = it.param2 if cmd == NAV_WAYPOINT and it.param2 > 0.05 else pr.NAV_ACC_RAD
        yaw = math.radians(it.param4) if math.isfinite(it.param4) and cmd in (
            NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_TAKEOFF, NAV_LAND) else NAN
        hold = 0.0
        if cmd in (NAV_WAYPOINT, NAV_LOITER_TIME) and math.isfinite(it.param1):
            hold = max(it.param1, 0.0)
        elif cmd == NAV_LOITER_UNLIM:
            hold = math.inf
        legs = []
        need_takeoff = landed or cmd == NAV_TAKEOFF
        if need_takeoff and cmd != NAV_LAND:
            # MissionBase: a vertical take-off to the item's altitude first, at least
            # MIS_TAKEOFF_ALT above the ground
            z_to = min(tgt[2], float(pos[2]) - pr.MIS_TAKEOFF_ALT) if landed else tgt[2]
            legs.append(_Leg("takeoff", (float(pos[0]), float(pos[1]), z_to), pr.NAV_ACC_RAD,
                             0.0, yaw, self.seq_current))
            if cmd == NAV_TAKEOFF:
                tgt = (tgt[0], tgt[1], z_to)
        if cmd == NAV_LAND:
            legs.append(_Leg("pos", (tgt[0], tgt[1], float(pos[2])), pr.NAV_ACC_RAD, 0.0, yaw,
                             self.seq_current))
            legs.append(_Leg("land", (tgt[0], tgt[1], float(pos[2])), pr.NAV_ACC_RAD, 0.0, yaw,
                             self.seq_current))
        elif cmd != NAV_TAKEOFF or math.hypot(tgt[0] - pos[0], tgt[1] - pos[1]) > 0.5:
            legs.append(_Leg("pos", tgt, acc, hold, yaw, self.seq_current,
                             stop=hold > 0.0 or not self._next_is_position()))
        self.legs = legs

    def _next_is_position(self) -> bool:
        for it in self.items[self.seq_current + 1:]:
            if it.command in POSITION_COMMANDS and it.frame in GLOBAL_FRAMES:
                return it.command in (NAV_WAYPOINT,)
            if it.command == NAV_RETURN_TO_LAUNCH:
                return False
        return False

    def _next_target(self):
        """The position of the next position item (for the corner speed), or None."""
        for it in self.items[self.seq_current + 1:]:
            if it.command in POSITION_COMMANDS and it.frame in GLOBAL_FRAMES:
                return self.item_ned(it, self.last_target)
        return None

    def _reached(self, seq: int) -> None:
        self.seq_reached = seq
        self.result_seq += 1

    def _finish(self) -> None:
        if not self.finished:
            self.finished = True
            self.result_seq += 1
            self._event(6, "Mission finished, loitering")
        n = len(self.items)
        self.seq_current = max(n - 1, 0)
        self.legs = []

    # ------------------------------------------------------------------ per period
    def update(self, t_us: int, est, landed: bool) -> TrajectorySetpoint:
        """The setpoint for this control period."""
        pos, _vel, _q, _ = est
        dt = 0.0 if self.last_t_us is None else max(t_us - self.last_t_us, 0) * 1e-6
        self.last_t_us = t_us
        pr = self.params
        if self.landed_done:                          # down: keep pushing down (spool-down)
            return TrajectorySetpoint((self.last_target[0], self.last_target[1], NAN),
                                      (0.0, 0.0, pr.MPC_LAND_SPEED), (NAN, NAN, NAN),
                                      self.yaw_sp, NAN)
        if self.mode == "MISSION" and not self.legs and not self.finished \
                and self.request_mode is None:
            self._mission_legs(pos, landed)
        leg = self.legs[0] if self.legs else None
        if leg is None:                               # nothing to do: hold the last target
            return self._track(dt, pos, self.last_target, None, NAN, pr.NAV_ACC_RAD)
        if leg.kind == "land":
            if not self.rtl_land_said and self.mode == "RTL":
                self.rtl_land_said = True   # RtlDirect::set_rtl_item, RTLState::LAND
                self._event(6, "RTL: land at destination")
            return self._land(t_us, dt, pos, landed, leg)
        self.last_target = leg.target
        nxt = None
        if not leg.stop and self.mode == "MISSION":
            nxt = self._next_target()
        if leg.kind == "takeoff":
            self.traj.max_z_up_m_s = min(self.traj.max_z_up_m_s, pr.MPC_TKO_SPEED)
        sp = self._track(dt, pos, leg.target, nxt, leg.yaw_rad, leg.accept_m)
        dxy = math.hypot(pos[0] - leg.target[0], pos[1] - leg.target[1])
        dz = abs(pos[2] - leg.target[2])
        if leg.kind == "takeoff":
            ok = dz < pr.NAV_MC_ALT_RAD
        else:
            ok = dxy <= leg.accept_m and dz <= pr.NAV_MC_ALT_RAD
        if ok and leg.kind != "loiter":
            if self.hold_since_us is None:
                self.hold_since_us = t_us
            if (t_us - self.hold_since_us) * 1e-6 >= leg.hold_s:
                self._leg_done(leg)
        return sp

    def _leg_done(self, leg: _Leg) -> None:
        self.legs.pop(0)
        self.hold_since_us = None
        if leg.kind == "takeoff":
            self.traj.max_z_up_m_s = self.params.MPC_Z_V_AUTO_UP
        if self.mode == "MISSION" and leg.seq >= 0 and not self.legs:
            self._item_done(leg.seq)

    def _item_done(self, seq: int) -> None:
        """Mission item seq reached: report it, then go on to the next item or finish."""
        self._reached(seq)
        if self.seq_current + 1 >= len(self.items):
            self._finish()
        else:
            self.seq_current += 1
            self.result_seq += 1

    def _track(self, dt, pos, target, nxt, yaw_rad, accept_m) -> TrajectorySetpoint:
        v_sp = self.traj.velocity_setpoint(target, nxt, accept_m)
        p, v, a = self.traj.update(dt, pos, v_sp)
        self._yaw_toward(dt, target, yaw_rad, pos)
        return TrajectorySetpoint(p, v, a, self.yaw_sp, NAN)

    def _yaw_toward(self, dt, target, yaw_rad, pos) -> None:
        """MPC_YAW_MODE 0: face the target while more than NAV_ACC_RAD away (else keep the
        heading); an item's yaw wins. Slewed at MPC_YAWRAUTO_MAX."""
        goal = yaw_rad
        if not math.isfinite(goal):
            dx, dy = target[0] - pos[0], target[1] - pos[1]
            if math.hypot(dx, dy) > self.params.NAV_ACC_RAD:
                goal = math.atan2(dy, dx)
            else:
                return
        step = math.radians(self.params.MPC_YAWRAUTO_MAX) * dt
        err = _wrap_pi(goal - self.yaw_sp)
        self.yaw_sp = _wrap_pi(self.yaw_sp + max(-step, min(step, err)))

    def _land(self, t_us, dt, pos, landed, leg) -> TrajectorySetpoint:
        """Descend at MPC_LAND_SPEED over the leg's x, y (z position unset) until landed."""
        self.landing = True
        x, y = leg.target[0], leg.target[1]
        if landed and not self.landed_done:
            self.landed_done = True
            if self.mode == "MISSION" and leg.seq >= 0:
                self.legs = []
                self._item_done(leg.seq)
        self.traj.reset((x, y, float(pos[2])))
        self.last_target = (x, y, float(pos[2]))
        return TrajectorySetpoint((x, y, NAN), (0.0, 0.0, self.params.MPC_LAND_SPEED),
                                  (NAN, NAN, NAN), self.yaw_sp, NAN)
