"""The plant's receiving side (PX4's mavlink_receiver): each datagram parsed on its own, the
lockstep hot path (SET_ATTITUDE_TARGET decoded by wire.fastlink), the rest and every odd case
(garbage, truncation, signing, MAVLink 1) by pymavlink; per-message handlers (setpoints, commands,
parameters, PING, TIMESYNC; the mission protocol in missions.py); the setpoint's lockstep rules. The type-mask rule is
wire.wire's. Contract: docs/WIRE.md.
"""

from __future__ import annotations

import time

from aerotool.wire import px4, wire
from aerotool.wire.fastlink import plain_dict, split

from aerotool.mission import geo

from .. import offboard_setpoints as OS
from ..autopilot import SEV_CRITICAL, SEV_INFO, yaw_of
from ..core import Event
from .ids import (
    COMMAND_INT, COMMAND_LONG, HEARTBEAT, PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET,
    PING, SET_ATTITUDE_TARGET, TIMESYNC,
)
from .missions import MISSION_MESSAGES

SET_POSITION_TARGET_LOCAL_NED, SET_POSITION_TARGET_GLOBAL_INT = 84, 86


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


class Receiver:
    """PlantServer's receiving side (a mixin)."""

    # ------------------------------------------------------------------ receiving
    def _receive(self, lk) -> None:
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
                self._rates_in_datagram = OS.has_rate_setpoint(msgs)
                for msg in msgs:
                    self._handle(lk, msg)
                self._rates_in_datagram = False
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
            self._rates_in_datagram = OS.has_rate_setpoint(items)
            for it in items:
                if type(it) is dict:
                    self._handle_setpoint(it)
                else:
                    self._handle(lk, it)
            self._rates_in_datagram = False
            if self._go:
                return      # lockstep: the awaited setpoint is in; step now (no EAGAIN drain)

    def _handle_setpoint(self, d: dict) -> None:
        """`_handle` of a SET_ATTITUDE_TARGET decoded by wire.fastlink (a dict: the same
        values and log record as pymavlink's message)."""
        self.counters["packets_in"] += 1
        if self.recorder is not None:
            self.recorder.record("/mavlink/in/SET_ATTITUDE_TARGET", self.core.t_us * 1000, d)
            if self._prof:
                self.stats.lap("log")
        if d["target_system"] not in (0, self.sysid):
            return
        if OS.attitude_target_kind(d["type_mask"]) == "attitude":
            self._on_attitude_target(d["type_mask"], d["q"], d["thrust"], d.get("thrust_body"),
                                     d["time_boot_ms"])
            return
        self._on_setpoint_values(d["type_mask"], d["time_boot_ms"], d["body_roll_rate"],
                                 d["body_pitch_rate"], d["body_yaw_rate"], d["thrust"])
        if self._prof:
            self.stats.lap("core")

    def _handle(self, lk, msg) -> None:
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
                                 plain_dict(msg))
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.sysid):
            return
        if mid == SET_ATTITUDE_TARGET:
            if OS.attitude_target_kind(msg.type_mask) == "attitude":
                self._on_attitude_target(msg.type_mask, msg.q, msg.thrust,
                                         getattr(msg, "thrust_body", None), msg.time_boot_ms)
                return
            self._on_setpoint_values(msg.type_mask, msg.time_boot_ms, msg.body_roll_rate,
                                     msg.body_pitch_rate, msg.body_yaw_rate, msg.thrust)
        elif mid == SET_POSITION_TARGET_LOCAL_NED:
            self._on_position_target_local(msg)
        elif mid == SET_POSITION_TARGET_GLOBAL_INT:
            self._on_position_target_global(msg)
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
                # tc1: when a setpoint sent with it acts: PX4's loop, when it arrived (the link's
                # delivery time); the paper's, at the control step it is handled in
                if not self._intra_period:
                    t = self.core.t_us
                elif self._rx_t_us is not None:
                    t = self._rx_t_us
                else:
                    t = self._link_now_us()
                self._queue(lk, self.mod.MAVLink_timesync_message(t * 1000, msg.ts1))
        elif mid == PARAM_REQUEST_LIST:
            self._on_param_list(lk, msg)
        elif mid == PARAM_REQUEST_READ:
            self._on_param_read(lk, msg)
        elif mid == PARAM_SET:
            self._on_param_set(lk, msg)
        elif mid in MISSION_MESSAGES:
            self._on_mission(lk, msg)                   # missions.py

    def _on_setpoint_values(self, mask: int, time_boot_ms: int, roll: float, pitch: float,
                            yaw: float, thrust: float) -> None:
        # body rates and thrust must be used (bits 0-2, 6 clear); the attitude must be ignored
        if not wire.setpoint_usable(mask):
            self.counters["setpoints_bad_type_mask"] += 1
            return
        core = self.core
        if self._faults_on:          # delivered by the faulty link: applied, as PX4 does, from
            #                          its delivery time on (Link._deliver_up)
            core.setpoint(roll, pitch, yaw, thrust, time_boot_ms, self._rx_t_us)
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
        # real time: it acts from when it arrived, inside the period the plant simulates next
        core.setpoint(roll, pitch, yaw, thrust, time_boot_ms,
                      self._link_now_us() if self._intra_period else None)

    # ------------------------------------------------------------------ PX4's other setpoints
    def _setpoint_dropped(self, name: str, why: str) -> None:
        """PX4's mavlink_log_critical for a dropped setpoint (once per reason: not 20 Hz)."""
        self.counters["setpoints_dropped"] = self.counters.get("setpoints_dropped", 0) + 1
        seen = self.__dict__.setdefault("_drop_reasons", set())
        if (name, why) not in seen:
            seen.add((name, why))
            self._emit(Event(self.core.t_us, SEV_CRITICAL, f"{name} {why}", "offboard"))

    def _on_attitude_target(self, mask: int, q, thrust: float, thrust_body,
                            time_boot_ms: int | None = None) -> None:
        """SET_ATTITUDE_TARGET with an attitude: PX4's attitude controller flies it. In lockstep
        it answers the sample, as a rate setpoint does, when its time_boot_ms is the sample's
        (`_att_answer`, settled by the server loop): an offboard flying attitude setpoints alone
        (benchmarks/px4_steps.py) steps the plant. One in the same datagram as a rate setpoint
        (the offboard's hand-over ahead of the step's rate setpoint before HOLD / LAND) is
        counted (attitude_superseded) and not flown: the rate setpoint answers the sample."""
        if self._rates_in_datagram:
            # a rate setpoint in the same datagram: PX4's commander takes the latest
            # offboard_control_mode (the rate message's), so its control mode stays rates and
            # only its vehicle_attitude_setpoint topic changes, which the replica does not model
            self.counters["attitude_superseded"] += 1
            return
        ok = self.core.attitude_setpoint(tuple(q), OS.attitude_thrust(mask, thrust, thrust_body))
        if (ok and self.lockstep and self.in_lockstep and not self._faults_on and self._stepped
                and time_boot_ms == self.core.t_us // 1000):
            self._att_answer = True

    def _on_position_target_local(self, msg) -> None:
        heading = yaw_of(self.core.estimate[2])
        sp, why = OS.local_ned_setpoint(
            msg.type_mask, msg.coordinate_frame, (msg.x, msg.y, msg.z),
            (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz), msg.yaw, msg.yaw_rate,
            heading)
        if sp is None:
            if why.startswith("no "):
                return                  # nothing PX4 would take: not even proof of life
            self._setpoint_dropped("SET_POSITION_TARGET_LOCAL_NED", why)
            return
        self.core.trajectory_setpoint(sp)

    def _on_position_target_global(self, msg) -> None:
        core = self.core
        proj = geo.of_origin(self.mission.origin)
        home_alt = proj.alt0_amsl_m - core.home_ned_m[2]
        sp, why = OS.global_int_setpoint(
            msg.type_mask, msg.coordinate_frame, msg.lat_int, msg.lon_int, msg.alt,
            (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz), msg.yaw, msg.yaw_rate,
            proj.to_ned, home_alt)
        if sp is None:
            if why.startswith("no "):
                return
            self._setpoint_dropped("SET_POSITION_TARGET_GLOBAL_INT", why)
            return
        core.trajectory_setpoint(sp)

    def _timed_setpoint_values(self, mask: int, time_boot_ms: int, roll: float, pitch: float,
                               yaw: float, thrust: float) -> None:
        """`_on_setpoint_values` with --timing: stamps (wall, time_boot_ms) of accepted ones."""
        t_ns = time.monotonic_ns()
        counters = self.core.counters
        n = counters["setpoints_accepted"]
        Receiver._on_setpoint_values(self, mask, time_boot_ms, roll, pitch, yaw, thrust)
        if counters["setpoints_accepted"] != n:
            self.timing.setpoint_arrival_ns.append(t_ns)
            self.timing.setpoint_time_boot_ms.append(int(time_boot_ms))
