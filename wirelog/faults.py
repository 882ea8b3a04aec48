"""Seeded link faults on simulated time: loss, latency, jitter, duplication and reordering.

Pure (no sockets, no clock): `LinkFaults.send(t_us, datagram)` files a datagram sent at simulated
time t_us; `LinkFaults.due(t_us)` returns, in delivery order, the datagrams whose delivery time has
come. The same mission `[link]` section and seed give the same fate to every datagram, so a
lockstep run with faults is as reproducible as one without.

Semantics, per datagram (each direction has its own LinkFaults and its own random stream):
- lost with probability loss_fraction (a lost datagram is never delivered);
- otherwise delivered at t + latency_s + U(0, jitter_s);
- with probability duplicate_fraction a second copy follows with its own jitter;
- with probability reorder_fraction it is held back and delivered after the next datagram sent
  on this link (a swap), if that one is not lost.
`stats` counts sent, lost, duplicated, reordered and delivered datagrams. `due_timed` also gives
each datagram's delivery time (a receiver acting at the step it falls in, sitl_plant.endpoint.link).
"""

from __future__ import annotations

import heapq
import random

__all__ = ["LinkFaults", "FaultStats"]


class FaultStats(dict):
    """Counters of one direction: sent, lost, duplicated, reordered, delivered."""

    def __init__(self):
        super().__init__(sent=0, lost=0, duplicated=0, reordered=0, delivered=0)


class LinkFaults:
    """One direction of a faulty link; `cfg` is a mission `[link]` section (or anything with the
    same attributes). `stream` separates the two directions' random streams."""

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
