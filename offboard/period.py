"""The control period the offboard actually gets: measured from the ODOMETRY stamps (pure).

PX4 may cap or refuse the requested ODOMETRY rate, so T is the measured interval (the smallest of
the last WINDOW positive stamp differences), shared by offboard.client and aerotool.inprocess:
docs/DEVNOTES.md "Telemetry as PX4's onboard link" and "Where PX4's code corrects WIRE.md".
"""

from __future__ import annotations

WINDOW = 8                 # stamp differences the period is the minimum of
CAPPED_TOLERANCE = 1.05    # obtained period above requested x this: "capped" (one warning)
SETTLE_US = 1_000_000      # telemetry time after the request before it is judged: a PX4 SITL
#                            in lockstep runs faster than real time, so its old rate goes on for
#                            a few hundred ms of its clock while the request is under way


class PeriodMeter:
    """`add(t_us)` per answered sample -> the new period in s when it changed, else None;
    `warning()` -> one line, once, when the rate obtained is not the one asked for."""

    def __init__(self, requested_hz: float, message: str = "ODOMETRY"):
        self.requested_hz = float(requested_hz)
        self.message = message
        self.period_s = 1.0 / self.requested_hz
        self.period_us: int | None = None      # measured, us (None until two samples)
        self.last_t_us: int | None = None
        self.diffs: list[int] = []
        self.refused = False                   # the SET_MESSAGE_INTERVAL was answered FAILED
        self.warned = False
        self.asked = False                     # the request has been sent ...
        self.since_asked = 0                   # ... and this many differences came after it
        self.asked_t_us: int | None = None     # the first stamp after the request
        self.settled_diffs = 0                 # differences wholly after asked_t_us + SETTLE_US

    def request(self) -> None:
        """The SET_MESSAGE_INTERVAL goes out now: only what comes after it can be "capped"
        (before it the autopilot streams its default, e.g. PX4 ONBOARD's 30 Hz)."""
        self.asked = True
        self.since_asked = 0
        self.asked_t_us = None
        self.settled_diffs = 0

    def add(self, t_us: int) -> float | None:
        last = self.last_t_us
        self.last_t_us = t_us
        if last is None or t_us <= last:
            return None
        d = self.diffs
        d.append(t_us - last)
        if self.asked:
            self.since_asked += 1
            if self.asked_t_us is None:
                self.asked_t_us = last
            elif last - self.asked_t_us >= SETTLE_US:
                self.settled_diffs += 1
        if len(d) > WINDOW:
            del d[0]
        p = min(d)
        if p == self.period_us:
            return None
        self.period_us = p
        self.period_s = p / 1e6
        return self.period_s

    def note_last(self, t_us: int) -> None:
        """The last sample answered elsewhere (a fused loop): the next difference starts there.
        The fused loop's samples count as settled differences once past SETTLE_US."""
        self.last_t_us = t_us
        if self.asked_t_us is not None and t_us - self.asked_t_us >= SETTLE_US:
            self.settled_diffs = max(self.settled_diffs, WINDOW)

    def warning(self) -> str | None:
        """WINDOW differences after the request: the one line when it was refused or capped."""
        if self.warned or not self.asked or self.since_asked < WINDOW or self.period_us is None:
            return None
        if not self.refused:
            if self.last_t_us - self.asked_t_us < SETTLE_US:
                return None
            if self.settled_diffs < WINDOW:     # judged on differences after the settling
                return None
        got = 1e6 / self.period_us
        if self.refused:
            self.warned = True
            return (f"{self.message}: SET_MESSAGE_INTERVAL {self.requested_hz:g} Hz refused "
                    f"(FAILED); flying at the {got:.4g} Hz it streams")
        if self.period_us > CAPPED_TOLERANCE * 1e6 / self.requested_hz:
            self.warned = True
            return (f"{self.message}: asked for {self.requested_hz:g} Hz, the autopilot streams "
                    f"{got:.4g} Hz (capped); flying at {got:.4g} Hz")
        return None
