"""The plant's MAVLink endpoint (the shell around `PlantCore`): UDP sockets, PX4's wire contract,
lockstep or real time. WIRE.md is the contract; PERFORMANCE.md rules 2-3 shape the I/O.

Links (PX4 SITL ports, instance N adds N): the API link binds 127.0.0.1:14580+N and sends to
127.0.0.1:14540+N from boot; the GCS link binds 18570+N and sends to 14550+N. Once a peer has sent
to a bound port, replies on that link go to the peer's address. sysid 1, compid 1. Each link has
its own sequence numbers, parser and message rates (SET_MESSAGE_INTERVAL is per link, like PX4).

Parsing: own non-blocking sockets + the dialect's `parse_buffer` with robust parsing; every
datagram is parsed on its own (a truncated packet never swallows the next datagram). Bad CRC,
random bytes, truncated packets, unknown message ids and (with a signing key) unsigned packets are
counted and ignored. On an unsigned link a datagram of complete MAVLink 2 packets takes the hot
path (`wirelog.fastlink`): SET_ATTITUDE_TARGET is CRC-checked and decoded there (the values and
the log record pymavlink gives), every other packet goes through pymavlink on its own; anything
else (garbage, truncation, signing, MAVLink 1) is parsed by pymavlink as a whole, as before. In
lockstep the receive stops at the awaited setpoint and steps at once.

Sending: all packets of one control step go out in ONE datagram per link (the bundle: HEARTBEAT,
STATUSTEXT, COMMAND_ACK and other replies, then the due telemetry, ODOMETRY last).
Telemetry on the API link at WIRE.md's rates: HEARTBEAT 1 Hz (and at once on a mode / arming
change), ODOMETRY and TOOL_WRENCH at the control rate, HIGHRES_IMU 250 Hz, ATTITUDE_QUATERNION and
LOCAL_POSITION_NED 50 Hz, SYS_STATUS and EXTENDED_SYS_STATE 5 Hz, DEBUG_VECT "TOOL_F" and the
ATTITUDE_TARGET echo 10 Hz; the GCS link streams a lighter set (see GCS_INTERVALS_US). All stamped
in simulated time. Each message is built once per bundle for both links and framed with
`wirelog.fastlink` (pymavlink's bytes; a signed link packs with pymavlink); its log record is
encoded once (`recorder.record_json` when the recorder has it). A link with nothing due in a
bundle is skipped (its earliest due time is kept). ODOMETRY: frame_id MAV_FRAME_LOCAL_NED, child_frame_id MAV_FRAME_BODY_FRD,
position and velocity NED (WIRE.md), q body FRD -> NED, body rates FRD, time_usec = t_us.

Lockstep: the plant publishes the bundle for t_k, waits for the SET_ATTITUDE_TARGET with
time_boot_ms == t_k // 1000, applies it and integrates to t_{k+1}. At boot it waits for the first
setpoint, resending the t_0 bundle every 0.5 s (wall), and at once when a client's HEARTBEAT
arrives on the API link (a client that started after the plant's first bundle then need not wait
for the resend). After that, no matching setpoint within
lockstep_timeout_s (wall) -> STATUSTEXT + event, real time; a setpoint answering the latest bundle
brings lockstep back. Real time: one step per control period of wall time / speed; setpoints are
applied as they arrive (from the next step).

Link faults (mission `[link]`, wirelog.faults): both directions of the API link pass through a
seeded fault model on simulated time (see "link faults" below, `_flush_faulty`): lockstep then
waits only for the answers to the ODOMETRY samples actually delivered in the step.

Logging hook: `recorder.record(topic, t_ns, message_dict)` for /truth every control period and
/mavlink/{out,in}/<NAME> for every message; `recorder.event(t_ns, level, name, text)` for every
event (the same events go out as STATUSTEXT); `recorder.record_json(topic, t_ns, json_bytes)`, if
the recorder has it, for messages already encoded. t_ns = simulated time in ns.

Statistics for `aerotool bench` (wirelog.perf, off unless AEROTOOL_STATS is set): wall-clock
marks (ready, first setpoint, last step) and, with AEROTOOL_PROFILE=1, CPU time per part of the
loop (core, encode, decode, socket, log, other). Never in the log.

Timing hook for benchmarks/soak.py (`timing=True`, `aerotool plant --timing PATH`; off by default,
and then nothing is stamped): `Timing` keeps time.monotonic_ns() of every step's deadline, start
and end (and its CPU), every accepted setpoint and every API-link datagram sent, and the
real-time re-anchors. Never in the log either.
"""

from __future__ import annotations

import math
import select
import socket
import struct
import time

from wirelog import px4
from wirelog.fastlink import Codec, split
from wirelog.faults import LinkFaults
from wirelog.perf import Stats

from .autopilot import (
    MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, MAV_RESULT_UNSUPPORTED, SEV_CRITICAL, SEV_INFO,
    SEV_WARNING,
)
from .core import Event, PlantCore
from .watchdog import check as watchdog_check, run_limit_us

__all__ = ["PlantServer", "Timing", "BindError", "API_INTERVALS_US", "GCS_INTERVALS_US",
           "severity_level"]

# message ids (common.xml + TOOL_WRENCH)
HEARTBEAT, SYS_STATUS, PARAM_REQUEST_READ, PARAM_REQUEST_LIST, PARAM_SET = 0, 1, 20, 21, 23
ATTITUDE_QUATERNION, LOCAL_POSITION_NED, MISSION_REQUEST_LIST = 31, 32, 43
SET_ATTITUDE_TARGET, ATTITUDE_TARGET, HIGHRES_IMU, TIMESYNC = 82, 83, 105, 111
COMMAND_INT, COMMAND_LONG, AUTOPILOT_VERSION, HOME_POSITION = 75, 76, 148, 242
EXTENDED_SYS_STATE, DEBUG_VECT, STATUSTEXT, ODOMETRY, TOOL_WRENCH = 245, 250, 253, 331, 60150
MESSAGE_INTERVAL, PING = 244, 4

MAV_CMD_GET_MESSAGE_INTERVAL = 510
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520

# the order of the streamed messages inside a bundle (ODOMETRY last: the sample is complete when
# the client sees it)
STREAM_ORDER = (HEARTBEAT, SYS_STATUS, EXTENDED_SYS_STATE, TOOL_WRENCH, HIGHRES_IMU,
                ATTITUDE_QUATERNION, LOCAL_POSITION_NED, DEBUG_VECT, ATTITUDE_TARGET, ODOMETRY)

API_INTERVALS_US = {HEARTBEAT: 1_000_000, SYS_STATUS: 200_000, EXTENDED_SYS_STATE: 200_000,
                    TOOL_WRENCH: -1, HIGHRES_IMU: 4_000, ATTITUDE_QUATERNION: 20_000,
                    LOCAL_POSITION_NED: 20_000, DEBUG_VECT: 100_000, ATTITUDE_TARGET: 100_000,
                    ODOMETRY: -1}
"""Default stream intervals of the API link, simulated us (-1 = the control period)."""
GCS_INTERVALS_US = {HEARTBEAT: 1_000_000, SYS_STATUS: 200_000, EXTENDED_SYS_STATE: 200_000,
                    TOOL_WRENCH: 0, HIGHRES_IMU: 0, ATTITUDE_QUATERNION: 50_000,
                    LOCAL_POSITION_NED: 50_000, DEBUG_VECT: 100_000, ATTITUDE_TARGET: 100_000,
                    ODOMETRY: 0}
"""Default stream intervals of the GCS link (0 = off until SET_MESSAGE_INTERVAL asks)."""

BOOT_RESEND_S = 0.5          # lockstep boot: resend the t_0 bundle this often (wall)
WALL_HEARTBEAT_S = 1.0       # while no step happens, a HEARTBEAT at least this often (wall)
SELECT_MAX_S = 0.1           # the loop notices stop() within this (wall)
REALTIME_MAX_LAG_S = 0.25    # real time: further behind than this, re-anchor instead of bursting
REPLY_HOLD_MAX_S = 0.02      # real time: replies wait for the next bundle only this long (wall)

SITL_HOME_LAT_E7, SITL_HOME_LON_E7, SITL_HOME_ALT_MM = 473977420, 85455940, 488000
FLIGHT_SW_VERSION = (1 << 24) | (14 << 16) | (0 << 8) | 255   # "v1.14.0 official", PX4-style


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


class BindError(OSError):
    """A port could not be bound (one line for the user)."""


def _plain(d: dict) -> dict:
    """msg.to_dict() minus mavpackettype, bytes as lists of ints (JSON-ready)."""
    d.pop("mavpackettype", None)
    for k, v in d.items():
        if isinstance(v, (bytes, bytearray, tuple)):
            d[k] = list(v)
    return d


def _parse_one(mav, data) -> tuple:
    """pymavlink's parse of one datagram (or packet) on its own, the parser reset after it:
    (messages, whether it raised, whether a truncated packet was left)."""
    try:
        msgs = mav.parse_buffer(data) or []
        bad = False
    except Exception:  # noqa: BLE001 - malformed input never stops the plant
        msgs = []
        bad = True
    truncated = mav.buf_len() > 0
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = 8
    return msgs, bad, truncated


def _params_table(mission):
    """A few read-only PX4 parameters so that clients asking for parameters do not stall."""
    p = mission.plant
    return [("COM_OF_LOSS_T", float(p.offboard_loss_timeout_s), 9),
            ("COM_OBL_RC_ACT", 0 if p.failsafe_action == "hold" else 2, 6),
            ("COM_DISARM_LAND", 2.0, 9),
            ("MPC_LAND_SPEED", float(p.land_speed_m_s), 9),
            ("MIS_TAKEOFF_ALT", float(mission.task.takeoff_altitude_m), 9),
            ("SYS_HITL", 0, 6),
            ("MAV_SYS_ID", 1, 6)]


class _Link:
    """One MAVLink UDP link: socket, peer address, encoder/parser, stream rates, outbox."""

    def __init__(self, name, mod, host, bind_port, remote, intervals, period_us, signing_key,
                 link_id):
        self.name = name
        self.mav = mod.MAVLink(None, srcSystem=px4.PLANT_SYSID, srcComponent=px4.PLANT_COMPID)
        self.mav.robust_parsing = True
        self.fast = signing_key is None     # unsigned: wirelog.fastlink (same bytes); else pymavlink
        if signing_key is not None:
            s = self.mav.signing
            s.secret_key = signing_key
            s.sign_outgoing = True
            s.link_id = link_id
            s.timestamp = 1
            s.allow_unsigned_callback = lambda _mav, msg_id: msg_id == HEARTBEAT
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, bind_port))
        except OSError as e:
            self.sock.close()
            raise BindError(f"cannot bind UDP {host}:{bind_port} ({name} link): {e.strerror}; "
                            f"is another plant running? try --instance") from None
        self.sock.setblocking(False)
        self.default_remote = remote
        self.remote = remote
        self.period_us = period_us
        self.defaults = {mid: (period_us if iv < 0 else iv) for mid, iv in intervals.items()}
        self.intervals = dict(self.defaults)
        self.next_due: dict[int, int] = {}
        self.next_any = -1            # earliest next_due of the link's streams (-1: unknown)
        self.outbox: list[bytes] = []
        self.last_hb_wall = -math.inf
        self.hb_state = None
        self.faults_up: LinkFaults | None = None     # [link] faults (the API link only)
        self.faults_down: LinkFaults | None = None
        self.bundle_odometry_us: int | None = None   # ODOMETRY time_usec in the outbox, if any

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL semantics: -1 off, 0 default, else us (>= the control period)."""
        if msg_id not in self.defaults or not math.isfinite(interval_us):
            return False
        if interval_us < 0:
            if msg_id == HEARTBEAT:      # the heartbeat never stops
                return False
            self.intervals[msg_id] = 0
        elif interval_us == 0:
            self.intervals[msg_id] = self.defaults[msg_id]
        else:
            self.intervals[msg_id] = max(int(interval_us), self.period_us)
        self.next_due.pop(msg_id, None)
        self.next_any = -1
        return True


class Timing:
    """Wall-clock stamps of the real-time loop for benchmarks/soak.py (`aerotool plant --timing`).

    All times are time.monotonic_ns() (the clock of time.monotonic(), system-wide). Per control
    step: its deadline (the loop's `next_wall`, the one before a re-anchor; -1 in lockstep), when
    `_step` began and when it returned, the CPU time it took (time.thread_time_ns: a long step
    with little CPU was preempted) and the loop's CPU time since the previous step ended
    (select, receive, replies). Per accepted SET_ATTITUDE_TARGET: when the plant handled
    it, its time_boot_ms. Per API-link datagram sent: when, the simulated t_us, the ODOMETRY
    time_usec it carries (-1: none). Per real-time re-anchor (counters["realtime_overruns"]):
    when, the step index k, how late the loop was (ns). Appending ints to array.array keeps the
    hot path cheap; `write` saves everything as one .npz at exit.
    """

    ARRAYS = ("step_deadline_ns", "step_start_ns", "step_end_ns", "step_cpu_ns",
              "between_cpu_ns", "setpoint_arrival_ns", "setpoint_time_boot_ms",
              "bundle_wall_ns", "bundle_t_us", "bundle_odometry_us", "reanchor_wall_ns",
              "reanchor_k", "reanchor_lag_ns")

    def __init__(self):
        from array import array

        for name in self.ARRAYS:
            setattr(self, name, array("q"))
        self.loop_start_ns = -1
        self.cpu_mark_ns = time.thread_time_ns()     # thread CPU at the last step's end
        self._ru0 = None

    def begin(self, loop_start_ns: int) -> None:
        """The loop starts (its CPU, page faults and context switches count from here)."""
        import resource

        self.loop_start_ns = loop_start_ns
        self._ru0 = resource.getrusage(resource.RUSAGE_SELF)
        self.cpu_mark_ns = time.thread_time_ns()

    def write(self, path: str, **meta) -> None:
        """Save the stamps and `meta` (numbers) as a numpy .npz at `path` (the name as given):
        the arrays, and the loop's process CPU s, page faults and voluntary / involuntary
        context switches (getrusage; `cpu_*_s` are the whole process's)."""
        import resource

        import numpy as np

        ru = resource.getrusage(resource.RUSAGE_SELF)
        ru0 = self._ru0 or ru
        arrays = {name: np.array(getattr(self, name), dtype=np.int64) for name in self.ARRAYS}
        scalars = {"loop_start_ns": self.loop_start_ns, "end_ns": time.monotonic_ns(),
                   "loop_cpu_s": ru.ru_utime + ru.ru_stime - ru0.ru_utime - ru0.ru_stime,
                   "loop_system_cpu_s": ru.ru_stime - ru0.ru_stime,
                   "loop_minor_faults": ru.ru_minflt - ru0.ru_minflt,
                   "loop_major_faults": ru.ru_majflt - ru0.ru_majflt,
                   "loop_voluntary_switches": ru.ru_nvcsw - ru0.ru_nvcsw,
                   "loop_involuntary_switches": ru.ru_nivcsw - ru0.ru_nivcsw,
                   "cpu_user_s": ru.ru_utime, "cpu_system_s": ru.ru_stime, **meta}
        with open(path, "wb") as f:
            np.savez(f, **arrays, **{k: np.asarray(v) for k, v in scalars.items()})


class PlantServer:
    """The plant process's main object: `PlantServer(mission, ...).run()` until `stop()`.

    Args: instance (port offset), lockstep (else real time), speed (real-time factor), seed
    (sensor noise, default [sensors] seed), recorder (see module docstring; None = no logging),
    host (bind address; loopback by default), signing_key (32 bytes: MAVLink 2 signing),
    core (a ready PlantCore, tests), timing (record wall-clock stamps in `self.timing`, a
    `Timing`; None when off). `counters` (dict) counts traffic, garbage and rejections.
    """

    def __init__(self, mission, *, instance: int = 0, lockstep: bool = False, speed: float = 1.0,
                 seed: int | None = None, recorder=None, host: str = "127.0.0.1",
                 signing_key: bytes | None = None, core: PlantCore | None = None,
                 timing: bool = False):
        from wirelog import dialect

        self.mission = mission
        self.mod = dialect.module()
        self.core = core if core is not None else PlantCore(mission, seed=seed)
        self.recorder = recorder
        self.lockstep = bool(lockstep)
        self.speed = float(speed)
        self.period_us = self.core.control_period_us
        self.lockstep_timeout_s = mission.plant.lockstep_timeout_s
        self.params = _params_table(mission)
        self.counters = {"datagrams_in": 0, "datagrams_out": 0, "packets_in": 0,
                         "packets_out": 0, "garbage": 0, "truncated": 0, "unknown_messages": 0,
                         "unsigned_dropped": 0, "setpoints_bad_type_mask": 0,
                         "setpoints_stale": 0, "commands_in": 0, "lockstep_fallbacks": 0,
                         "realtime_overruns": 0}
        self.links: list[_Link] = []
        try:
            self.api = _Link("api", self.mod, host, px4.PLANT_API_PORT + instance,
                             ("127.0.0.1", px4.CLIENT_API_PORT + instance), API_INTERVALS_US,
                             self.period_us, signing_key, 0)
            self.links.append(self.api)
            self.gcs = _Link("gcs", self.mod, host, px4.PLANT_GCS_PORT + instance,
                             ("127.0.0.1", px4.GCS_PORT + instance), GCS_INTERVALS_US,
                             self.period_us, signing_key, 1)
            self.links.append(self.gcs)
        except BindError:
            self.close()
            raise
        self._by_sock = {lk.sock: lk for lk in self.links}
        # [link] faults on the plant <-> offboard (API) link, both directions, simulated time
        up, down = LinkFaults(mission.link, "up"), LinkFaults(mission.link, "down")
        self.faulty = up.active
        if self.faulty:
            self.api.faults_up, self.api.faults_down = up, down
        self._faults_on = False          # lockstep: from the first step (the boot handshake is
        #                                  perfect); real time: from the start
        self._awaiting: set[int] = set()  # lockstep + faults: stamps (ms) of delivered ODOMETRY
        #                                   whose answers the plant waits for
        self._max_delivered_us = -1      # newest ODOMETRY time_usec delivered to the offboard
        self._stop = False
        self.watchdog = None             # the watchdog's one line when it stopped the run
        self._run_limit_us = run_limit_us(mission)
        self._stepped = False            # lockstep: the first setpoint has arrived
        self._hello = False              # lockstep boot: a client's HEARTBEAT came in
        self._go = False                 # lockstep: the matching setpoint has been applied
        self._fallback = False           # lockstep fell back to real time
        self._statustext_id = 0
        m = self.mod
        # message id -> (pymavlink class, builder: telemetry -> constructor arguments)
        self._build = {
            HEARTBEAT: (m.MAVLink_heartbeat_message, self._heartbeat),
            SYS_STATUS: (m.MAVLink_sys_status_message, self._sys_status),
            EXTENDED_SYS_STATE: (m.MAVLink_extended_sys_state_message, self._extended_sys_state),
            TOOL_WRENCH: (m.MAVLink_tool_wrench_message, self._tool_wrench),
            HIGHRES_IMU: (m.MAVLink_highres_imu_message, self._highres_imu),
            ATTITUDE_QUATERNION: (m.MAVLink_attitude_quaternion_message,
                                  self._attitude_quaternion),
            LOCAL_POSITION_NED: (m.MAVLink_local_position_ned_message, self._local_position_ned),
            DEBUG_VECT: (m.MAVLink_debug_vect_message, self._debug_vect),
            ATTITUDE_TARGET: (m.MAVLink_attitude_target_message, self._attitude_target),
            ODOMETRY: (m.MAVLink_odometry_message, self._odometry),
            HOME_POSITION: (m.MAVLink_home_position_message, self._home_position),
            AUTOPILOT_VERSION: (m.MAVLink_autopilot_version_message, self._autopilot_version),
        }
        self.codec = Codec(m)
        self._specs = {mid: self.codec.spec(cls) for mid, (cls, _b) in self._build.items()}
        self._out_topic = {mid: f"/mavlink/out/{sp.name}" for mid, sp in self._specs.items()}
        self._frame = self.codec.frame
        self._sp_spec = self.codec.spec(m.MAVLink_set_attitude_target_message)
        self._nan_cov = [math.nan] + [0.0] * 20
        self._tel = self.core.telemetry()
        self.stats = Stats("plant")
        self._prof = self.stats.profile
        self._encode = None
        self._record_json = getattr(recorder, "record_json", None)
        if self._record_json is not None:
            from wirelog.log import encode
            self._encode = encode
        self.timing = Timing() if timing else None
        if timing:     # stamp accepted setpoints; the plain method when off (no cost)
            self._on_setpoint_values = self._timed_setpoint_values

    # ------------------------------------------------------------------ public
    def stop(self) -> None:
        """Ask `run()` to return (safe from a signal handler or another thread)."""
        self._stop = True

    def close(self) -> None:
        for lk in self.links:
            try:
                lk.sock.close()
            except OSError:
                pass

    @property
    def all_counters(self) -> dict:
        """Endpoint counters + the core's (steps, setpoints accepted / rejected, commands)."""
        c = dict(self.counters)
        for k, v in self.core.counters.items():
            c[k] = c.get(k, 0) + v
        c["setpoints_rejected"] += self.counters["setpoints_bad_type_mask"]
        if self.faulty:
            for direction, lf in (("up", self.api.faults_up), ("down", self.api.faults_down)):
                for k, v in lf.stats.items():
                    c[f"link_{direction}_{k}"] = v
        return c

    def _faults_text(self) -> str:
        lk = self.mission.link
        return (f"link faults on the offboard link (both ways): loss {lk.loss_fraction:.0%}, "
                f"latency {lk.latency_s * 1e3:g} ms + jitter {lk.jitter_s * 1e3:g} ms, "
                f"duplicates {lk.duplicate_fraction:.0%}, reordering {lk.reorder_fraction:.0%}, "
                f"seed {lk.seed}")

    @property
    def in_lockstep(self) -> bool:
        return self.lockstep and not self._fallback

    def run(self, max_steps: int | None = None) -> None:
        """Serve until `stop()` (or `max_steps` control periods, for tests and benchmarks)."""
        core = self.core
        steps0 = core.counters["steps"]
        self._publish(force_all=True)
        last_resend = time.monotonic()
        wait_start = last_resend
        rt_anchor_wall = last_resend
        rt_anchor_k = core.k
        socks = [lk.sock for lk in self.links]
        period_s = self.period_us * 1e-6
        stats = self.stats
        prof = self._prof
        stats.mark("ready", core.t_us)
        stats.restart()
        tm = self.timing
        if tm is not None:
            tm.begin(int(rt_anchor_wall * 1e9))
        if self.faulty:
            self._emit(Event(core.t_us, SEV_INFO, self._faults_text(), "link_faults"))
            self._faults_on = not self.lockstep
        while not self._stop:
            if max_steps is not None and core.counters["steps"] - steps0 >= max_steps:
                break
            now = time.monotonic()
            if self.in_lockstep:
                if self._go:
                    timeout = 0.0        # nothing to wait for (faults: no answer is due)
                elif not self._stepped:
                    timeout = last_resend + BOOT_RESEND_S - now
                else:
                    timeout = wait_start + self.lockstep_timeout_s - now
            else:
                next_wall = rt_anchor_wall + (core.k + 1 - rt_anchor_k) * period_s / self.speed
                timeout = next_wall - now
            timeout = min(max(timeout, 0.0), SELECT_MAX_S)
            if prof:
                stats.lap("other")
            try:
                ready, _, _ = select.select(socks, [], [], timeout)
            except InterruptedError:
                ready = []
            if prof:
                stats.lap("socket")
            for sk in ready:
                self._receive(self._by_sock[sk])
            now = time.monotonic()
            if self.in_lockstep:
                if self._go:
                    self._go = False
                    if not self._stepped:
                        self._stepped = True
                        self._faults_on = self.faulty
                        stats.mark("first_setpoint", core.t_us)
                    if tm is not None:
                        self._timed_step(-1)
                    else:
                        self._step()
                    wait_start = time.monotonic()
                    continue
                if not self._stepped:
                    if now - last_resend >= BOOT_RESEND_S or self._hello:
                        self._hello = False
                        last_resend = now
                        self._publish(force_all=True)
                elif now - wait_start >= self.lockstep_timeout_s:
                    self._fallback = True
                    self.counters["lockstep_fallbacks"] += 1
                    self._emit(Event(core.t_us, SEV_WARNING,
                                     f"lockstep: no setpoint for {self.lockstep_timeout_s:g} s, "
                                     f"falling back to real time", "lockstep"))
                    rt_anchor_wall, rt_anchor_k = now, core.k
                    self._awaiting.clear()
                self._serve_idle(now)
                continue
            # real time (also after a lockstep fallback)
            next_wall = rt_anchor_wall + (core.k + 1 - rt_anchor_k) * period_s / self.speed
            deadline = next_wall     # (timing) the step's deadline, the one before a re-anchor
            if now - next_wall > REALTIME_MAX_LAG_S:
                self.counters["realtime_overruns"] += 1
                if tm is not None:
                    tm.reanchor_wall_ns.append(int(now * 1e9))
                    tm.reanchor_k.append(core.k)
                    tm.reanchor_lag_ns.append(int((now - next_wall) * 1e9))
                rt_anchor_wall, rt_anchor_k = now, core.k
                next_wall = now
            if now >= next_wall:
                if tm is not None:
                    self._timed_step(int(deadline * 1e9))
                else:
                    self._step()
                continue
            if next_wall - now > REPLY_HOLD_MAX_S:
                self._serve_idle(now)

    # ------------------------------------------------------------------ stepping
    def _timed_step(self, deadline_ns: int) -> None:
        """`_step` with --timing: its deadline, wall start and end, and this thread's CPU in it
        and in the loop since the previous step."""
        tm = self.timing
        cpu0 = time.thread_time_ns()
        tm.step_deadline_ns.append(deadline_ns)
        tm.step_start_ns.append(time.monotonic_ns())
        tm.between_cpu_ns.append(cpu0 - tm.cpu_mark_ns)
        self._step()
        tm.cpu_mark_ns = time.thread_time_ns()
        tm.step_cpu_ns.append(tm.cpu_mark_ns - cpu0)
        tm.step_end_ns.append(time.monotonic_ns())

    def _step(self) -> None:
        core = self.core
        prof = self._prof
        if prof:
            self.stats.lap("other")
        if self._faults_on:
            self._deliver_up(self.api)
        core.step()
        if prof:
            self.stats.lap("core")
        if core.events:
            for ev in core.drain_events():
                self._emit(ev)
        rec = self.recorder
        if rec is not None:
            rec.record("/truth", core.t_us * 1000, core.truth())
            if prof:
                self.stats.lap("log")
        ph = core.physics
        why = watchdog_check(core.t_us, ph.pos, ph.vel, ph.omega, self._run_limit_us)
        if why is not None:              # diverged or past the run limit: say so, stop
            self._emit(Event(core.t_us, SEV_CRITICAL, why[1], why[0]))
            self.watchdog, self._stop = why[1], True
        self._publish()
        if self._faults_on:
            self._flush_faulty(self.api)     # what is due now, even when nothing new was queued
            if self.in_lockstep and not self._awaiting:
                self._go = True              # no sample delivered now: no answer to wait for
        if self.stats.enabled:
            self.stats.mark("last_step", core.t_us, again=True)

    def _emit(self, ev: Event) -> None:
        """An event: STATUSTEXT on every link, and the recorder's /events."""
        if self.recorder is not None:
            self.recorder.event(ev.t_us * 1000, severity_level(ev.severity), ev.name, ev.text)
        for lk in self.links:
            for msg in self._statustext(ev.severity, ev.text):
                self._queue(lk, msg)

    def _statustext(self, severity: int, text: str):
        raw = text.encode("utf-8", errors="replace")
        if len(raw) <= 50:
            return [self.mod.MAVLink_statustext_message(severity, raw, 0, 0)]
        self._statustext_id = self._statustext_id % 65535 + 1
        chunks = [raw[i:i + 50] for i in range(0, len(raw), 50)]
        if len(chunks[-1]) == 50:
            chunks.append(b"")
        return [self.mod.MAVLink_statustext_message(severity, c, self._statustext_id, i)
                for i, c in enumerate(chunks)]

    def _publish(self, force_all: bool = False) -> None:
        """Queue the due telemetry of t_us on every link and send one datagram per link."""
        prof = self._prof
        stats = self.stats
        tel = self.core.telemetry()
        self._tel = tel
        if prof:
            stats.lap("core")
        t = tel.t_us
        built: dict = {}           # message id -> (args, json): built once for all links
        hb_state = (tel.state_seq, tel.system_status)
        for lk in self.links:
            hb_now = hb_state != lk.hb_state
            if not (force_all or hb_now) and 0 <= t < lk.next_any:
                if lk.outbox:                       # nothing due: only the pending replies
                    self._flush(lk)
                continue
            iv = lk.intervals
            nd = lk.next_due
            soonest = None
            for mid in STREAM_ORDER:
                interval = iv[mid]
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
                    elif t >= due:
                        self._queue_built(lk, mid, tel, built)
                        nxt = due + interval
                        nd[mid] = nxt if nxt > t else t + interval
                nxt = nd.get(mid, -1)
                if soonest is None or nxt < soonest:
                    soonest = nxt
            lk.next_any = -1 if soonest is None else soonest
            self._flush(lk)

    def _queue_built(self, lk: _Link, mid: int, tel, built: dict) -> None:
        """Queue message `mid` built from `tel` (once per publish, shared by the links)."""
        b = built.get(mid)
        if b is None:
            b = built[mid] = [self._build[mid][1](tel), None]
        self._queue_args(lk, mid, b)

    def _queue_args(self, lk: _Link, mid: int, b: list) -> None:
        """Queue one message given as [constructor args, log JSON or None] (the JSON is filled in
        by the first link that logs it). Unsigned links frame it with wirelog.fastlink (the same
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
            lk.bundle_odometry_us = self._tel.t_us
        elif mid == HEARTBEAT:
            lk.last_hb_wall = time.monotonic()
            tel = self._tel
            lk.hb_state = (tel.state_seq, tel.system_status)
        prof = self._prof
        if prof:
            self.stats.lap("encode")
        rj = self._record_json
        if rj is not None:                     # wirelog.log.LogWriter: encoded once
            data = b[1]
            if data is None:
                data = b[1] = self._encode(sp.record(args))
            rj(self._out_topic[mid], self.core.t_us * 1000, data)
            if prof:
                self.stats.lap("log")
        elif self.recorder is not None:        # a plain record/event recorder
            self.recorder.record(self._out_topic[mid], self.core.t_us * 1000, sp.record(args))

    def _queue(self, lk: _Link, msg) -> None:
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
                                 _plain(msg.to_dict()))

    def _flush(self, lk: _Link) -> None:
        if lk.faults_down is not None and self._faults_on:
            self._flush_faulty(lk)
            return
        if not lk.outbox:
            return
        data = b"".join(lk.outbox)
        lk.outbox.clear()
        tm = self.timing
        if tm is not None and lk is self.api:
            odo = lk.bundle_odometry_us
            tm.bundle_odometry_us.append(-1 if odo is None else odo)
            tm.bundle_t_us.append(self.core.t_us)
        lk.bundle_odometry_us = None
        prof = self._prof
        if prof:
            self.stats.lap("encode")
        try:
            lk.sock.sendto(data, lk.remote)
            self.counters["datagrams_out"] += 1
        except OSError:
            pass  # nobody listening / peer gone: PX4 keeps streaming too
        if tm is not None and lk is self.api:
            tm.bundle_wall_ns.append(time.monotonic_ns())
        if prof:
            self.stats.lap("socket")

    # ------------------------------------------------------------------ link faults
    # With [link] faults the API link's datagrams pass through two wirelog.faults.LinkFaults on
    # simulated time, resolved to the control period: what the plant sends at t is handed to the
    # socket when its delivery time has come (at a later publish), what it receives at t is
    # acted on from the first step at or after its delivery time. Lockstep then waits only for
    # the answers to the ODOMETRY samples it actually delivered in this step (one per sample
    # newer than every sample delivered before: the client answers those and drops older and
    # duplicated ones); when none was delivered it steps at once, and the vehicle flies the
    # previous setpoint, as PX4 does.
    def _flush_faulty(self, lk: _Link) -> None:
        t = self.core.t_us
        if lk.outbox:
            lk.faults_down.send(t, (b"".join(lk.outbox), lk.bundle_odometry_us))
            lk.outbox.clear()
            lk.bundle_odometry_us = None
        due = lk.faults_down.due(t)
        if not due:
            return
        prof = self._prof
        if prof:
            self.stats.lap("encode")
        tm = self.timing
        for data, odo_us in due:
            try:
                lk.sock.sendto(data, lk.remote)
                self.counters["datagrams_out"] += 1
            except OSError:
                pass
            if tm is not None:
                tm.bundle_wall_ns.append(time.monotonic_ns())
                tm.bundle_t_us.append(t)
                tm.bundle_odometry_us.append(-1 if odo_us is None else odo_us)
            if odo_us is not None and odo_us > self._max_delivered_us:
                self._max_delivered_us = odo_us
                if self.in_lockstep:
                    self._awaiting.add(odo_us // 1000)
        if prof:
            self.stats.lap("socket")

    def _file_up(self, lk: _Link, addr, items: list) -> None:
        """A datagram received on a faulty link, parsed: filed for delivery. In lockstep its
        setpoints answering awaited samples count as answered now (they were sent now)."""
        aw = self._awaiting
        for it in items:
            if type(it) is dict:
                ms = it["time_boot_ms"]
            elif it.get_msgId() == SET_ATTITUDE_TARGET:
                ms = it.time_boot_ms
            else:
                continue
            if ms in aw:
                aw.discard(ms)
                if not aw:
                    if self.lockstep and self._fallback:
                        self._fallback = False
                        self._emit(Event(self.core.t_us, SEV_INFO, "lockstep: setpoints are "
                                         "back, lockstep resumed", "lockstep"))
                    if self.in_lockstep:
                        self._go = True
        lk.faults_up.send(self.core.t_us, (addr, items))

    def _deliver_up(self, lk: _Link) -> None:
        """Act on what the faulty link delivers by now (before the step integrates)."""
        for addr, items in lk.faults_up.due(self.core.t_us):
            if any(type(it) is dict or it.get_msgId() >= 0 for it in items):
                lk.remote = addr
            for it in items:
                if type(it) is dict:
                    self._handle_setpoint(it)
                else:
                    self._handle(lk, it)

    def _serve_idle(self, now: float) -> None:
        """No step now: send pending replies, and keep the HEARTBEAT alive on the wall clock."""
        tel = self.core.telemetry()
        self._tel = tel
        for lk in self.links:
            if now - lk.last_hb_wall >= WALL_HEARTBEAT_S or (tel.state_seq, tel.system_status) \
                    != lk.hb_state:
                self._queue_args(lk, HEARTBEAT, [self._heartbeat(tel), None])
            self._flush(lk)

    # ------------------------------------------------------------------ receiving
    def _receive(self, lk: _Link) -> None:
        mav = lk.mav
        prof = self._prof
        stats = self.stats
        counters = self.counters
        while True:
            try:
                data, addr = lk.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if prof:
                stats.lap("socket")
            counters["datagrams_in"] += 1
            packets = split(data) if lk.fast else None
            if packets is None:
                # anything but clean unsigned MAVLink 2 packets: pymavlink, as before
                msgs, bad, truncated = _parse_one(mav, data)
                if bad:
                    counters["garbage"] += 1
                if truncated:   # a truncated packet at the end of this datagram
                    counters["truncated"] += 1
                    counters["garbage"] += 1
                if lk.faults_up is not None and self._faults_on:
                    self._file_up(lk, addr, msgs)
                    if self._go:
                        return
                    continue
                if any(m.get_msgId() >= 0 for m in msgs):
                    lk.remote = addr        # a MAVLink peer: this link now replies to it
                if prof:
                    stats.lap("decode")
                for msg in msgs:
                    self._handle(lk, msg)
                if self._go:
                    return
                continue
            # the lockstep hot path: SET_ATTITUDE_TARGET decoded here, the rest by pymavlink
            items = []
            peer = False
            sp = self._sp_spec
            for mid, _sys, _comp, payload, raw in packets:
                if mid == SET_ATTITUDE_TARGET and self.codec.check(raw, sp.extra):
                    items.append(sp.decode(payload))
                    peer = True
                else:
                    msgs, bad, _t = _parse_one(mav, raw)
                    if bad:
                        counters["garbage"] += 1
                    items.extend(msgs)
                    if not peer and any(m.get_msgId() >= 0 for m in msgs):
                        peer = True
            if lk.faults_up is not None and self._faults_on:
                self._file_up(lk, addr, items)
                if self._go:
                    return
                continue
            if peer:
                lk.remote = addr
            if prof:
                stats.lap("decode")
            for it in items:
                if type(it) is dict:
                    self._handle_setpoint(it)
                else:
                    self._handle(lk, it)
            if self._go:
                return      # lockstep: the awaited setpoint is in; step now (no EAGAIN drain)

    def _handle_setpoint(self, d: dict) -> None:
        """`_handle` of a SET_ATTITUDE_TARGET decoded by wirelog.fastlink (a dict: the same
        values and log record as pymavlink's message)."""
        self.counters["packets_in"] += 1
        if self.recorder is not None:
            self.recorder.record("/mavlink/in/SET_ATTITUDE_TARGET", self.core.t_us * 1000, d)
            if self._prof:
                self.stats.lap("log")
        if d["target_system"] not in (0, px4.PLANT_SYSID):
            return
        self._on_setpoint_values(d["type_mask"], d["time_boot_ms"], d["body_roll_rate"],
                                 d["body_pitch_rate"], d["body_yaw_rate"], d["thrust"])
        if self._prof:
            self.stats.lap("core")

    def _handle(self, lk: _Link, msg) -> None:
        mid = msg.get_msgId()
        if mid < 0:
            if msg.get_type() == "BAD_DATA":
                reason = str(getattr(msg, "reason", ""))
                if "signature" in reason.lower():
                    self.counters["unsigned_dropped"] += 1
                else:
                    self.counters["garbage"] += 1
            else:
                self.counters["unknown_messages"] += 1
            return
        if msg.get_type().startswith("UNKNOWN"):
            self.counters["unknown_messages"] += 1
            return
        self.counters["packets_in"] += 1
        if self.recorder is not None:
            self.recorder.record(f"/mavlink/in/{msg.get_type()}", self.core.t_us * 1000,
                                 _plain(msg.to_dict()))
        target = getattr(msg, "target_system", 0)
        if target not in (0, px4.PLANT_SYSID):
            return
        if mid == SET_ATTITUDE_TARGET:
            self._on_setpoint_values(msg.type_mask, msg.time_boot_ms, msg.body_roll_rate,
                                     msg.body_pitch_rate, msg.body_yaw_rate, msg.thrust)
        elif mid in (COMMAND_LONG, COMMAND_INT):
            if msg.target_component not in (0, px4.PLANT_COMPID):
                return
            self._on_command(lk, msg)
        elif mid == HEARTBEAT:
            if lk is self.api and self.lockstep and not self._stepped:
                self._hello = True      # a client announced itself: the boot bundle at once
        elif mid == PING:
            if msg.target_system == 0 and msg.target_component == 0:   # a request: answer it
                self._queue(lk, self.mod.MAVLink_ping_message(
                    msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))
        elif mid == TIMESYNC:
            if msg.tc1 == 0:
                self._queue(lk, self.mod.MAVLink_timesync_message(self.core.t_us * 1000,
                                                                  msg.ts1))
        elif mid == PARAM_REQUEST_LIST:
            for i in range(len(self.params)):
                self._queue(lk, self._param_value(i))
        elif mid == PARAM_REQUEST_READ:
            self._on_param_read(lk, msg)
        elif mid == PARAM_SET:
            self._on_param_read(lk, msg, by_name=True)   # read-only: echo the current value
        elif mid == MISSION_REQUEST_LIST:
            self._queue(lk, self.mod.MAVLink_mission_count_message(
                msg.get_srcSystem(), msg.get_srcComponent(), 0,
                getattr(msg, "mission_type", 0)))

    def _on_setpoint_values(self, mask: int, time_boot_ms: int, roll: float, pitch: float,
                            yaw: float, thrust: float) -> None:
        # body rates and thrust must be used (bits 0-2, 6 clear); the attitude must be ignored
        if (mask & 0x47) or not (mask & 0x80):
            self.counters["setpoints_bad_type_mask"] += 1
            return
        core = self.core
        if self._faults_on:          # delivered by the faulty link: applied, as PX4 does
            core.setpoint(roll, pitch, yaw, thrust, time_boot_ms)
            return
        if self.lockstep:
            expected = core.t_us // 1000
            if self.in_lockstep:
                if self._go or (self._stepped and time_boot_ms != expected):
                    self.counters["setpoints_stale"] += 1
                    return
                if core.setpoint(roll, pitch, yaw, thrust, time_boot_ms):
                    self._go = True
                return
            if time_boot_ms == expected and self._stepped:   # the offboard is back
                if core.setpoint(roll, pitch, yaw, thrust, time_boot_ms):
                    self._fallback = False
                    self._go = True
                    self._emit(Event(core.t_us, SEV_INFO, "lockstep: setpoints are back, "
                                     "lockstep resumed", "lockstep"))
                return
        core.setpoint(roll, pitch, yaw, thrust, time_boot_ms)

    def _timed_setpoint_values(self, mask: int, time_boot_ms: int, roll: float, pitch: float,
                               yaw: float, thrust: float) -> None:
        """`_on_setpoint_values` with --timing: stamps (wall, time_boot_ms) of accepted ones."""
        t_ns = time.monotonic_ns()
        counters = self.core.counters
        n = counters["setpoints_accepted"]
        PlantServer._on_setpoint_values(self, mask, time_boot_ms, roll, pitch, yaw, thrust)
        if counters["setpoints_accepted"] != n:
            self.timing.setpoint_arrival_ns.append(t_ns)
            self.timing.setpoint_time_boot_ms.append(int(time_boot_ms))

    def _on_command(self, lk: _Link, msg) -> None:
        self.counters["commands_in"] += 1
        cmd = msg.command
        if msg.get_msgId() == COMMAND_INT:
            params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y),
                      msg.z)
        else:
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                      msg.param7)
        follow = []
        if cmd == MAV_CMD_SET_MESSAGE_INTERVAL:
            ok = _finite_int(params[0]) and lk.set_interval(int(params[0]), params[1])
            result = MAV_RESULT_ACCEPTED if ok else MAV_RESULT_DENIED
        elif cmd == MAV_CMD_GET_MESSAGE_INTERVAL:
            if _finite_int(params[0]) and int(params[0]) in lk.intervals:
                mid = int(params[0])
                iv = lk.intervals[mid]
                follow.append(self.mod.MAVLink_message_interval_message(mid, iv if iv > 0 else -1))
                result = MAV_RESULT_ACCEPTED
            else:
                result = MAV_RESULT_DENIED
        elif cmd == MAV_CMD_REQUEST_MESSAGE:
            mid = int(params[0]) if _finite_int(params[0]) else -1
            if mid not in self._build:
                result = MAV_RESULT_DENIED
            else:
                follow.append(self._message(mid, self.core.telemetry()))
                result = MAV_RESULT_ACCEPTED
        elif cmd == MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            follow.append(self._message(AUTOPILOT_VERSION, None))
            result = MAV_RESULT_ACCEPTED
        else:
            seq = self.core.state_seq
            result, _text = self.core.command(cmd, params)
            for ev in self.core.drain_events():
                self._emit(ev)
            if self.core.state_seq != seq:   # the very next HEARTBEAT shows the change
                tel = self.core.telemetry()
                self._tel = tel
                for other in self.links:
                    self._queue_args(other, HEARTBEAT, [self._heartbeat(tel), None])
        self._queue(lk, self.mod.MAVLink_command_ack_message(
            cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        for m in follow:
            self._queue(lk, m)

    def _param_value(self, i: int):
        name, value, ptype = self.params[i]
        if ptype == 6:   # INT32, byte-wise in the float field (PARAM_ENCODE_BYTEWISE)
            fval = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        else:
            fval = float(value)
        return self.mod.MAVLink_param_value_message(name.encode(), fval, ptype, len(self.params), i)

    def _on_param_read(self, lk: _Link, msg, by_name: bool = False) -> None:
        pid = msg.param_id
        if isinstance(pid, (bytes, bytearray)):
            pid = pid.decode("ascii", errors="replace")
        pid = pid.rstrip("\x00")
        idx = -1 if by_name else getattr(msg, "param_index", -1)
        for i, (name, _v, _t) in enumerate(self.params):
            if (idx >= 0 and i == idx) or (idx < 0 and name == pid):
                self._queue(lk, self._param_value(i))
                return

    # ------------------------------------------------------------------ message builders
    # Each returns the constructor arguments of its pymavlink class (self._build); the stream
    # frames them with wirelog.fastlink, `_message` makes the pymavlink object.
    def _message(self, mid: int, tel):
        cls, builder = self._build[mid]
        return cls(*builder(tel))

    def _heartbeat(self, tel):
        return (2, 12, tel.base_mode, tel.custom_mode, tel.system_status, 3)

    def _sys_status(self, tel):
        bits = (1 | 2 | 1024 | 2048 | 4096 | 8192 | 16384 | 32768 | 2097152)
        health = bits if tel.estimate_valid else (1 | 2 | 1024 | 2048 | 32768)
        if tel.estimate_valid:
            health |= 268435456   # pre-arm checks pass
        present = bits | 268435456
        c = self.counters
        return (present, present, health, 0, 16200, -1, 100, 0,
                min(c["garbage"] + c["truncated"], 65535), 0, 0, 0, 0)

    def _extended_sys_state(self, tel):
        return (0, tel.landed_state)

    def _tool_wrench(self, tel):
        return (tel.wrench_time_us, tel.force_frd_n, tel.torque_frd_nm)

    def _highres_imu(self, tel):
        a, g = tel.accel_frd_m_s2, tel.gyro_frd_rad_s
        alt = -tel.position_ned_m[2]
        return (tel.t_us, a[0], a[1], a[2], g[0], g[1], g[2], 0.0, 0.0, 0.0,
                1013.25 * math.exp(-alt / 8434.0), 0.0, alt, 20.0, 0x3F, 0)

    def _attitude_quaternion(self, tel):
        q, w = tel.quaternion_wxyz, tel.body_rates_frd_rad_s
        return (tel.t_us // 1000, q[0], q[1], q[2], q[3], w[0], w[1], w[2], (0.0, 0.0, 0.0, 0.0))

    def _local_position_ned(self, tel):
        p, v = tel.position_ned_m, tel.velocity_ned_m_s
        return (tel.t_us // 1000, p[0], p[1], p[2], v[0], v[1], v[2])

    def _debug_vect(self, tel):
        f = tel.force_frd_n
        return (b"TOOL_F", tel.wrench_time_us, f[0], f[1], f[2])

    def _attitude_target(self, tel):
        w = tel.rates_sp_frd_rad_s
        mask = 128 if tel.mode == "OFFBOARD" else 0
        return (tel.t_us // 1000, mask, tel.attitude_sp_wxyz, w[0], w[1], w[2],
                tel.thrust_sp_norm)

    def _odometry(self, tel):
        p, v, q, w = (tel.position_ned_m, tel.velocity_ned_m_s, tel.quaternion_wxyz,
                      tel.body_rates_frd_rad_s)
        return (tel.t_us, 1, 12, p[0], p[1], p[2], q, v[0], v[1], v[2], w[0], w[1], w[2],
                self._nan_cov, self._nan_cov, 0, 8, 100 if tel.estimate_valid else 0)

    def _home_position(self, tel):
        h = tel.home_ned_m
        return (SITL_HOME_LAT_E7, SITL_HOME_LON_E7, SITL_HOME_ALT_MM, h[0], h[1], h[2],
                (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, tel.t_us)

    def _autopilot_version(self, _tel):
        caps = (1 | 2 | 4 | 8 | 16 | 64 | 8192)  # MISSION_FLOAT, PARAM_FLOAT, MISSION_INT,
        # COMMAND_INT, PARAM_ENCODE_BYTEWISE, SET_ATTITUDE_TARGET, MAVLINK2
        return (caps, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x4145524F,
                [0] * 18)


def _finite_int(x) -> bool:
    try:
        return math.isfinite(x) and abs(x) < 2 ** 31
    except TypeError:
        return False
