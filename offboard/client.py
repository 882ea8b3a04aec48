"""The offboard MAVLink client: the shell around `offboard.core.OffboardCore` (WIRE.md).

It owns one UDP socket (`udpin:0.0.0.0:14540` by default), parses with the dialect's
`parse_buffer`, waits for the autopilot's HEARTBEAT, asks for the telemetry rates it needs, and then
answers every ODOMETRY sample with one SET_ATTITUDE_TARGET stamped with that sample's time
(`time_boot_ms`), so lockstep is exact. Commands the core asks for (arm, modes) go out as
COMMAND_LONG; rejections are reported with the autopilot's STATUSTEXT reason and retried by the core.

Control runs on telemetry time only. The wall clock is used for link supervision alone: no
HEARTBEAT from the autopilot for `PLANT_LOSS_S` means the plant is lost (one line, exit 1).
"""

from __future__ import annotations

import math
import select
import signal
import socket
import sys
import time
from dataclasses import dataclass, field

from wirelog import px4

PLANT_LOSS_S = 3.0           # wall-clock seconds without an autopilot HEARTBEAT
STOP_TIMEOUT_S = 20.0        # wall-clock bound on a clean stop (land, disarm) after Ctrl-C/SIGTERM
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED",
                    4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED"}
LANDED_STATE_ON_GROUND = 1


MAX_TIME_US = (2**32 - 1) * 1000
"""Telemetry stamped later than this cannot be answered (SET_ATTITUDE_TARGET time_boot_ms is
uint32 ms): such a sample is invalid."""


def _odometry_ok(msg) -> bool:
    """A usable ODOMETRY: finite state, a unit quaternion (within 10 %), a representable time."""
    vals = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.rollspeed, msg.pitchspeed,
            msg.yawspeed, *msg.q)
    if not all(map(math.isfinite, vals)) or not 0 <= msg.time_usec < MAX_TIME_US:
        return False
    if max(abs(v) for v in vals) > 1e6:
        return False
    qn = math.sqrt(sum(v * v for v in msg.q))
    return 0.9 < qn < 1.1


def _unit(q) -> tuple:
    n = math.sqrt(sum(v * v for v in q))
    return tuple(float(v) / n for v in q)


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
    last_heartbeat_wall: float = 0.0
    seen_autopilot: bool = False
    wrench_time_us: int | None = None
    force_frd_n: tuple = (0.0, 0.0, 0.0)
    torque_frd_nm: tuple = (0.0, 0.0, 0.0)
    odometry: object = None
    last_step_t_us: int = -1
    statustexts: list = field(default_factory=list)


class OffboardClient:
    """One offboard session over UDP. `run()` returns the process exit code."""

    def __init__(self, mission, *, connect: str = "udpin:0.0.0.0:14540", recorder=None,
                 progress=None, signing_key: bytes | None = None):
        from offboard.core import OffboardCore
        from wirelog import dialect

        self.mission = mission
        self.core = OffboardCore(mission)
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
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as e:
            raise LinkError(f"cannot listen on {host}:{port}: {e.strerror}") from None
        self.sock.setblocking(False)
        self.peer = None
        self.link = _Link()
        self.outbox: list[bytes] = []
        self.stop_requested = False
        self.outcome: str | None = None
        self.control_period_us = 1_000_000 // mission.plant.control_rate_hz
        self.max_t_us = int(mission.run.max_duration_s * 1e6)
        self.last_hb_sent_t_us = -10**12
        self.rates_requested = False
        self.pending_cmd: dict[int, str] = {}
        self.counters = {"packets_in": 0, "bad_packets": 0, "bad_telemetry": 0, "setpoints_out": 0,
                         "commands_out": 0}

    # ---------------------------------------------------------------- sending
    def _queue(self, msg) -> None:
        self.outbox.append(msg.pack(self.mav))

    def _flush(self) -> None:
        if self.outbox and self.peer is not None:
            data = b"".join(self.outbox)
            try:
                self.sock.sendto(data, self.peer)
            except OSError:
                pass  # the plant is gone; plant-loss supervision reports it
        self.outbox.clear()

    def _command(self, command: int, params: tuple, label: str) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self._queue(self.mav_mod.MAVLink_command_long_message(
            px4.PLANT_SYSID, px4.PLANT_COMPID, command, 0, *p))
        self.pending_cmd[command] = label
        self.counters["commands_out"] += 1

    def _request(self, what: str) -> None:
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
        interval_us = float(self.control_period_us)
        for msg_id, interval in ((m.MAVLINK_MSG_ID_ODOMETRY, interval_us),
                                 (m.MAVLINK_MSG_ID_TOOL_WRENCH, interval_us),
                                 (m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 200_000.0)):
            self._command(MAV_CMD_SET_MESSAGE_INTERVAL, (float(msg_id), interval), "rates")
        self.rates_requested = True

    # ---------------------------------------------------------------- receiving
    def _handle(self, msg) -> None:
        t = msg.get_type()
        if t == "BAD_DATA":
            self.counters["bad_packets"] += 1
            return
        self.counters["packets_in"] += 1
        if msg.get_srcSystem() != px4.PLANT_SYSID:
            return
        lk = self.link
        if t == "ODOMETRY":
            if _odometry_ok(msg):
                lk.odometry = msg
            else:
                self.counters["bad_telemetry"] += 1
        elif t == "TOOL_WRENCH":
            f, tq = tuple(msg.force), tuple(msg.torque)
            if (0 <= msg.time_usec < MAX_TIME_US and all(map(math.isfinite, f))
                    and all(map(math.isfinite, tq))):
                lk.wrench_time_us = int(msg.time_usec)
                lk.force_frd_n = f
                lk.torque_frd_nm = tq
            else:
                self.counters["bad_telemetry"] += 1
        elif t == "HEARTBEAT":
            if msg.get_srcComponent() != px4.PLANT_COMPID:
                return
            lk.last_heartbeat_wall = time.monotonic()
            lk.seen_autopilot = msg.autopilot == self.mav_mod.MAV_AUTOPILOT_PX4
            lk.armed = bool(msg.base_mode & px4.BASE_MODE_SAFETY_ARMED)
            lk.mode = px4.mode_name(msg.custom_mode)
            lk.system_status = msg.system_status
        elif t == "EXTENDED_SYS_STATE":
            lk.landed = msg.landed_state == LANDED_STATE_ON_GROUND
        elif t == "COMMAND_ACK":
            label = self.pending_cmd.pop(msg.command, None)
            if label and msg.result != 0 and label != "rates":
                reason = lk.statustexts[-1] if lk.statustexts else ""
                self._event("warning", "command_rejected",
                            f"{label}: {MAV_RESULT_NAMES.get(msg.result, msg.result)}"
                            + (f" ({reason})" if reason else ""))
        elif t == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            lk.statustexts.append(text.rstrip("\x00"))
            del lk.statustexts[:-8]

    def _event(self, level: str, name: str, text: str) -> None:
        t_ns = max(self.link.last_step_t_us, 0) * 1000
        if self.recorder is not None:
            self.recorder.event(t_ns, level, name, text)

    # ---------------------------------------------------------------- control
    def _sample(self):
        from offboard.core import Sample

        o = self.link.odometry
        return Sample(
            t_us=int(o.time_usec),
            position_ned_m=(float(o.x), float(o.y), float(o.z)),
            velocity_ned_m_s=(float(o.vx), float(o.vy), float(o.vz)),
            quaternion_wxyz=_unit(o.q),
            body_rates_frd_rad_s=(float(o.rollspeed), float(o.pitchspeed), float(o.yawspeed)),
            wrench_time_us=self.link.wrench_time_us,
            force_frd_n=self.link.force_frd_n,
            torque_frd_nm=self.link.torque_frd_nm,
            armed=self.link.armed,
            mode=self.link.mode,
            landed=self.link.landed,
        )

    def _control_step(self) -> None:
        s = self._sample()
        self.link.last_step_t_us = s.t_us
        out = self.core.step(s)
        r = out.rates_sp_frd_rad_s
        thrust = out.thrust_norm
        if not all(math.isfinite(v) for v in (*r, thrust)):
            r, thrust = (0.0, 0.0, 0.0), 0.0   # never send garbage; the core's monitor aborts
        self._queue(self.mav_mod.MAVLink_set_attitude_target_message(
            s.t_us // 1000, px4.PLANT_SYSID, px4.PLANT_COMPID, 128, [1.0, 0.0, 0.0, 0.0],
            r[0], r[1], r[2], thrust))
        self.counters["setpoints_out"] += 1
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
        if self.progress is not None:
            self.progress(out.status)
        if out.done and self.outcome is None:
            self.outcome = out.outcome or "completed"
            self._event("info" if self.outcome == "completed" else "error", "outcome",
                        self.outcome)
        elif s.t_us > self.max_t_us and self.outcome is None:
            self.outcome = f"aborted: time limit of {self.mission.run.max_duration_s:g} s reached"
            self._request("hold")
            self._event("error", "outcome", self.outcome)

    # ---------------------------------------------------------------- loop
    def run(self) -> int:
        """Fly until the mission ends, the plant is lost or a stop is requested. Exit code."""
        start = time.monotonic()
        stop_started = None
        buf_size = 65535
        while True:
            now = time.monotonic()
            lk = self.link
            if lk.last_heartbeat_wall:
                if now - lk.last_heartbeat_wall > PLANT_LOSS_S:
                    raise LinkError(f"plant lost: no HEARTBEAT for {PLANT_LOSS_S:g} s "
                                    f"(last sample t = {lk.last_step_t_us / 1e6:.3f} s)")
            elif now - start > 30.0:
                raise LinkError("no autopilot HEARTBEAT within 30 s: is the plant running?")
            if self.stop_requested and stop_started is None:
                stop_started = now
                self._event("warning", "stop", "stop requested: landing, then disarm")
                if not lk.landed:
                    self._request("land")
                elif lk.armed:
                    self._request("disarm")
                self._flush()
            if stop_started is not None:
                if not lk.armed or now - stop_started > STOP_TIMEOUT_S:
                    return 130 if self.outcome is None else self._exit_code()
            if self.outcome is not None and not self.stop_requested:
                return self._exit_code()
            try:
                ready, _, _ = select.select([self.sock], [], [], 0.2)
            except InterruptedError:
                continue
            if not ready:
                continue
            stepped = False
            while True:
                try:
                    data, addr = self.sock.recvfrom(buf_size)
                except BlockingIOError:
                    break
                except OSError:
                    break
                self.peer = addr
                try:
                    msgs = self.mav.parse_buffer(data) or []
                except Exception:  # malformed input never stops the client
                    self.counters["bad_packets"] += 1
                    msgs = []
                for msg in msgs:
                    self._handle(msg)
                o = self.link.odometry
                if o is not None and int(o.time_usec) != self.link.last_step_t_us:
                    if not self.rates_requested and self.link.seen_autopilot:
                        self._request_rates()
                    self._control_step()
                    stepped = True
                    self._flush()
            if not stepped:
                self._flush()

    def _exit_code(self) -> int:
        return 0 if self.outcome == "completed" else 1

    def close(self) -> None:
        self.sock.close()


def install_stop_handlers(client: OffboardClient) -> None:
    """Ctrl-C / SIGTERM: stop cleanly (land, disarm) instead of dying mid-air."""
    def handler(signum, frame):
        if client.stop_requested:
            raise KeyboardInterrupt
        client.stop_requested = True
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def main_loop(mission, *, connect: str, recorder=None, progress=None, signing_key=None) -> int:
    """Run one offboard session; user-facing failures become one line on stderr and exit 1."""
    try:
        client = OffboardClient(mission, connect=connect, recorder=recorder, progress=progress,
                                signing_key=signing_key)
    except LinkError as e:
        print(f"aerotool offboard: {e}", file=sys.stderr)
        return 1
    install_stop_handlers(client)
    try:
        code = client.run()
        if client.outcome and client.outcome != "completed":
            print(f"aerotool offboard: {client.outcome}", file=sys.stderr)
        return code
    except LinkError as e:
        if recorder is not None:
            recorder.event(max(client.link.last_step_t_us, 0) * 1000, "error", "outcome",
                           f"aborted: {e}")
        print(f"aerotool offboard: {e}", file=sys.stderr)
        return 1
    finally:
        if recorder is not None:
            recorder.record("/offboard/counters", max(client.link.last_step_t_us, 0) * 1000,
                            dict(client.counters))
        client.close()
