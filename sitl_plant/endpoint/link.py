"""The plant's UDP links and the link-fault shell: one `_Link` per MAVLink link (socket, peer
address, encoder / parser with its sequence numbers and signing, stream schedule, outbox), sending
a bundle as one datagram (`Link._flush`), and the [link] fault model of the API link on simulated
time (wire.faults.LinkShell, shared with the in-process runner; see the comment above
`_flush_faulty`). Contract:
docs/WIRE.md; rules for the I/O: docs/PERFORMANCE.md 2-3.
"""

from __future__ import annotations

import math
import socket
import time

from aerotool.wire import px4
from aerotool.wire.faults import LinkShell

from .. import offboard_setpoints as OS
from ..autopilot import SEV_INFO
from ..core import Event
from .ids import HEARTBEAT, SET_ATTITUDE_TARGET, TIMESYNC
from .streams import StreamIntervals


class BindError(OSError):
    """A port could not be bound (one line for the user)."""


class _Link(StreamIntervals):
    """One MAVLink UDP link: socket, peer address, encoder/parser, stream rates, outbox."""

    def __init__(self, name, mod, host, bind_port, remote, intervals, period_us, signing_key,
                 link_id, *, compid: int = px4.PLANT_COMPID, min_us: dict | None = None,
                 sysid: int = px4.PLANT_SYSID):
        self.name = name
        self.mav = mod.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.fast = signing_key is None     # unsigned: wire.fastlink (same bytes); else pymavlink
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
        self._init_streams(intervals, period_us, min_us)
        self.outbox: list[bytes] = []
        self.last_hb_wall = -math.inf
        self.hb_state = None
        self.shell: LinkShell | None = None          # [link] faults (the API link only)
        self.faults_up = self.faults_down = None     # its two LinkFaults
        self.bundle_odometry_us: int | None = None   # ODOMETRY time_usec in the outbox, if any
        self.last_odometry_us: int | None = None     # ... of the last ODOMETRY queued


class Link:
    """PlantServer's datagram output and the link-fault shell (a mixin)."""

    def _flush(self, lk) -> None:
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
    # With [link] faults the API link's datagrams pass through two wire.faults.LinkFaults on
    # simulated time. What the plant sends at t is handed to the socket when its delivery time
    # t + d has come: in real time at that wall time (the run loop wakes for it, `_link_now_us`),
    # in lockstep before the plant simulates the period it falls in (the offboard answers in no
    # simulated time, so its answer leaves at t + d: `_file_up` files it then). What the plant
    # receives is delivered at its own time: a setpoint delivered inside the coming period acts
    # from that physics step on with PX4's rate loop (`_deliver_up`, PlantCore.setpoint's
    # at_us: the kernel holds the previous setpoint until then), as PX4's rate controller takes
    # the newest setpoint at its next run; the rest of such a datagram (commands, parameters)
    # waits for the next period's start. With the paper's rate loop, which acts at its control
    # steps, everything is delivered at the first step at or after its time. Lockstep waits only
    # for the answers to the ODOMETRY samples it delivered for the coming period (one per sample
    # newer than every sample delivered before: the client answers those and drops older and
    # duplicated ones); when none was delivered it steps at once, and the vehicle flies the
    # previous setpoint, as PX4 does. With the paper's loop (it acts at its control steps) all of
    # it is resolved to the control period: sent, filed and delivered at the steps.
    def _link_now_us(self) -> int:
        """Simulated time now on the link: in real time the period's start plus the wall time
        since it (scaled by the speed); in lockstep the core's time."""
        t = self.core.t_us
        if self.in_lockstep:
            return t
        return t + max(0, int((time.monotonic() - self._t_wall) * self.speed * 1e6))

    def _flush_faulty(self, lk) -> None:
        sh = lk.shell
        t, until = sh.window(self.core.t_us, self.period_us, self.in_lockstep,
                             self._link_now_us())
        if lk.outbox:
            sh.send_down(t, b"".join(lk.outbox), lk.bundle_odometry_us)
            lk.outbox.clear()
            lk.bundle_odometry_us = None
        due = sh.deliver_down(until, self.in_lockstep)
        if not due:
            return
        prof = self._prof
        if prof:
            self.stats.lap("encode")
        tm = self.timing
        for t_del, (data, odo_us) in due:
            try:
                lk.sock.sendto(data, lk.remote)
                self.counters["datagrams_out"] += 1
            except OSError:
                pass
            if tm is not None:
                tm.bundle_wall_ns.append(time.monotonic_ns())
                tm.bundle_t_us.append(t_del if self._intra_period else t)
                tm.bundle_odometry_us.append(-1 if odo_us is None else odo_us)
        if prof:
            self.stats.lap("socket")

    def _file_up(self, lk, addr, items: list) -> None:
        """A datagram received on a faulty link, parsed: filed for delivery, sent at the link's
        time now (lockstep: when the sample its setpoint answers was delivered). In lockstep
        its setpoints answering awaited samples count as answered now (they were sent now)."""
        lock = self.in_lockstep and self._intra_period
        t_sent = self.core.t_us if lock or not self._intra_period else self._link_now_us()
        stamps = [it["time_boot_ms"] if type(it) is dict else it.time_boot_ms for it in items
                  if type(it) is dict or it.get_msgId() == SET_ATTITUDE_TARGET]
        if lk.shell.file_up(t_sent, (addr, items), stamps, lock):
            if self.lockstep and self._fallback:
                self._fallback = False
                self._emit(Event(self.core.t_us, SEV_INFO, "lockstep: setpoints are "
                                 "back, lockstep resumed", "lockstep"))
            if self.in_lockstep:
                self._go = True

    def _deliver_up(self, lk) -> None:
        """Act on what the faulty link delivers by now, and (PX4's rate loop) on the setpoints
        and TIMESYNC requests it delivers inside the coming period, at their time (before the
        step integrates); `_rx_t_us` is the delivery time while they are handled."""
        for t_del, addr, items, now in lk.shell.deliver_up(self.core.t_us, self.period_us,
                                                           _immediate):
            if any(type(it) is dict or it.get_msgId() >= 0 for it in items):
                lk.remote = addr
            self._rx_t_us = t_del
            self._rates_in_datagram = OS.has_rate_setpoint(items)
            for it in now:
                if type(it) is dict:
                    self._handle_setpoint(it)
                else:
                    self._handle(lk, it)
            self._rates_in_datagram = False
            self._rx_t_us = None


def _immediate(it) -> bool:
    """Acted on at its delivery time inside the period (PX4's rate loop): setpoints, TIMESYNC."""
    return type(it) is dict or it.get_msgId() in (SET_ATTITUDE_TARGET, TIMESYNC)
