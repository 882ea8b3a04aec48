"""Seeded link faults on simulated time: loss, latency, jitter, duplication and reordering.

Pure (no sockets, no clock): `LinkFaults` is one direction (its docstring has the semantics per
datagram), `LinkShell` both directions with the rules of when the plant sends, delivers and
acts: the one implementation the plant endpoint (sitl_plant/endpoint/link.py) and the in-process
runner (aerotool/inprocess/linkloop.py) share. DEVNOTES "wire/" and "Link faults and latency".
"""

from __future__ import annotations

import heapq
import random

__all__ = ["LinkFaults", "FaultStats", "LinkShell", "describe"]


class FaultStats(dict):
    """Counters of one direction: sent, lost, duplicated, reordered, delivered."""

    def __init__(self):
        super().__init__(sent=0, lost=0, duplicated=0, reordered=0, delivered=0)


class LinkFaults:
    """One direction of a faulty link; `cfg` is a mission `[link]` section (or anything with the
    same attributes). `stream` separates the two directions' random streams.

    Pure (no sockets, no clock): `LinkFaults.send(t_us, datagram)` files a datagram sent at
    simulated time t_us; `LinkFaults.due(t_us)` returns, in delivery order, the datagrams whose
    delivery time has come. The same mission `[link]` section and seed give the same fate to every
    datagram, so a lockstep run with faults is as reproducible as one without.

    Semantics, per datagram (each direction has its own LinkFaults and its own random stream):
    - lost with probability loss_fraction (a lost datagram is never delivered);
    - otherwise delivered at t + latency_s + U(0, jitter_s);
    - with probability duplicate_fraction a second copy follows with its own jitter;
    - with probability reorder_fraction it is held back and delivered after the next datagram sent
      on this link (a swap), if that one is not lost.
    `stats` counts sent, lost, duplicated, reordered and delivered datagrams. `due_timed` also gives
    each datagram's delivery time (a receiver acting at the step it falls in,
    sitl_plant.endpoint.link).

    `LinkShell` is the offboard link with both directions and the rules of when the plant sends,
    delivers and acts (DEVNOTES "Link faults and latency"): the one implementation that the plant
    endpoint (sitl_plant/endpoint/link.py) and the in-process runner (aerotool/inprocess/linkloop.py) share.
    Payloads are opaque to it (bytes and parsed messages there, plain tuples here); each datagram
    draws the same random numbers whatever it carries, so a mission's link has the same fates in
    both.
    """

    def __init__(self, cfg, stream: str = "up"):
        self.loss = float(cfg.loss_fraction)
        self.latency_us = int(round(cfg.latency_s * 1e6))
        self.jitter_us = int(round(cfg.jitter_s * 1e6))
        self.dup = float(cfg.duplicate_fraction)
        self.reorder = float(cfg.reorder_fraction)
        self.rng = random.Random(f"{cfg.seed}:{stream}")
        self.queue: list[tuple[int, int, bytes]] = []    # (deliver_t_us, seq, datagram)
        self.seq = 0
        self.held: bytes | None = None                   # a datagram waiting to swap
        self.stats = FaultStats()

    @property
    def active(self) -> bool:
        """False when the link is perfect (then callers may bypass the queue entirely)."""
        return bool(self.loss or self.latency_us or self.jitter_us or self.dup or self.reorder)

    def _deliver_at(self, t_us: int) -> int:
        j = self.rng.randint(0, self.jitter_us) if self.jitter_us else 0
        return t_us + self.latency_us + j

    def _file(self, t_deliver: int, data: bytes) -> None:
        self.seq += 1
        heapq.heappush(self.queue, (t_deliver, self.seq, data))

    def send(self, t_us: int, data: bytes) -> None:
        """A datagram sent at simulated time t_us."""
        rng = self.rng
        self.stats["sent"] += 1
        # draw every random number of this datagram up front: its fate then never depends on
        # which branch an earlier datagram took
        r_loss, r_dup, r_reorder = rng.random(), rng.random(), rng.random()
        t1 = self._deliver_at(t_us)
        t2 = self._deliver_at(t_us)
        if r_loss < self.loss:
            self.stats["lost"] += 1
            return
        if self.held is None and r_reorder < self.reorder:
            self.held = data                  # goes out right after the next datagram
            self.stats["reordered"] += 1
            return
        self._file(t1, data)
        if self.held is not None:
            self._file(t1, self.held)         # same time, later sequence: after this one
            self.held = None
        if r_dup < self.dup:
            self.stats["duplicated"] += 1
            self._file(max(t1, t2), data)

    def due(self, t_us: int) -> list[bytes]:
        """The datagrams delivered by simulated time t_us, in delivery order."""
        out = []
        q = self.queue
        while q and q[0][0] <= t_us:
            out.append(heapq.heappop(q)[2])
        self.stats["delivered"] += len(out)
        return out

    def due_timed(self, t_us: int) -> list[tuple[int, bytes]]:
        """`due`, each datagram with its delivery time: [(t_deliver_us, datagram)]."""
        out = []
        q = self.queue
        while q and q[0][0] <= t_us:
            t, _seq, data = heapq.heappop(q)
            out.append((t, data))
        self.stats["delivered"] += len(out)
        return out

    def defer(self, t_us: int, data) -> None:
        """Put a delivered datagram (or what is left of it) back, to be delivered again at
        t_us (a receiver that acts on part of it now and on the rest later)."""
        self.stats["delivered"] -= 1
        self._file(t_us, data)

    def next_due_us(self) -> int | None:
        """When the next datagram is delivered (None: nothing in flight)."""
        return self.queue[0][0] if self.queue else None

    def in_flight(self) -> int:
        return len(self.queue) + (self.held is not None)


def describe(cfg) -> str:
    """The `link_faults` event's text for a mission `[link]` section."""
    return (f"link faults on the offboard link (both ways): loss {cfg.loss_fraction:.0%}, "
            f"latency {cfg.latency_s * 1e3:g} ms + jitter {cfg.jitter_s * 1e3:g} ms, "
            f"duplicates {cfg.duplicate_fraction:.0%}, reordering {cfg.reorder_fraction:.0%}, "
            f"seed {cfg.seed}")


class LinkShell:
    """The offboard link with [link] faults, both directions (`up`: offboard -> plant, `down`),
    and the plant's lockstep bookkeeping. `intra_period`: PX4's rate loop (a datagram acts at its
    own delivery time inside the period) rather than the paper's (everything resolved to the
    control steps).

    Down: `window` gives a flush's send time and the time it delivers up to, `send_down` files
    a bundle (with the ODOMETRY stamp it carries, if any), `deliver_down` hands out what is due
    and notes, per ODOMETRY stamp (ms), when it was delivered (`delivered_at`) and, in lockstep,
    which delivered samples await their answers (`awaiting`: those newer than every sample
    delivered before; the offboard answers exactly those). Up: `file_up` files a datagram the
    offboard sent answering the samples `stamps_ms` (in lockstep under PX4's loop it left when
    the sample it answers was delivered: the offboard answers in no simulated time);
    `deliver_up` hands out what is due for the coming period, each datagram's items to act on
    now, and puts the rest of one delivered inside the period back for the next period's start.
    """

    def __init__(self, cfg, intra_period: bool):
        self.up = LinkFaults(cfg, "up")
        self.down = LinkFaults(cfg, "down")
        self.active = self.up.active
        self.intra_period = bool(intra_period)
        self.awaiting: set[int] = set()          # ODOMETRY stamps (ms) awaiting their answers
        self.max_delivered_us = -1               # newest ODOMETRY time_usec delivered
        self.delivered_at: dict[int, int] = {}   # ODOMETRY stamp (ms) -> its delivery (us)

    def window(self, t_us: int, period_us: int, lockstep: bool, now_us: int) -> tuple[int, int]:
        """(send time, deliver up to) of a down-link flush: the paper's loop at the control step
        t_us; lockstep under PX4's loop, sent at the period's start t_us and what arrives before
        the coming period's end; real time, the link's time now."""
        if not self.intra_period:
            return t_us, t_us
        if lockstep:
            return t_us, t_us + period_us - 1
        return now_us, now_us

    def send_down(self, t_us: int, datagram, odometry_us: int | None) -> None:
        self.down.send(t_us, (datagram, odometry_us))

    def deliver_down(self, until_us: int, lockstep: bool) -> list:
        """[(t_deliver_us, (datagram, odometry_us))] due by until_us, in delivery order."""
        due = self.down.due_timed(until_us)
        at = self.delivered_at
        for t_del, (_data, odo_us) in due:
            if odo_us is not None:
                at[odo_us // 1000] = t_del
                if odo_us > self.max_delivered_us:
                    self.max_delivered_us = odo_us
                    if lockstep:
                        self.awaiting.add(odo_us // 1000)
        if len(at) > 512:                        # answers that never came (dropped samples)
            for ms in sorted(at)[:256]:
                del at[ms]
        return due

    def file_up(self, t_now_us: int, payload, stamps_ms, lock: bool) -> bool:
        """The offboard's datagram `payload` sent at t_now_us (lock: lockstep under PX4's loop,
        then sent when the sample it answers was delivered), with setpoints answering the
        samples stamped `stamps_ms`. True when it answered the last awaited sample."""
        aw = self.awaiting
        t_sent = t_now_us
        done = False
        for ms in stamps_ms:
            if lock:
                t_del = self.delivered_at.pop(ms, None)
                if t_del is not None and t_del > t_sent:
                    t_sent = t_del
            if ms in aw:
                aw.discard(ms)
                if not aw:
                    done = True
        self.up.send(t_sent, payload)
        return done

    def deliver_up(self, t0_us: int, period_us: int, immediate) -> list:
        """What the up link delivers for the period starting at t0_us (PX4's loop: up to its
        end; the paper's: by t0_us): [(t_deliver_us, meta, items, now)] for each payload
        (meta, items), `now` the items to act on at t_deliver_us: all of them when delivered by
        t0_us, else those `immediate(item)` (setpoints, TIMESYNC: PX4's rate loop takes them
        when they arrive); the rest waits for the next period's start (put back)."""
        until = t0_us + period_us - 1 if self.intra_period else t0_us
        out = []
        for t_del, (meta, items) in self.up.due_timed(until):
            if t_del <= t0_us:
                now = items
            else:
                now = [it for it in items if immediate(it)]
                if len(now) != len(items):
                    self.up.defer(t0_us + period_us,
                                  (meta, [it for it in items if not immediate(it)]))
            out.append((t_del, meta, items, now))
        return out
