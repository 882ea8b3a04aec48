"""The plant's telemetry streams (PX4's mavlink streams): the message set and its order in a
bundle, per-link intervals and SET_MESSAGE_INTERVAL (`StreamIntervals`), the per-step publish of
what is due on each link, and queueing / framing with wire.fastlink (pymavlink's bytes; a
signed link packs with pymavlink). The fields of each message come from wire.wire (one rule
for the plant, the client and the in-process runner). Contract: docs/WIRE.md.
"""

from __future__ import annotations

import math
import time

from aerotool.wire import wire
from aerotool.wire.fastlink import plain_dict

from ..core import Event
from .ids import (
    ALTITUDE, ATTITUDE, ATTITUDE_QUATERNION, ATTITUDE_TARGET, AUTOPILOT_VERSION, BATTERY_STATUS,
    CURRENT_MODE, DEBUG_VECT, ESTIMATOR_STATUS, EXTENDED_SYS_STATE, GLOBAL_POSITION_INT,
    GPS_GLOBAL_ORIGIN, GPS_RAW_INT, HEARTBEAT, HIGHRES_IMU, HOME_POSITION, LOCAL_POSITION_NED,
    ODOMETRY, PING, POSITION_TARGET_LOCAL_NED, SCALED_PRESSURE, SERVO_OUTPUT_RAW, SYS_STATUS,
    SYSTEM_TIME, TIMESYNC, TOOL_WRENCH, VFR_HUD, VIBRATION,
)

# the order of the streamed messages inside an autopilot link's bundle (ODOMETRY last: the sample
# is complete when the client sees it). TOOL_WRENCH is not here: the autopilot never carries the
# force sensor (a real F/T sensor is wired to the companion computer); the plant's F/T sensor
# device sends it on its own socket (SENSOR_ORDER), before the API link's bundle.
STREAM_ORDER = (HEARTBEAT, TIMESYNC, SYS_STATUS, EXTENDED_SYS_STATE, HIGHRES_IMU, ATTITUDE,
                ATTITUDE_QUATERNION, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, GPS_RAW_INT,
                ALTITUDE, VFR_HUD, SERVO_OUTPUT_RAW, POSITION_TARGET_LOCAL_NED, ESTIMATOR_STATUS,
                BATTERY_STATUS, CURRENT_MODE, SYSTEM_TIME, PING, SCALED_PRESSURE, VIBRATION,
                GPS_GLOBAL_ORIGIN, DEBUG_VECT, ATTITUDE_TARGET, HOME_POSITION, ODOMETRY)
SENSOR_ORDER = (HEARTBEAT, TOOL_WRENCH)

# PX4's default stream sets (src/modules/mavlink/mavlink_main.cpp, Mavlink::configure_streams_to_
# default: HEARTBEAT 1 Hz in every mode, then the mode's table), for the messages the plant has
# data for. The API link is PX4 SITL's offboard link, started in mode ONBOARD
# (ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink: `mavlink start -u 14580 -m onboard`), the
# GCS link PX4's NORMAL. Not sent (no data in the plant): CAMERA_*, DISTANCE_SENSOR, ESC_*,
# MOUNT_ORIENTATION, OBSTACLE_DISTANCE, ADSB_VEHICLE, AVAILABLE_MODES, EFI_STATUS, GIMBAL_*,
# GNSS_INTEGRITY, GPS2_RAW, GPS_STATUS, HYGROMETER_SENSOR, NAV_CONTROLLER_OUTPUT,
# OPEN_DRONE_ID_*, OPTICAL_FLOW_RAD, ORBIT_EXECUTION_STATUS, POSITION_TARGET_GLOBAL_INT, RAW_RPM,
# RC_CHANNELS, TIME_ESTIMATE_TO_TARGET, WIND_COV, DEBUG*, NAMED_VALUE_FLOAT, LINK_NODE_STATUS.
# GPS_RAW_INT is "unlimited" on ONBOARD (every sensor_gps sample): the SITL GPS's rate.
GPS_RATE_HZ = 5.0
"""The SITL GPS's sample rate (Gazebo classic's gps plugin, kDefaultUpdateRate 5 Hz): GPS_RAW_INT
is sent at most this often (a new sensor_gps sample each time)."""
ONBOARD_RATES_HZ = {HEARTBEAT: 1.0, TIMESYNC: 10.0, HIGHRES_IMU: 50.0, LOCAL_POSITION_NED: 30.0,
                    ATTITUDE: 100.0, ALTITUDE: 10.0, ODOMETRY: 30.0, ATTITUDE_QUATERNION: 50.0,
                    ATTITUDE_TARGET: 10.0, BATTERY_STATUS: 0.5, CURRENT_MODE: 0.5,
                    ESTIMATOR_STATUS: 1.0, EXTENDED_SYS_STATE: 5.0, GLOBAL_POSITION_INT: 50.0,
                    GPS_GLOBAL_ORIGIN: 1.0, GPS_RAW_INT: GPS_RATE_HZ, HOME_POSITION: 0.5,
                    PING: 1.0, POSITION_TARGET_LOCAL_NED: 10.0, SCALED_PRESSURE: 1.0,
                    SERVO_OUTPUT_RAW: 10.0, SYS_STATUS: 5.0, SYSTEM_TIME: 1.0, VFR_HUD: 10.0,
                    VIBRATION: 0.5}
API_INTERVALS_US = {mid: int(1e6 / hz) for mid, hz in ONBOARD_RATES_HZ.items()}
"""Default stream intervals of the API link (PX4 mode ONBOARD), simulated us."""
NORMAL_RATES_HZ = {HEARTBEAT: 1.0, ALTITUDE: 1.0, ATTITUDE: 15.0, ATTITUDE_QUATERNION: 10.0,
                   ATTITUDE_TARGET: 2.0, BATTERY_STATUS: 0.5, CURRENT_MODE: 0.5,
                   ESTIMATOR_STATUS: 0.5, EXTENDED_SYS_STATE: 1.0, GLOBAL_POSITION_INT: 5.0,
                   GPS_GLOBAL_ORIGIN: 1.0, GPS_RAW_INT: 5.0, HOME_POSITION: 0.5,
                   LOCAL_POSITION_NED: 1.0, PING: 0.1, POSITION_TARGET_LOCAL_NED: 1.5,
                   SCALED_PRESSURE: 1.0, SERVO_OUTPUT_RAW: 1.0, SYS_STATUS: 1.0, VFR_HUD: 4.0,
                   VIBRATION: 0.1, DEBUG_VECT: 10.0}
# The GCS link (PX4 mode NORMAL): HIGHRES_IMU, ODOMETRY, TIMESYNC and SYSTEM_TIME exist (PX4 has
# the streams, so SET_MESSAGE_INTERVAL is ACCEPTED) but are off until asked for (0); DEBUG_VECT
# "TOOL_F" mirrors the tool force for GCS tools that cannot decode TOOL_WRENCH (the plant's
# addition, 10 Hz).
GCS_INTERVALS_US = {mid: int(1e6 / hz) for mid, hz in NORMAL_RATES_HZ.items()}
GCS_INTERVALS_US.update({HIGHRES_IMU: 0, ODOMETRY: 0, TIMESYNC: 0, SYSTEM_TIME: 0})
"""Default stream intervals of the GCS link (0 = off until SET_MESSAGE_INTERVAL asks)."""

# The caps. PX4's set_message_interval has no explicit cap (mavlink_receiver.cpp); a stream sends
# only when its topic has a new sample (mavlink_stream.cpp: send() false without one), so the rate
# obtained is min(requested, topic rate). ODOMETRY's topic vehicle_odometry is published once per
# EKF prediction (src/modules/ekf2/EKF2.cpp; ImuDownSampler: round(EKF2_PREDICT_US / IMU
# interval) IMU samples, here `[plant] ekf_rate_hz`); GPS_RAW_INT once per GPS sample; every
# other message at most once per physics step (the plant's IMU and state are new each step).
# The plant steps in ticks (`tick_steps`): the largest divisor of the ODOMETRY period that is no
# longer than the fastest stream on any link, so every stream gets its rate and ODOMETRY stays
# exactly periodic; in lockstep only a tick that sends ODOMETRY waits for the setpoint.
EKF_CAPPED = (ODOMETRY,)
GPS_CAPPED = (GPS_RAW_INT,)          # at most one per SITL GPS sample (GPS_RATE_HZ)


def tick_steps(odometry_steps_n: int, fastest_us: float, physics_rate_hz: int) -> int:
    """Physics steps per plant tick: the largest divisor of the ODOMETRY period (in steps) not
    longer than the fastest stream interval (us, rounded to steps, at least one step)."""
    n_fast = max(1, int(round(fastest_us * physics_rate_hz / 1e6)))
    if n_fast >= odometry_steps_n:
        return odometry_steps_n
    for d in range(n_fast, 0, -1):
        if odometry_steps_n % d == 0:
            return d
    return 1


def odometry_steps(interval_us: float, physics_rate_hz: int, ekf_rate_hz: float) -> int:
    """Physics steps per control period for an ODOMETRY interval (us): the interval rounded to
    whole physics steps, never shorter than the EKF's output interval nor one step."""
    n = int(round(interval_us * physics_rate_hz / 1e6))
    n_ekf = int(math.ceil(physics_rate_hz / ekf_rate_hz - 1e-9))
    return max(n, n_ekf, 1)


def severity_level(severity: int) -> str:
    """MAV_SEVERITY -> foxglove.Log level name."""
    if severity <= 1:
        return "fatal"
    if severity <= 3:
        return "error"
    if severity == 4:
        return "warning"
    if severity <= 6:
        return "info"
    return "debug"


class StreamIntervals:
    """One link's stream schedule: default and current interval per message (simulated us, 0 =
    off), the next due time of each, the earliest of them (`next_any`, -1 = unknown), the
    control period (`period_us`: what is due before t + period_us goes out in the bundle of t)
    and the shortest interval per message (`min_us`: the caps above)."""

    def _init_streams(self, intervals: dict, period_us: int, min_us: dict | None = None) -> None:
        self.period_us = period_us
        self.defaults = {mid: (period_us if iv < 0 else iv) for mid, iv in intervals.items()}
        self.intervals = dict(self.defaults)
        self.min_us = dict(min_us or {})
        self.next_due: dict[int, int] = {}
        self.next_any = -1            # earliest next_due of the link's streams (-1: unknown)
        self._streamed()

    def _streamed(self) -> None:
        """`streamed`: the ids of STREAM_ORDER the per-step publish looks at (HEARTBEAT and the
        streams that are on), in that order; kept by `set_interval` (every interval change but
        the ODOMETRY period's, which stays on)."""
        iv = self.intervals
        self.streamed = tuple(mid for mid in STREAM_ORDER
                              if mid == HEARTBEAT or iv.get(mid, 0) > 0)

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """PX4's MavlinkReceiver::set_message_interval (mavlink_receiver.cpp): HEARTBEAT and ids
        this link has no stream for -> False (MAV_RESULT_FAILED); interval < 0 removes the stream,
        0 restores the mode's default, > 0 sets it (us, at least `min_us` of the message) ->
        True (ACCEPTED, also when capped: PX4 does not say)."""
        if msg_id == HEARTBEAT or msg_id not in self.defaults or not math.isfinite(interval_us):
            return False
        if interval_us < -0.00001:
            self.intervals[msg_id] = 0
        elif interval_us > 0.00001:
            self.intervals[msg_id] = max(int(interval_us), self.min_us.get(msg_id, 1))
        else:
            self.intervals[msg_id] = self.defaults[msg_id]
        self.next_due.pop(msg_id, None)
        self.next_any = -1
        self._streamed()
        return True


def message_builders(mod, counters: dict, home, core=None, sysid: int = 1) -> dict:
    """message id -> (pymavlink class, builder: telemetry -> constructor arguments, or None
    when PX4 would not send the message now), the fields by wire.wire. SYS_STATUS counts the
    bad datagrams of `counters` as communication errors; the global position and home messages
    use `home` (sitl_plant.endpoint.home.HomePosition: the home and its projection); the motor
    outputs, the position controller's setpoint and the user's intended mode come from `core`
    (a PlantCore; None: not available, those messages are not built)."""
    m = mod
    proj = home.proj
    ping_seq = [0]
    accel_sigma = core.mission.sensors.accel_noise_m_s2 if core is not None else 0.0

    def altitude(tel):
        return wire.altitude(tel, proj, home)

    def vfr_hud(tel):
        return wire.vfr_hud(tel, proj)

    def scaled_pressure(tel):
        return wire.scaled_pressure(tel, proj)

    ref_us = [None]              # when the origin was set (vehicle_local_position.ref_timestamp)

    def gps_global_origin(tel):
        if ref_us[0] is None and tel.estimate_valid:
            ref_us[0] = tel.t_us
        return wire.gps_global_origin(tel, proj, ref_us[0])

    def vibration(tel):
        return wire.vibration(tel, accel_sigma)

    def ping(tel):
        ping_seq[0] += 1
        return wire.ping(tel, ping_seq[0] - 1)

    def servo_output_raw(tel):
        return wire.servo_output_raw(tel, core.motor_outputs())

    def position_target_local_ned(tel):
        return wire.position_target_local_ned(tel, core.position_setpoint(tel.quaternion_wxyz))

    def current_mode(tel):
        return wire.current_mode(tel, core.intended_custom_mode())

    def sys_status(tel):
        return wire.sys_status(tel, counters["garbage"] + counters["truncated"])

    def global_position_int(tel):
        return wire.global_position_int(tel, proj, home)

    def gps_raw_int(tel):
        return wire.gps_raw_int(tel, proj)

    def home_position(tel):
        return wire.home_position(tel, home)

    b = {
        HEARTBEAT: (m.MAVLink_heartbeat_message, wire.heartbeat),
        SYS_STATUS: (m.MAVLink_sys_status_message, sys_status),
        EXTENDED_SYS_STATE: (m.MAVLink_extended_sys_state_message, wire.extended_sys_state),
        TOOL_WRENCH: (m.MAVLink_tool_wrench_message, wire.tool_wrench),
        HIGHRES_IMU: (m.MAVLink_highres_imu_message, wire.highres_imu),
        ATTITUDE_QUATERNION: (m.MAVLink_attitude_quaternion_message, wire.attitude_quaternion),
        LOCAL_POSITION_NED: (m.MAVLink_local_position_ned_message, wire.local_position_ned),
        DEBUG_VECT: (m.MAVLink_debug_vect_message, wire.debug_vect),
        ATTITUDE_TARGET: (m.MAVLink_attitude_target_message, wire.attitude_target),
        ODOMETRY: (m.MAVLink_odometry_message, wire.odometry),
        GLOBAL_POSITION_INT: (m.MAVLink_global_position_int_message, global_position_int),
        GPS_RAW_INT: (m.MAVLink_gps_raw_int_message, gps_raw_int),
        HOME_POSITION: (m.MAVLink_home_position_message, home_position),
        AUTOPILOT_VERSION: (m.MAVLink_autopilot_version_message,
                            lambda tel: wire.autopilot_version(tel, sysid)),
        TIMESYNC: (m.MAVLink_timesync_message, wire.timesync_request),
        ATTITUDE: (m.MAVLink_attitude_message, wire.attitude),
        ALTITUDE: (m.MAVLink_altitude_message, altitude),
        VFR_HUD: (m.MAVLink_vfr_hud_message, vfr_hud),
        ESTIMATOR_STATUS: (m.MAVLink_estimator_status_message, wire.estimator_status),
        BATTERY_STATUS: (m.MAVLink_battery_status_message, wire.battery_status),
        SYSTEM_TIME: (m.MAVLink_system_time_message, wire.system_time),
        PING: (m.MAVLink_ping_message, ping),
        SCALED_PRESSURE: (m.MAVLink_scaled_pressure_message, scaled_pressure),
        VIBRATION: (m.MAVLink_vibration_message, vibration),
        GPS_GLOBAL_ORIGIN: (m.MAVLink_gps_global_origin_message, gps_global_origin),
    }
    if core is not None:
        b[SERVO_OUTPUT_RAW] = (m.MAVLink_servo_output_raw_message, servo_output_raw)
        b[POSITION_TARGET_LOCAL_NED] = (m.MAVLink_position_target_local_ned_message,
                                        position_target_local_ned)
        b[CURRENT_MODE] = (m.MAVLink_current_mode_message, current_mode)
    return b


class Streams:
    """PlantServer's sending side (a mixin): events as STATUSTEXT, the per-step publish of the
    due telemetry, queueing into each link's outbox (the bundle; `Link.flush` sends it)."""

    def _message(self, mid: int, tel):
        """Message `mid` built from `tel`, as a pymavlink object (replies, REQUEST_MESSAGE), or
        None when PX4 has nothing to send (no valid home, no global position yet)."""
        cls, builder = self._build[mid]
        args = builder(tel)
        return None if args is None else cls(*args)

    def _emit(self, ev: Event) -> None:
        """An event: STATUSTEXT on every link (not the log-only ones, wire.log_only), and the
        recorder's /events."""
        if self.recorder is not None:
            self.recorder.event(ev.t_us * 1000, severity_level(ev.severity), ev.name, ev.text)
        if wire.log_only(ev.name, ev.text):
            return
        for lk in self.links:
            for msg in self._statustext(ev.severity, ev.text):
                self._queue(lk, msg)

    def _statustext(self, severity: int, text: str):
        chunks = wire.statustext_chunks(text)
        if len(chunks) == 1:
            return [self.mod.MAVLink_statustext_message(severity, chunks[0], 0, 0)]
        self._statustext_id = self._statustext_id % 65535 + 1
        return [self.mod.MAVLink_statustext_message(severity, c, self._statustext_id, i)
                for i, c in enumerate(chunks)]

    def _publish(self, force_all: bool = False) -> None:
        """Queue the due telemetry of t_us on every link and send one datagram per link."""
        prof = self._prof
        stats = self.stats
        tel = self.core.telemetry()
        self._tel = tel
        self.home.update(tel)             # commander's home position (home.py)
        if prof:
            stats.lap("core")
        t = tel.t_us
        built: dict = {}           # message id -> (args, json): built once for all links
        hb_state = (tel.state_seq, tel.system_status)
        if self.sensor is not None:          # the F/T sample first: complete when ODOMETRY comes
            self._publish_sensor(tel, force_all)
        for lk in self.links:
            hb_now = hb_state != lk.hb_state
            horizon = t + lk.period_us           # what is due before the next bundle goes now
            if not (force_all or hb_now) and 0 <= horizon <= lk.next_any:
                if lk.outbox:                       # nothing due: only the pending replies
                    self._flush(lk)
                continue
            iv = lk.intervals
            nd = lk.next_due
            soonest = None
            for mid in lk.streamed:           # STREAM_ORDER's ids that are on, and HEARTBEAT
                interval = iv.get(mid, 0)
                if mid == HEARTBEAT and (hb_now or force_all):
                    self._queue_built(lk, mid, tel, built)
                    nd[mid] = t + (interval if interval > 0 else 1_000_000)
                elif interval <= 0:
                    if mid != HEARTBEAT:
                        continue
                else:
                    due = nd.get(mid, t)
                    if force_all:                       # boot bundle (again): everything, now
                        self._queue_built(lk, mid, tel, built)
                        nd[mid] = t + interval
                    elif horizon > due:
                        self._queue_built(lk, mid, tel, built)
                        nxt = due + interval
                        nd[mid] = nxt if nxt > t else t + interval
                nxt = nd.get(mid, -1)
                if soonest is None or nxt < soonest:
                    soonest = nxt
            lk.next_any = -1 if soonest is None else soonest
            self._flush(lk)

    def _publish_sensor(self, tel, force_all: bool) -> None:
        """The F/T sensor device's datagram for t: its HEARTBEAT (1 Hz) and TOOL_WRENCH (the
        latest sample, `[sensors] force_sensor_rate_hz` or once per control period) when due."""
        sl = self.sensor
        t = tel.t_us
        horizon = t + sl.period_us
        nd = sl.next_due
        for mid in SENSOR_ORDER:
            interval = sl.intervals[mid]
            due = nd.get(mid, t)
            if interval > 0 and (force_all or horizon > due):
                if mid == HEARTBEAT:
                    mav = sl.mav
                    sl.outbox.append(self._sensor_hb.pack(mav))
                    mav.seq = (mav.seq + 1) % 256
                    sl.last_hb_wall = time.monotonic()
                    self.counters["packets_out"] += 1
                else:
                    self._queue_args(sl, mid, [wire.tool_wrench(tel), None])
                nxt = due + interval
                nd[mid] = nxt if nxt > t and not force_all else t + interval
        self._flush(sl)

    def _queue_built(self, lk, mid: int, tel, built: dict) -> None:
        """Queue message `mid` built from `tel` (once per publish, shared by the links)."""
        b = built.get(mid)
        if b is None:
            b = built[mid] = [self._build[mid][1](tel), None]
        if b[0] is None:                  # None: PX4 would not send it now (not valid)
            return
        if mid == GPS_GLOBAL_ORIGIN:
            # streams/GPS_GLOBAL_ORIGIN.hpp: sent once the origin is valid and then only when
            # it changes (or on REQUEST_MESSAGE, commands.py), not at the stream's rate
            if getattr(lk, "origin_sent", None) == b[0][:3]:
                return
            lk.origin_sent = b[0][:3]
        self._queue_args(lk, mid, b)

    def _queue_args(self, lk, mid: int, b: list) -> None:
        """Queue one message given as [constructor args, log JSON or None] (the JSON is filled in
        by the first link that logs it). Unsigned links frame it with wire.fastlink (the same
        bytes as pymavlink's pack), signed ones through pymavlink."""
        mav = lk.mav
        args = b[0]
        sp = self._specs[mid]
        if lk.fast:
            raw = self._frame(sp.payload(args), mid, sp.extra, mav.seq, mav.srcSystem,
                              mav.srcComponent)
        else:
            raw = sp.cls(*args).pack(mav)
        lk.outbox.append(raw)
        mav.seq = (mav.seq + 1) % 256
        self.counters["packets_out"] += 1
        if mid == ODOMETRY:
            lk.bundle_odometry_us = lk.last_odometry_us = self._tel.t_us
            if lk is self.api:
                self._sent_odometry = True
        elif mid == HEARTBEAT:
            lk.last_hb_wall = time.monotonic()
            tel = self._tel
            lk.hb_state = (tel.state_seq, tel.system_status)
        prof = self._prof
        if prof:
            self.stats.lap("encode")
        rj = self._record_json
        if rj is not None:                     # runlog.log.LogWriter: encoded once
            data = b[1]
            if data is None:
                data = b[1] = self._encode(sp.record(args))
            rj(self._out_topic[mid], self.core.t_us * 1000, data)
            if prof:
                self.stats.lap("log")
        elif self.recorder is not None:        # a plain record/event recorder
            self.recorder.record(self._out_topic[mid], self.core.t_us * 1000, sp.record(args))

    def _queue(self, lk, msg) -> None:
        mav = lk.mav
        lk.outbox.append(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
        self.counters["packets_out"] += 1
        if msg.id == ODOMETRY:
            lk.bundle_odometry_us = msg.time_usec
        elif msg.id == HEARTBEAT:
            lk.last_hb_wall = time.monotonic()
            tel = self._tel
            lk.hb_state = (tel.state_seq, tel.system_status)
        if self.recorder is not None:
            self.recorder.record(f"/mavlink/out/{msg.msgname}", self.core.t_us * 1000,
                                 plain_dict(msg))
