"""The offboard MAVLink client: the shell around `offboard.core.OffboardCore` (docs/WIRE.md).

`OffboardClient` owns the autopilot's UDP socket and the F/T sensor's, answers every ODOMETRY
sample with one SET_ATTITUDE_TARGET stamped with its time (lockstep is exact), sends the core's
requests as COMMAND_LONG and supervises the link on the wall clock; its docstring has the rules.
DEVNOTES "Link faults and latency" (the client's side), "Telemetry as PX4's onboard link" and
"The compiled fast paths" (its speed) have the rest.
"""

from __future__ import annotations

import math
import struct
import signal
import socket
import sys
import time
from dataclasses import dataclass, field
from typing import NamedTuple

from aerotool.wire import px4, wire
from aerotool.wire.fastlink import Codec, split
from aerotool.offboard.px4_model import rate_at_stamp
from aerotool.wire.perf import Stats

from .predictor import MAX_PREDICT_S, flown_sample  # noqa: F401 (MAX_PREDICT_S: its home)

PLANT_LOSS_S = 3.0           # wall-clock seconds without an autopilot HEARTBEAT
OWN_STALL_S = 0.25           # a datagram's handling longer than this (a first-use compile, a
                             # swap): the plant's silence meanwhile is not counted as its loss
RECV_TIMEOUT_S = 0.2         # the loop's checks (plant loss, stop) run at least this often
ABORT_TAIL_S = 2.0           # after an abort: keep answering samples this long (telemetry time)
#                              once the autopilot shows it left OFFBOARD, so the log shows the
#                              failsafe mode flying the vehicle
ABORT_CONFIRM_S = 5.0        # ... and stop waiting for that after this (telemetry time)
STOP_TIMEOUT_S = 20.0        # wall-clock bound on a clean stop (land, disarm) after Ctrl-C/SIGTERM
TELEMETRY_INVALID_S = 1.0    # ODOMETRY arriving but every sample rejected (non-finite, absurd)
#                              for this long (wall): abort with one line instead of going silent
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN = 49
MAV_RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED",
                    4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED"}
UNREAD_STREAMS = (31, 32, 1, 83, 105, 242, 33, 24, 30, 141, 74, 36, 85, 147, 436, 2, 4, 29,
                  241, 49, 111)
"""Streams the controller never reads, turned off on its link (SET_MESSAGE_INTERVAL -1, as a PX4
offboard client may; docs/WIRE.md): ATTITUDE_QUATERNION, LOCAL_POSITION_NED, SYS_STATUS,
ATTITUDE_TARGET, HIGHRES_IMU, HOME_POSITION, GLOBAL_POSITION_INT, GPS_RAW_INT, ATTITUDE,
ALTITUDE, VFR_HUD, SERVO_OUTPUT_RAW, POSITION_TARGET_LOCAL_NED,
BATTERY_STATUS, CURRENT_MODE, SYSTEM_TIME, PING, SCALED_PRESSURE, VIBRATION, GPS_GLOBAL_ORIGIN,
TIMESYNC (PX4's ONBOARD set, mavlink_main.cpp). The plant's GCS link still
streams most of them (and they are in the log from there)."""
ESTIMATOR_STATUS_INTERVAL_US = 100_000
"""ESTIMATOR_STATUS asked for at 10 Hz (PX4's ONBOARD set streams it at 1 Hz)."""
ESTIMATOR_POSITION_BITS = ((8, "POS_HORIZ_REL"), (32, "POS_VERT_ABS"))
"""(bit, name) of the ESTIMATOR_STATUS flags the flown estimate needs (MAVLink's
ESTIMATOR_POS_HORIZ_REL, ESTIMATOR_POS_VERT_ABS)."""
ESTIMATOR_POSITION_FLAGS = sum(bit for bit, _ in ESTIMATOR_POSITION_BITS)
"""ESTIMATOR_STATUS flags the flown estimate needs: ESTIMATOR_POS_HORIZ_REL and
ESTIMATOR_POS_VERT_ABS. PX4 (Ekf::get_ekf_soln_status) clears POS_VERT_ABS the moment no height
source is fused (isVerticalAidingActive), e.g. when EKF2 stops external vision: from then on
its position is dead reckoning (docs/DEVNOTES.md). Once both were seen, losing either in flight
aborts the mission (hold, one line)."""
PUSH_PHASES = ("approach", "force", "retreat")
"""[task] phases that touch the surface: only a mission with one of them needs the F/T sensor."""
HANDOVER_REQUESTS = ("hold", "land")
"""Requests that leave OFFBOARD for a mode of the autopilot's own: each is preceded by the
hand-over setpoint (`OffboardClient._handover`)."""
SENSOR_WAIT_S = 3.0          # wall: the F/T sensor's HEARTBEAT or TOOL_WRENCH must come by then
HOLD_CONFIRM_S = 2.0         # wall: no sensor -> "hold" sent, its HEARTBEAT awaited this long
SENSOR_PORT_OFFSET = px4.FT_CLIENT_PORT - px4.CLIENT_API_PORT   # the sensor's port: ours + 1000


MAX_TIME_US = wire.MAX_TIME_US     # the wire rules (validity, quaternion repair): wire.wire


def _odometry_ok(msg) -> bool:
    """A usable ODOMETRY (wire.wire.odometry_ok of its fields)."""
    return wire.odometry_ok(msg.time_usec, (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz,
                                            msg.rollspeed, msg.pitchspeed, msg.yawspeed), msg.q)


class _Odometry(NamedTuple):
    """The ODOMETRY fields the controller reads (what `_handle` keeps of a pymavlink message)."""
    time_usec: int
    x: float
    y: float
    z: float
    q: tuple
    vx: float
    vy: float
    vz: float
    rollspeed: float
    pitchspeed: float
    yawspeed: float


_ODO_FIELDS = ["time_usec", "x", "y", "z", "q", "vx", "vy", "vz", "rollspeed", "pitchspeed",
               "yawspeed"]
_ODO_HEAD = struct.Struct("<Q13f")
_WRENCH = struct.Struct("<Q3f3f")
# the messages `_handle` uses; everything else is counted (after its CRC check) and dropped
_READ_IDS = {0, 245, 77, 253, 331, 60150, 111, 22, 49}   # HEARTBEAT, EXT_SYS_STATE, COMMAND_ACK,
                                            # STATUSTEXT, ODOMETRY, TOOL_WRENCH, TIMESYNC, PARAM_VALUE,
#                                             GPS_GLOBAL_ORIGIN
TIMESYNC_EVERY = 25
"""A TIMESYNC request with every this many samples (10 Hz at 250 Hz): ts1 = the sample's stamp,
so the autopilot's answer gives the setpoint latency directly (offboard.predictor)."""


def accel_default() -> bool:
    """The compiled steady step (offboard.kernels) unless AEROTOOL_NUMBA=0 (mission.jit)."""
    from aerotool.mission.jit import ENABLED
    return ENABLED


class PortsBusy(Exception):
    """A port the offboard listens on is taken (exit code wire.px4.EXIT_PORTS_BUSY)."""


class LinkError(Exception):
    """The link failed in a way the user must hear about (one line)."""


def parse_connect(url: str) -> tuple[str, int]:
    """`udpin:HOST:PORT` or `udpin://HOST:PORT` -> (host, port)."""
    u = url.strip()
    for prefix in ("udpin://", "udpin:", "udp://", "udp:"):
        if u.startswith(prefix):
            u = u[len(prefix):]
            break
    else:
        raise ValueError(f"--connect {url!r}: expected udpin:HOST:PORT, e.g. udpin:0.0.0.0:14540")
    host, _, port = u.rpartition(":")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"--connect {url!r}: expected a port number after the host") from None
    if not host or not 0 < p < 65536:
        raise ValueError(f"--connect {url!r}: expected udpin:HOST:PORT with a port in 1..65535")
    return host, p


@dataclass
class _Link:
    """What the client knows of the autopilot from its messages."""
    armed: bool = False
    mode: str | None = None
    landed: bool = True
    system_status: int = 0
    last_heard_wall: float = 0.0
    seen_autopilot: bool = False
    wrench_time_us: int | None = None
    force_frd_n: tuple = (0.0, 0.0, 0.0)
    torque_frd_nm: tuple = (0.0, 0.0, 0.0)
    odometry: object = None
    bad_since_wall: float | None = None   # first rejected ODOMETRY since the last valid one
    bad_odometry_run: int = 0             # rejected ODOMETRY samples since the last valid one
    last_step_t_us: int = -1
    sensor_heard_wall: float = 0.0        # the F/T sensor's last HEARTBEAT / TOOL_WRENCH (wall)
    statustexts: list = field(default_factory=list)


class OffboardClient:
    """One offboard session over UDP. `run()` returns the process exit code.

    It owns a UDP socket for the autopilot (`udpin:0.0.0.0:14540` by default), parses with the
    dialect's `parse_buffer`, waits for the autopilot's HEARTBEAT, asks for the telemetry rates it
    needs, and then answers every ODOMETRY sample with one SET_ATTITUDE_TARGET stamped with that
    sample's time (`time_boot_ms`), so lockstep is exact. Commands the core asks for (arm, modes) go
    out as COMMAND_LONG; rejections are reported with the autopilot's STATUSTEXT reason and retried
    by the core.

    The F/T sensor is its own MAVLink device (sysid 1, compid 158) on a second socket (the API port
    + 1000 by default, `sensor_connect`), read without blocking before each control step; the client
    locks onto its address like onto the autopilot's and builds the Sample's wrench from its
    TOOL_WRENCH only. Nothing is flown before the sensor is heard; not within SENSOR_WAIT_S: "hold",
    one line, exit 1. The ODOMETRY rate is asked for at `[controller] telemetry_rate_hz`; the
    control period is the measured ODOMETRY interval (offboard.period), a refused or capped rate one
    warning.

    Control runs on telemetry time only. The wall clock is used for link supervision alone: neither
    a HEARTBEAT nor a valid ODOMETRY from the autopilot for `PLANT_LOSS_S` means the plant is lost
    (one line, exit 1); ODOMETRY counts so that a lossy link does not fake a loss of the 1 Hz
    HEARTBEAT. ODOMETRY that keeps arriving but is rejected by every check (`_odometry_ok`) for
    `TELEMETRY_INVALID_S` is an abort too (one line, exit 1): the HEARTBEAT alone would keep the
    link "alive" while the controller answers nothing. SIGHUP (a closed terminal, or `aerotool fly`
    gone, wire.lifeline) stops at once (exit 129): there is nobody left to land for.

    Samples are answered once each, in time order: an ODOMETRY not newer than the last one answered
    (a duplicate or a reordered datagram) and a TOOL_WRENCH older than the one held are dropped and
    counted (`stale_telemetry`). The plant's lockstep under link faults relies on this rule.

    Speed (issue 6): the streams the controller never reads are turned off on its link
    (UNREAD_STREAMS; the GCS link still has them); the socket blocks in one receive with a kernel
    timeout (RECV_TIMEOUT_S) instead of select + non-blocking drains; on an unsigned link ODOMETRY
    and TOOL_WRENCH are CRC-checked and decoded with `wire.fastlink`, unread messages only
    counted after their CRC check, the rest through pymavlink; SET_ATTITUDE_TARGET is framed with
    pymavlink's bytes; the core runs its compiled steady steps (OffboardCore(accel=True),
    AEROTOOL_NUMBA=0 for the reference). Every packet gets its own MAVLink sequence number. At start
    the client sends one HEARTBEAT to where a PX4 SITL autopilot listens (our port + 40), so a
    lockstep plant that booted first answers with its boot bundle at once.
    """

    def __init__(self, mission, *, connect: str = "udpin:0.0.0.0:14540", recorder=None,
                 progress=None, signing_key: bytes | None = None,
                 sensor_connect: str | None = None, log_estimate: bool = False,
                 sim_sync: bool = False, odometry_rates: str = "instant"):
        from aerotool.offboard.core import OffboardCore
        from aerotool.wire import dialect

        self.mission = mission
        self.log_estimate = bool(log_estimate) and recorder is not None
        self.sim_sync = bool(sim_sync)
        # "mean": ODOMETRY's body rates are the mean over the estimator's period ending at the
        # stamp (real PX4: offboard.px4_model.rate_at_stamp); "instant": the rate at the stamp
        # (the replica). _rate_cache: (stamp us, its mean, the rate at the stamp).
        if odometry_rates not in ("instant", "mean"):
            raise ValueError(f"odometry_rates: expected 'instant' or 'mean', got {odometry_rates!r}")
        self.rates_mean = odometry_rates == "mean"
        self._rate_cache = None
        # the F/T sensor is required only by a mission that pushes (a hybrid phase)
        self.needs_sensor = any(ph in PUSH_PHASES for ph in mission.task.phases)
        self.core = OffboardCore(mission, accel=accel_default())
        self.recorder = recorder
        self.progress = progress
        self.mav_mod = dialect.module()
        self.mav = self.mav_mod.MAVLink(None, srcSystem=px4.OFFBOARD_SYSID,
                                        srcComponent=px4.OFFBOARD_COMPID)
        self.mav.robust_parsing = True
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.link_id = 1
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = 1
        host, port = parse_connect(connect)
        self._listen = (host, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as e:
            raise PortsBusy(f"cannot listen on {host}:{port}: {e.strerror}") from None
        # a blocking receive with a kernel timeout: one system call per datagram (no select,
        # no EAGAIN at the end of a drain); run() wakes at least every RECV_TIMEOUT_S
        try:
            self.sock.setblocking(True)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO,
                                 struct.pack("ll", 0, int(RECV_TIMEOUT_S * 1e6)))
        except (OSError, AttributeError, struct.error):
            self.sock.settimeout(RECV_TIMEOUT_S)
        # the F/T sensor: its own device, its own socket (read without blocking before each
        # control step: on loopback its datagram for t_k is in before the autopilot's t_k bundle)
        if sensor_connect is None:
            shost, sport = host, port + SENSOR_PORT_OFFSET
        else:
            shost, sport = parse_connect(sensor_connect)
        self._sensor_listen = (shost, sport)
        self.sensor_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sensor_sock.bind((shost, sport))
        except OSError as e:
            self.sock.close()
            self.sensor_sock.close()
            raise PortsBusy(f"cannot listen for the force sensor on {shost}:{sport}: "
                            f"{e.strerror}") from None
        self.sensor_sock.setblocking(False)
        self.sensor_mav = self.mav_mod.MAVLink(None, srcSystem=px4.OFFBOARD_SYSID,
                                               srcComponent=px4.OFFBOARD_COMPID)
        self.sensor_mav.robust_parsing = True
        self.sensor_peer = None                  # the sensor device's address, once heard
        from aerotool.offboard.period import PeriodMeter
        self.meter = PeriodMeter(mission.controller.telemetry_rate_hz)
        self.core.set_period(self.meter.period_s)
        self.interval_requests: list[int] = []   # message ids of the SET_MESSAGE_INTERVALs sent
        self.px4_values: dict[str, float] = {}   # PX4 parameters read from the autopilot
        self.peer = None
        self.autopilot_sysid: int | None = None   # from the first autopilot HEARTBEAT (PX4
        #                                           SITL instance N is N + 1; any MAV_SYS_ID)
        self.sensor_sysid: int | None = None      # from the sensor's first HEARTBEAT / sample
        self.origin_offset_ned_m = (0.0, 0.0, 0.0)   # PX4's EKF origin in the mission frame
        self.link = _Link()
        self.outbox: list[bytes] = []
        self.stop_requested = False
        self.stop_signal = "SIGINT"              # the signal that asked for the stop
        self.hangup = False                      # SIGHUP / parent gone: stop at once
        self.outcome: str | None = None
        self.outcome_t_us: int | None = None     # sample time of the outcome
        self.left_offboard_t_us: int | None = None   # after an abort: the failsafe mode seen
        self.estimator_flags_ok: int | None = None   # ESTIMATOR_STATUS flags once positioned
        self.last_hold_req_us = -10**12
        self.control_period_us = int(round(1e6 / mission.controller.telemetry_rate_hz))
        self.max_t_us = int(mission.run.max_duration_s * 1e6)
        self.last_hb_sent_t_us = -10**12
        self.rates_requested = False
        self.pending_cmd: dict[int, str] = {}
        self.counters = {"packets_in": 0, "bad_packets": 0, "bad_telemetry": 0,
                         "stale_telemetry": 0, "timesync_answers": 0,
                         "foreign_datagrams": 0, "setpoints_out": 0,
                         "commands_out": 0, "datagrams_pymavlink": 0,
                         "sensor_datagrams": 0, "sensor_foreign_datagrams": 0,
                         "handover_setpoints": 0}
        self.handover_t_us = -1          # the control step whose hand-over setpoint is sent
        self.last_thrust_norm = math.nan   # the thrust of the last rate setpoint sent
        # the hot path (unsigned links): wire.fastlink decodes ODOMETRY / TOOL_WRENCH and frames
        # SET_ATTITUDE_TARGET with pymavlink's exact bytes; anything else goes through pymavlink
        m = self.mav_mod
        self.codec = Codec(m)
        self.fast = signing_key is None
        odo = m.MAVLink_odometry_message
        if (list(odo.ordered_fieldnames[:11]) != _ODO_FIELDS
                or not odo.unpacker.format.startswith(("<Q13f", "<Qfff4fffffff"))
                or m.MAVLink_tool_wrench_message.unpacker.format != "<Q3f3f"):
            self.fast = False      # a dialect we do not know: pymavlink for everything
        self._sp_spec = self.codec.spec(m.MAVLink_set_attitude_target_message)
        self._odo_extra = bytes([odo.crc_extra])
        self._wrench_extra = bytes([m.MAVLink_tool_wrench_message.crc_extra])
        from aerotool.offboard.predictor import LatencyEstimate, Predictor
        from aerotool.mission.model import G_M_S2
        self.latency = LatencyEstimate(self.control_period_us)
        self.predictor = (Predictor(mission.vehicle.mass_kg, G_M_S2, mission.vehicle.max_thrust_n,
                                    self.control_period_us,
                                    drag_n_s_m=mission.vehicle.drag_n_s_m)
                          if mission.controller.latency_compensation else None)
        self.samples_answered = 0
        self.stats = Stats("offboard")
        self._prof = self.stats.profile
        from aerotool.offboard.core import Sample
        self._Sample = Sample

    # ---------------------------------------------------------------- sending
    def _queue(self, msg) -> None:
        self.outbox.append(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256      # MAVLink: one sequence number per packet

    def _flush(self) -> None:
        if self.outbox and self.peer is not None:
            data = b"".join(self.outbox)
            prof = self._prof
            if prof:
                self.stats.lap("encode")
            try:
                self.sock.sendto(data, self.peer)
            except OSError:
                pass  # the plant is gone; plant-loss supervision reports it
            if prof:
                self.stats.lap("socket")
        self.outbox.clear()

    def _command(self, command: int, params: tuple, label: str) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self._queue(self.mav_mod.MAVLink_command_long_message(
            self._target(), px4.PLANT_COMPID, command, 0, *p))
        self.pending_cmd[command] = label
        self.counters["commands_out"] += 1

    def _target(self) -> int:
        """The autopilot's system id (its first HEARTBEAT's; PX4's default 1 before it)."""
        return self.autopilot_sysid if self.autopilot_sysid is not None else px4.PLANT_SYSID

    def _handover(self, t_us: int, thrust_norm: float) -> None:
        """Before a request that takes the vehicle out of OFFBOARD into one of the autopilot's
        own modes (HANDOVER_REQUESTS): one SET_ATTITUDE_TARGET with the attitude the autopilot
        estimates (its ODOMETRY's q) and the thrust of the step's rate setpoint, body rates
        ignored (wire.wire.handover_fields says why PX4 needs it). At most once per control
        step; only while the autopilot says OFFBOARD and armed."""
        lk = self.link
        if lk.mode != "OFFBOARD" or not lk.armed or lk.odometry is None \
                or self.handover_t_us == t_us:
            return
        args = wire.handover_fields(t_us, lk.odometry.q, thrust_norm, self._target())
        if args is None:
            return
        self.handover_t_us = t_us
        self._queue(self.mav_mod.MAVLink_set_attitude_target_message(*args))
        self.counters["handover_setpoints"] += 1

    def _request(self, what: str) -> None:
        if what in HANDOVER_REQUESTS:     # (a no-op when the step already sent it)
            self._handover(self.link.last_step_t_us, self.last_thrust_norm)
        if what == "arm":
            self._command(MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), "arm")
        elif what == "disarm":
            self._command(MAV_CMD_COMPONENT_ARM_DISARM, (0.0,), "disarm")
        elif what in ("offboard", "hold", "land"):
            name = what.upper()
            main, sub = px4.MODES[name]
            self._command(MAV_CMD_DO_SET_MODE,
                          (float(px4.BASE_MODE_CUSTOM_MODE_ENABLED), float(main), float(sub)),
                          f"mode {name}")
        else:
            raise ValueError(f"unknown request {what!r}")

    def _request_rates(self) -> None:
        """Ask for what the controller needs at the control rate (PX4 honours these per link)."""
        m = self.mav_mod
        interval_us = 1e6 / self.mission.controller.telemetry_rate_hz
        for msg_id, interval in ((m.MAVLINK_MSG_ID_ODOMETRY, interval_us),
                                 (m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, float(wire.EXT_SYS_STATE_INTERVAL_US)),
                                 (m.MAVLINK_MSG_ID_ESTIMATOR_STATUS,
                                  float(ESTIMATOR_STATUS_INTERVAL_US)),
                                 *((mid, -1.0) for mid in UNREAD_STREAMS)):
            self._command(MAV_CMD_SET_MESSAGE_INTERVAL, (float(msg_id), interval), "rates")
            self.interval_requests.append(msg_id)
        self.rates_requested = True
        self.meter.request()
        # where the autopilot's local frame starts (PX4 sends GPS_GLOBAL_ORIGIN on change only:
        # ask once; an autopilot without it answers UNSUPPORTED, said nowhere: _global_origin)
        self._command(MAV_CMD_REQUEST_MESSAGE, (float(MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN),),
                      "origin")

    def _request_px4_parameters(self) -> None:
        """Ask the autopilot for the PX4 parameters the offboard's model of its rate loop uses
        (offboard.px4_model.PARAM_NAMES, PARAM_REQUEST_READ by name): the offboard then uses what
        the autopilot runs, not what the mission file says (`_px4_parameter`)."""
        from . import px4_model as PM
        self._queue(self.mav_mod.MAVLink_param_request_read_message(
            self._target(), px4.PLANT_COMPID, b"COM_OBL_RC_ACT", -1))
        if not self.core.px4_loop:
            return
        for name in PM.PARAM_NAMES:
            self._queue(self.mav_mod.MAVLink_param_request_read_message(
                self._target(), px4.PLANT_COMPID, name.encode(), -1))

    def _px4_parameter(self, msg) -> None:
        """A PARAM_VALUE: once every parameter asked for is in, the autopilot's values replace
        the mission's in the core where they differ (one warning event naming them)."""
        import dataclasses
        from . import px4_model as PM
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(
            "ascii", errors="replace")
        name = name.rstrip("\x00")
        if name == "COM_OBL_RC_ACT":
            self._check_loss_action(msg)
            return
        if (name not in PM.PARAM_NAMES or name in self.px4_values
                or msg.param_type != self.mav_mod.MAV_PARAM_TYPE_REAL32):
            return
        self.px4_values[name] = float(msg.param_value)
        if len(self.px4_values) != len(PM.PARAM_NAMES):
            return
        mine = self.mission.px4
        diff = {n: v for n, v in self.px4_values.items() if wire.f32(getattr(mine, n)) != v}
        if not diff:
            return
        self.core.set_px4_parameters(
            dataclasses.replace(self.mission, px4=dataclasses.replace(mine, **diff)))
        self._event("warning", "px4_parameters", "the autopilot runs " + ", ".join(
            f"{n} {v:g} (mission {getattr(mine, n):g})" for n, v in sorted(diff.items()))
            + ": the offboard's model of PX4's rate loop uses the autopilot's values")

    LOSS_ACTIONS = {0: "Position mode", 1: "Altitude mode", 2: "Stabilized", 3: "Return",
                    4: "Land", 5: "Hold", 6: "Terminate", 7: "Disarm"}
    """COM_OBL_RC_ACT's values (PX4 commander_params.c)."""

    def _check_loss_action(self, msg) -> None:
        """COM_OBL_RC_ACT (PX4: what a lost offboard stream does) against the mission's
        `[plant] failsafe_action` (mission.model.COM_OBL_RC_ACT): a mismatch is said once (stderr and a
        warning event), the flight goes on. PX4 sends an INT32's bytes in the float (bytewise
        parameter encoding)."""
        if getattr(self, "_loss_action_checked", False):
            return
        self._loss_action_checked = True
        if msg.param_type == self.mav_mod.MAV_PARAM_TYPE_INT32:
            value = struct.unpack("<i", struct.pack("<f", msg.param_value))[0]
        else:
            value = int(round(msg.param_value))
        from aerotool.mission.model import COM_OBL_RC_ACT

        want = COM_OBL_RC_ACT[self.mission.plant.failsafe_action]
        if value != want:
            why = (f"the autopilot's COM_OBL_RC_ACT is {value} "
                   f"({self.LOSS_ACTIONS.get(value, 'unknown')}): a lost offboard stream gives "
                   f"that, not {self.LOSS_ACTIONS[want]} as [plant] failsafe_action = "
                   f"\"{self.mission.plant.failsafe_action}\" says; set COM_OBL_RC_ACT {want} "
                   f"(docs/px4.md)")
            self._event("warning", "autopilot_parameters", why)
            print(f"aerotool offboard: {why}", file=sys.stderr)

    # ---------------------------------------------------------------- receiving
    def _handle(self, msg) -> None:
        t = msg.get_type()
        if t == "BAD_DATA":
            self.counters["bad_packets"] += 1
            return
        self.counters["packets_in"] += 1
        src = msg.get_srcSystem()
        if self.autopilot_sysid is None:
            # the autopilot's system id: the first HEARTBEAT of an autopilot (compid 1, not
            # MAV_AUTOPILOT_INVALID); nothing else counts before it
            if (t != "HEARTBEAT" or msg.get_srcComponent() != px4.PLANT_COMPID
                    or msg.autopilot == self.mav_mod.MAV_AUTOPILOT_INVALID):
                return
            self.autopilot_sysid = src
        if src != self.autopilot_sysid:
            return
        lk = self.link
        if t == "ODOMETRY":
            self._odometry(msg)
        elif t == "HEARTBEAT":
            if msg.get_srcComponent() != px4.PLANT_COMPID:
                return
            lk.last_heard_wall = time.monotonic()
            lk.seen_autopilot = msg.autopilot == self.mav_mod.MAV_AUTOPILOT_PX4
            lk.armed = wire.armed(msg.base_mode)
            lk.mode = px4.mode_name(msg.custom_mode)
            lk.system_status = msg.system_status
        elif t == "EXTENDED_SYS_STATE":
            lk.landed = wire.is_landed(msg.landed_state)
        elif t == "GPS_GLOBAL_ORIGIN":
            self._global_origin(msg)
        elif t == "ESTIMATOR_STATUS":
            self._estimator_status(msg)
        elif t == "PARAM_VALUE":
            if msg.get_srcComponent() == px4.PLANT_COMPID:
                self._px4_parameter(msg)
        elif t == "COMMAND_ACK":
            if msg.command == MAV_CMD_SET_MESSAGE_INTERVAL and self.interval_requests:
                mid = self.interval_requests.pop(0)     # answered in order (PX4: synchronously)
                if mid == self.mav_mod.MAVLINK_MSG_ID_ODOMETRY and msg.result != 0:
                    self.meter.refused = True            # said once the rate is measured
            label = self.pending_cmd.pop(msg.command, None)
            if label and msg.result != 0 and label not in ("rates", "origin"):
                reason = lk.statustexts[-1] if lk.statustexts else ""
                self._event("warning", "command_rejected",
                            f"{label}: {MAV_RESULT_NAMES.get(msg.result, msg.result)}"
                            + (f" ({reason})" if reason else ""))
        elif t == "TIMESYNC":
            if msg.tc1 != 0 and msg.get_srcComponent() == px4.PLANT_COMPID:   # an answer
                if self.latency.add(msg.tc1, msg.ts1):
                    self.counters["timesync_answers"] += 1
                else:
                    self.counters["bad_telemetry"] += 1
        elif t == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            lk.statustexts.append(text.rstrip("\x00"))
            del lk.statustexts[:-8]
            self._statustext_whole(msg, lk.statustexts[-1])

    def _estimator_status(self, msg) -> None:
        """ESTIMATOR_STATUS: once its flags showed ESTIMATOR_POSITION_FLAGS, an armed flight
        whose estimator loses one of them is aborted: the estimate the controller flies (and
        pushes on) is no longer aided, it drifts (PX4's EKF2 dead-reckons on the IMU)."""
        flags = int(msg.flags)
        need = ESTIMATOR_POSITION_FLAGS
        if flags & need == need:
            self.estimator_flags_ok = flags
            return
        if self.estimator_flags_ok is None or self.outcome is not None or not self.link.armed:
            return
        lost = [name for bit, name in ESTIMATOR_POSITION_BITS if not flags & bit]
        t_us = self.link.last_step_t_us
        self.outcome = (f"aborted: the autopilot's estimator lost its position aiding at "
                        f"t = {t_us * 1e-6:.3f} s (ESTIMATOR_STATUS flags "
                        f"0x{self.estimator_flags_ok:x} -> 0x{flags:x}: no "
                        f"{' / '.join(lost)}); not flying on a dead-reckoned estimate")
        self.outcome_t_us = t_us
        self._request("hold")
        self.last_hold_req_us = t_us
        self._event("error", "outcome", self.outcome)

    def _global_origin(self, msg) -> None:
        """GPS_GLOBAL_ORIGIN: where the autopilot's local frame starts (PX4: its EKF origin, the
        GPS fix when it began using GPS). The mission's NED frame is anchored at `[origin]`; the
        offboard flies the mission frame, so PX4's local positions are shifted by the EKF
        origin's position in it (mission.geo, PX4's MapProjection; the replica never sends this
        message: its local frame is the mission's)."""
        from aerotool.mission import geo
        o = self.mission.origin
        if (msg.latitude == geo.e7_round(o.lat_deg) and msg.longitude == geo.e7_round(o.lon_deg)
                and msg.altitude == int(round(o.alt_amsl_m * 1000.0))):
            return      # [origin] itself, as the wire encodes it: the frames are one (no shift)
        org = geo.of_origin(o)
        n, e, d = org.to_ned(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        off = (float(n), float(e), float(d))
        if off != self.origin_offset_ned_m:
            first = self.origin_offset_ned_m == (0.0, 0.0, 0.0)
            self.origin_offset_ned_m = off
            self._event("info", "frame_origin", (
                "the autopilot's local origin (GPS_GLOBAL_ORIGIN) is at NED "
                f"({n:.3f}, {e:.3f}, {d:.3f}) m in the mission frame; its positions are shifted "
                "by that" + ("" if first else " (origin moved)")))

    def _statustext_whole(self, msg, text: str) -> None:
        """Reassemble chunked STATUSTEXT (id != 0: 50-byte chunks, the last one shorter); a whole
        text reporting a collision goes to the core (wire.wire.collision_reason)."""
        sid = getattr(msg, "id", 0) or 0
        if sid:
            buf = getattr(self, "_statustext_buf", None)
            if buf is None or buf[0] != sid or getattr(msg, "chunk_seq", 0) == 0:
                buf = (sid, "")
            buf = (sid, buf[1] + text)
            if len(text.encode()) >= 50:
                self._statustext_buf = buf
                return
            self._statustext_buf = None
            text = buf[1]
        reason = wire.collision_reason(text)
        if reason is not None:
            self.core.note_collision(reason)
        elif wire.is_saturation_text(text):     # stamped with the last sample the client had
            self.core.note_saturation(text, max(self.link.last_step_t_us, 0))

    def _receive(self, data: bytes) -> None:
        """Handle one datagram: fast path for clean unsigned MAVLink 2 (see __init__), else
        pymavlink's parse of the whole datagram as before."""
        packets = split(data) if self.fast else None
        if packets is None:
            self.counters["datagrams_pymavlink"] += 1
            try:
                msgs = self.mav.parse_buffer(data) or []
            except Exception:  # malformed input never stops the client
                self.counters["bad_packets"] += 1
                msgs = []
            for msg in msgs:
                self._handle(msg)
            return
        codec = self.codec
        for mid, sysid, _comp, payload, raw in packets:
            if mid == 331:
                if codec.check(raw, self._odo_extra):
                    self._fast_odometry(sysid, payload)
                    continue
            elif mid == 60150:             # the autopilot never carries the F/T sensor
                self.counters["packets_in"] += 1
                continue
            elif mid not in _READ_IDS:
                sp = codec.spec_by_id(mid)
                if sp is not None and codec.check(raw, sp.extra):
                    self.counters["packets_in"] += 1      # what _handle does with it
                    continue
            try:
                msgs = self.mav.parse_buffer(raw) or []
            except Exception:  # noqa: BLE001
                self.counters["bad_packets"] += 1
                msgs = []
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            self.mav.expected_length = 8
            for msg in msgs:
                self._handle(msg)

    def _fast_odometry(self, sysid: int, payload: bytes) -> None:
        self.counters["packets_in"] += 1
        if sysid != self.autopilot_sysid:
            return
        if len(payload) < 60:
            payload = payload + bytes(60 - len(payload))
        t = _ODO_HEAD.unpack_from(payload)
        msg = _Odometry(t[0], t[1], t[2], t[3], (t[4], t[5], t[6], t[7]), t[8], t[9], t[10],
                        t[11], t[12], t[13])
        self._odometry(msg)

    def _odometry(self, msg) -> None:
        """A decoded ODOMETRY: kept when valid and newer than the last sample answered (a
        duplicated or reordered older one is dropped and counted: control never goes back in
        time, and each sample is answered once)."""
        lk = self.link
        if not _odometry_ok(msg):
            self.counters["bad_telemetry"] += 1
            if lk.bad_since_wall is None:
                lk.bad_since_wall = time.monotonic()
            lk.bad_odometry_run += 1
            return
        lk.bad_since_wall, lk.bad_odometry_run = None, 0
        o = self.origin_offset_ned_m
        if o != (0.0, 0.0, 0.0):
            msg = msg._replace(x=msg.x + o[0], y=msg.y + o[1], z=msg.z + o[2]) \
                if isinstance(msg, _Odometry) else _Odometry(
                    msg.time_usec, msg.x + o[0], msg.y + o[1], msg.z + o[2], tuple(msg.q),
                    msg.vx, msg.vy, msg.vz, msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        if msg.time_usec <= self.link.last_step_t_us:
            self.counters["stale_telemetry"] += 1
        else:
            self.link.odometry = msg
            self.link.last_heard_wall = time.monotonic()     # the autopilot is alive

    def _fast_wrench(self, sysid: int, payload: bytes) -> None:
        self.counters["packets_in"] += 1
        if self.sensor_sysid is None:
            self.sensor_sysid = sysid
        if sysid != self.sensor_sysid:
            return
        if len(payload) < 32:
            payload = payload + bytes(32 - len(payload))
        ts, f0, f1, f2, t0, t1, t2 = _WRENCH.unpack(payload)
        self._wrench_sample(ts, (f0, f1, f2), (t0, t1, t2))

    # ---------------------------------------------------------------- the F/T sensor
    def _drain_sensor(self) -> None:
        """Every datagram waiting on the sensor socket (non-blocking)."""
        sk = self.sensor_sock
        while True:
            try:
                data, addr = sk.recvfrom(65535)
            except (BlockingIOError, InterruptedError, socket.timeout):
                return
            except OSError:
                return
            self._sensor_datagram(data, addr)

    def _sensor_datagram(self, data: bytes, addr) -> None:
        """One datagram from the sensor socket. The client locks onto the address of the first
        one carrying the sensor's HEARTBEAT (sysid 1, compid 158) or a TOOL_WRENCH from sysid 1
        (as it locks onto the autopilot); others are dropped unparsed (sensor_foreign_datagrams)."""
        if self.sensor_peer is not None and addr != self.sensor_peer:
            self.counters["sensor_foreign_datagrams"] += 1
            return
        self.counters["sensor_datagrams"] += 1
        heard = False
        packets = split(data)
        if packets is not None:
            for mid, sysid, comp, payload, raw in packets:
                if comp != px4.FT_SENSOR_COMPID or (self.sensor_sysid is not None
                                                    and sysid != self.sensor_sysid):
                    continue
                if mid == 60150 and self.codec.check(raw, self._wrench_extra):
                    self._fast_wrench(sysid, payload)
                    heard = True
                elif mid == 0:
                    sp = self.codec.spec_by_id(0)
                    if sp is not None and self.codec.check(raw, sp.extra):
                        self.sensor_sysid = sysid
                        heard = True
                if heard and self.sensor_sysid is None:
                    self.sensor_sysid = sysid
        else:
            mav = self.sensor_mav
            try:
                msgs = mav.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 - malformed input never stops the client
                self.counters["bad_packets"] += 1
                msgs = []
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = 8
            for msg in msgs:
                t = msg.get_type()
                if msg.get_srcComponent() != px4.FT_SENSOR_COMPID or (
                        self.sensor_sysid is not None
                        and msg.get_srcSystem() != self.sensor_sysid):
                    continue
                if t == "TOOL_WRENCH":
                    self.sensor_sysid = msg.get_srcSystem()
                    self._wrench_sample(msg.time_usec, tuple(msg.force), tuple(msg.torque))
                    heard = True
                elif t == "HEARTBEAT":
                    heard = True
                if heard and self.sensor_sysid is None:
                    self.sensor_sysid = msg.get_srcSystem()
        if heard:
            self.link.sensor_heard_wall = time.monotonic()
            if self.sensor_peer is None:
                self.sensor_peer = addr

    def _no_sensor(self) -> None:
        """No F/T sensor: no approach. The vehicle is put in (or left in) Hold, then one line."""
        port = self._sensor_listen[1]
        if self.peer is not None:
            self._request("hold")
            self._flush()
            t0 = time.monotonic()
            while self.link.mode != "HOLD" and time.monotonic() - t0 < HOLD_CONFIRM_S:
                try:
                    data, addr = self.sock.recvfrom(65535)
                except (BlockingIOError, InterruptedError, socket.timeout, OSError):
                    continue
                if addr == self.peer:
                    self._receive(data)
        raise LinkError(f"no force sensor: no HEARTBEAT or TOOL_WRENCH from the F/T sensor "
                        f"(compid {px4.FT_SENSOR_COMPID}) on UDP "
                        f"{port} within {SENSOR_WAIT_S:g} s; no approach, the vehicle is left in "
                        f"{self.link.mode or 'its mode'}")

    def _wrench_sample(self, time_usec, f, tq) -> None:
        lk = self.link
        if wire.wrench_ok(time_usec, f, tq):
            if lk.wrench_time_us is not None and time_usec < lk.wrench_time_us:
                self.counters["stale_telemetry"] += 1      # reordered: the newer one stays
                return
            lk.wrench_time_us = int(time_usec)
            lk.force_frd_n = f
            lk.torque_frd_nm = tq
        else:
            self.counters["bad_telemetry"] += 1

    def _event(self, level: str, name: str, text: str) -> None:
        t_ns = max(self.link.last_step_t_us, 0) * 1000
        if self.recorder is not None:
            self.recorder.event(t_ns, level, name, text)

    # ---------------------------------------------------------------- control
    def _sample(self):
        Sample = self._Sample
        o = self.link.odometry
        w = (float(o.rollspeed), float(o.pitchspeed), float(o.yawspeed))
        if self.rates_mean:
            t, c = int(o.time_usec), self._rate_cache
            if c is None:
                c = (t, w, w)
            elif t != c[0]:
                c = (t, w, rate_at_stamp(w, c[1]))
            self._rate_cache = c
            w = c[2]
        return Sample(
            t_us=int(o.time_usec),
            position_ned_m=(float(o.x), float(o.y), float(o.z)),
            velocity_ned_m_s=(float(o.vx), float(o.vy), float(o.vz)),
            quaternion_wxyz=wire.unit(o.q),
            body_rates_frd_rad_s=w,
            wrench_time_us=self.link.wrench_time_us,
            force_frd_n=self.link.force_frd_n,
            torque_frd_nm=self.link.torque_frd_nm,
            armed=self.link.armed,
            mode=self.link.mode,
            landed=self.link.landed,
        )

    def _control_step(self) -> None:
        prof = self._prof
        stats = self.stats
        if prof:
            stats.lap("decode")
        s = self._sample()
        self.link.last_step_t_us = s.t_us
        T = self.meter.add(s.t_us)
        if T is not None:                          # the control period is what ODOMETRY gets
            self._set_period(T)
        why = self.meter.warning()
        if why is not None:
            self._event("warning", "telemetry_rate", why)
            print(f"aerotool offboard: {why}", file=sys.stderr)
        pred = self.predictor          # the sample where its answer acts
        out = self.core.step(flown_sample(s, pred, self.latency, self.core.px4_loop,
                                          self.control_period_us))
        if prof:
            stats.lap("core")
        if not self.stop_requested and any(r in HANDOVER_REQUESTS for r in out.requests):
            # ahead of the step's rate setpoint: the autopilot stays in rate control until
            # the mode changes (PX4's offboard_control_mode is the latest message's)
            self._handover(s.t_us, out.thrust_norm)
        self.last_thrust_norm = out.thrust_norm
        args = wire.setpoint_fields(s.t_us, out.rates_sp_frd_rad_s, out.thrust_norm,
                                    self._target())
        if self.fast:
            sp = self._sp_spec
            mav = self.mav
            self.outbox.append(self.codec.frame(sp.payload(args), sp.msg_id, sp.extra, mav.seq,
                                                mav.srcSystem, mav.srcComponent))
            mav.seq = (mav.seq + 1) % 256
        else:
            self._queue(self.mav_mod.MAVLink_set_attitude_target_message(*args))
        self.counters["setpoints_out"] += 1
        if pred is not None:
            pred.record(s.t_us, args[5:8], args[8], out.rates_intended_frd_rad_s)
        self.samples_answered += 1
        if self.samples_answered % TIMESYNC_EVERY == 1:
            self._queue(self.mav_mod.MAVLink_timesync_message(0, s.t_us * 1000))
        if stats.enabled:
            stats.mark("first_setpoint", s.t_us)
            stats.mark("last_step", s.t_us, again=True)
        if prof:
            stats.lap("encode")
        if s.t_us - self.last_hb_sent_t_us >= 1_000_000:
            self.last_hb_sent_t_us = s.t_us
            self._queue(self.mav_mod.MAVLink_heartbeat_message(
                self.mav_mod.MAV_TYPE_ONBOARD_CONTROLLER, self.mav_mod.MAV_AUTOPILOT_INVALID,
                0, 0, self.mav_mod.MAV_STATE_ACTIVE, 3))
        if not self.stop_requested:
            for req in out.requests:
                self._request(req)
        for level, name, text in out.events:
            self._event(level, name, text)
        if self.recorder is not None:
            self.recorder.record("/offboard/status", s.t_us * 1000, out.status)
            if self.log_estimate:      # the autopilot's estimate as flown (mission frame)
                self.recorder.record("/offboard/estimate", s.t_us * 1000, {
                    "t_s": s.t_us * 1e-6, "position_ned_m": list(s.position_ned_m),
                    "velocity_ned_m_s": list(s.velocity_ned_m_s),
                    "quaternion_wxyz": list(s.quaternion_wxyz),
                    "body_rates_frd_rad_s": list(s.body_rates_frd_rad_s)})
            if prof:
                stats.lap("log")
        if self.progress is not None:
            self.progress(out.status)
        if out.done and self.outcome is None:
            self.outcome = out.outcome or "completed"
            self.outcome_t_us = s.t_us
            self._event("info" if self.outcome == "completed" else "error", "outcome",
                        self.outcome)
        elif s.t_us > self.max_t_us and self.outcome is None:
            self.outcome = f"aborted: time limit of {self.mission.run.max_duration_s:g} s reached"
            self.outcome_t_us = s.t_us
            self._request("hold")
            self.last_hold_req_us = s.t_us
            self._event("error", "outcome", self.outcome)
        elif self.outcome is not None and self.outcome != "completed":
            self._abort_tail(s, out)

    def _set_period(self, T_s: float) -> None:
        self.core.set_period(T_s)
        self.control_period_us = per = int(round(T_s * 1e6))
        self.latency.period_us = per
        if self.predictor is not None:
            self.predictor.period_us = per

    def _abort_tail(self, s, out) -> None:
        """After an abort: the "hold" request must get through (a lossy link may eat it or its
        answer), and then the client stays ABORT_TAIL_S so the log shows the failsafe mode."""
        lk = self.link
        if lk.mode != "OFFBOARD" or not lk.armed:
            if self.left_offboard_t_us is None:
                self.left_offboard_t_us = s.t_us
        elif "hold" not in out.requests and s.t_us - self.last_hold_req_us >= 500_000 \
                and not self.stop_requested:
            self._request("hold")              # re-sent until the HEARTBEAT shows the change
            self.last_hold_req_us = s.t_us

    def _finished(self) -> bool:
        """The run is over: completed, or aborted and the tail after it is flown."""
        if self.outcome == "completed":
            return True
        t = self.link.last_step_t_us
        if self.left_offboard_t_us is not None:
            return t - self.left_offboard_t_us >= int(ABORT_TAIL_S * 1e6)
        return t - self.outcome_t_us >= int(ABORT_CONFIRM_S * 1e6)

    # ---------------------------------------------------------------- loop
    def run(self) -> int:
        """Fly until the mission ends, the plant is lost or a stop is requested. Exit code."""
        start = time.monotonic()
        stop_started = None
        buf_size = 65535
        stats = self.stats
        prof = self._prof
        stats.mark("ready")
        stats.restart()
        self._announce()
        while True:
            now = time.monotonic()
            lk = self.link
            if lk.last_heard_wall:
                if now - lk.last_heard_wall > PLANT_LOSS_S:
                    raise LinkError(f"autopilot lost: no HEARTBEAT or ODOMETRY for {PLANT_LOSS_S:g} s "
                                    f"(last sample t = {lk.last_step_t_us / 1e6:.3f} s)")
            elif now - start > 30.0:
                raise LinkError("no autopilot HEARTBEAT within 30 s: is the autopilot running?")
            if not lk.sensor_heard_wall:
                self._drain_sensor()
                if not lk.sensor_heard_wall and lk.last_heard_wall \
                        and now - start > SENSOR_WAIT_S and self.needs_sensor:
                    self._no_sensor()
            if lk.bad_since_wall is not None and now - lk.bad_since_wall > TELEMETRY_INVALID_S:
                raise LinkError(f"telemetry invalid: no valid ODOMETRY for "
                                f"{TELEMETRY_INVALID_S:g} s, {lk.bad_odometry_run} rejected "
                                f"(non-finite or out of range) since the last valid sample "
                                f"(t = {max(lk.last_step_t_us, 0) / 1e6:.3f} s)")
            if self.hangup:
                return 129
            if self.stop_requested and stop_started is None:
                stop_started = now
                self._event("warning", "stop", "stop requested: landing, then disarm")
                if self.outcome is None:
                    # the run's outcome is the stop, not what the landing it asks for does to
                    # the controller (leaving OFFBOARD would read "mode lost")
                    self.outcome = f"interrupted ({self.stop_signal})"
                    self.outcome_t_us = lk.last_step_t_us
                    self._event("warning", "outcome", self.outcome)
                if not lk.landed:
                    self._request("land")
                elif lk.armed:
                    self._request("disarm")
                self._flush()
            if stop_started is not None:
                if not lk.armed or now - stop_started > STOP_TIMEOUT_S:
                    return 130 if self.outcome is None else self._exit_code()
            if self.outcome is not None and not self.stop_requested and self._finished():
                return self._exit_code()
            if prof:
                stats.lap("other")
            try:
                data, addr = self.sock.recvfrom(buf_size)
            except (BlockingIOError, InterruptedError, socket.timeout):
                self._flush()                   # nothing for RECV_TIMEOUT_S
                continue
            except OSError:
                self._flush()
                continue
            if prof:
                stats.lap("socket")
            self._datagram(data, addr)

    def _datagram(self, data: bytes, addr) -> None:
        """One received datagram: parsed, and the sample it completes answered. The client locks
        onto the address of the first datagram that carries the autopilot's HEARTBEAT or ODOMETRY
        (as MAVSDK does); later datagrams from any other address are dropped unparsed and
        counted (`foreign_datagrams`): a stray or hostile sender on our port can neither feed
        the controller nor redirect its setpoints."""
        if self.peer is not None and addr != self.peer:
            self.counters["foreign_datagrams"] += 1
            return
        t_got = time.monotonic()
        try:
            self._answer(data, addr)
        finally:
            busy = time.monotonic() - t_got
            lk = self.link
            if busy > OWN_STALL_S and lk.last_heard_wall:
                # we were not listening: the plant's silence is counted without our own stall
                # (a first-use compile); a plant that died meanwhile is found PLANT_LOSS_S later
                lk.last_heard_wall = min(time.monotonic(), lk.last_heard_wall + busy)

    def _answer(self, data: bytes, addr) -> None:
        """_datagram's work: parse, lock onto the autopilot, answer a new sample."""
        lk = self.link
        heard = lk.last_heard_wall
        self._receive(data)
        if self.peer is None:
            if lk.last_heard_wall == heard:
                return                     # nothing from an autopilot yet: nobody to answer
            self.peer = addr
        o = lk.odometry
        if o is not None and int(o.time_usec) > lk.last_step_t_us:
            self._drain_sensor()      # the F/T sample of this period came first (own socket)
            if not lk.sensor_heard_wall and self.needs_sensor:
                self._flush()
                return                # no sensor (yet): nothing is flown without it
            if not self.rates_requested and lk.seen_autopilot:
                self._request_rates()
                self._request_px4_parameters()
            self._control_step()
            self._flush()
            if self.sim_sync and self.sensor_peer is not None:
                self._sync_report(o.time_usec)
            return
        self._flush()

    def _sync_report(self, t_us: int) -> None:
        """--sim-sync: tell the simulator (on the F/T sensor device's link) which sample has just
        been answered, after the setpoint went out: a simulated PX4's clock then waits for it
        (aerotool plant --autopilot px4, [simulator] offboard_sync). TIMESYNC tc1 = 0, ts1 = the
        sample's stamp in ns. Simulation only: a real sensor ignores it."""
        try:
            self.sensor_sock.sendto(self.mav_mod.MAVLink_timesync_message(
                0, int(t_us) * 1000).pack(self.sensor_mav), self.sensor_peer)
            self.sensor_mav.seq = (self.sensor_mav.seq + 1) % 256
        except OSError:
            pass

    def _announce(self) -> None:
        """One HEARTBEAT to where a PX4 SITL autopilot listens for us (our port + 40, on
        loopback: 14580+N for 14540+N), before anything is heard from it: a lockstep plant that
        started first sends its boot bundle at once instead of on its 0.5 s resend. Harmless
        when nobody is there (PX4 and our plant answer only their own streams)."""
        host, port = self._listen
        if not 14540 <= port < 14580 or host not in ("0.0.0.0", "127.0.0.1", "localhost"):
            return
        m = self.mav_mod
        try:
            self.sock.sendto(self.mav_mod.MAVLink_heartbeat_message(
                m.MAV_TYPE_ONBOARD_CONTROLLER, m.MAV_AUTOPILOT_INVALID, 0, 0,
                m.MAV_STATE_ACTIVE, 3).pack(self.mav), ("127.0.0.1", port + 40))
            self.mav.seq = (self.mav.seq + 1) % 256
        except OSError:
            pass

    def _exit_code(self) -> int:
        return 0 if self.outcome == "completed" else 1

    def close(self) -> None:
        self.sock.close()
        self.sensor_sock.close()


def install_stop_handlers(client: OffboardClient) -> None:
    """Ctrl-C / SIGTERM: stop cleanly (land, disarm) instead of dying mid-air."""
    def handler(signum, frame):
        if client.stop_requested:
            raise KeyboardInterrupt
        try:
            client.stop_signal = signal.Signals(signum).name
        except ValueError:
            client.stop_signal = f"signal {signum}"
        client.stop_requested = True
    def hangup(signum, frame):
        client.hangup = True
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGHUP, hangup)
    from aerotool.wire.lifeline import watch_parent

    watch_parent(lambda: setattr(client, "hangup", True))


def main_loop(mission, *, connect: str, recorder=None, progress=None, signing_key=None,
              sensor_connect: str | None = None, log_estimate: bool = False,
              sim_sync: bool = False, odometry_rates: str = "instant") -> int:
    """Run one offboard session; user-facing failures become one line on stderr and exit 1."""
    try:
        client = OffboardClient(mission, connect=connect, recorder=recorder, progress=progress,
                                signing_key=signing_key, sensor_connect=sensor_connect,
                                log_estimate=log_estimate, sim_sync=sim_sync,
                                odometry_rates=odometry_rates)
    except LinkError as e:
        print(f"aerotool offboard: {e}", file=sys.stderr)
        return 1
    except PortsBusy as e:
        print(f"aerotool offboard: {e}", file=sys.stderr)
        return px4.EXIT_PORTS_BUSY
    install_stop_handlers(client)
    from aerotool.wire.perf import pin_from_env, settle_heap

    pin_from_env()
    settle_heap()
    import os

    # under `aerotool fly` the outcome is in the log and fly says it, in one line for the run
    say = recorder is None or os.environ.get("AEROTOOL_OUTCOME_REPORTER") != "fly"
    try:
        code = client.run()
        if client.outcome and client.outcome != "completed" and say:
            print(f"aerotool offboard: {client.outcome}", file=sys.stderr)
        return code
    except LinkError as e:
        if recorder is not None:
            recorder.event(max(client.link.last_step_t_us, 0) * 1000, "error", "outcome",
                           f"aborted: {e}")
        if say:
            print(f"aerotool offboard: {e}", file=sys.stderr)
        return 1
    finally:
        if recorder is not None:
            recorder.record("/offboard/counters", max(client.link.last_step_t_us, 0) * 1000,
                            dict(client.counters))
        client.close()
        client.stats.mark("stopped")
        client.stats.write(counters=dict(client.counters))
