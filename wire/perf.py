"""Opt-in run statistics of the processes for `aerotool bench` (wall clock; never in the log).

Off unless AEROTOOL_STATS names a folder; AEROTOOL_PROFILE=1 adds per-part CPU laps. The
file's keys: docs/DEVNOTES.md "wire/". Shell helper; imports neither side.
"""

from __future__ import annotations

import json
import os
import time

__all__ = ["STATS_DIR", "PROFILE", "Stats"]

STATS_DIR = os.environ.get("AEROTOOL_STATS") or None
PROFILE = bool(STATS_DIR) and os.environ.get("AEROTOOL_PROFILE", "") not in ("", "0")
_T_IMPORT = time.monotonic()
_CPU_MARKS = ("ready", "first_setpoint", "stopped")


class Stats:
    """One process's statistics (see the module doc). `enabled` False: every method is a no-op."""

    def __init__(self, role: str):
        self.role = role
        self.enabled = STATS_DIR is not None
        self.profile = PROFILE
        self.marks: dict[str, float] = {"start": _T_IMPORT}
        self.sim: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self.parts: dict[str, int] = {}
        self.cpu: dict[str, float] = {}        # process CPU time (s) at the marks _CPU_MARKS
        self._clock = time.thread_time_ns
        self._last = self._clock() if self.profile else 0
        self._written = False

    def mark(self, name: str, sim_us: int | None = None, *, again: bool = False) -> None:
        """Remember time.monotonic() for `name` (the first time only unless `again`)."""
        if not self.enabled or (name in self.marks and not again):
            return
        self.marks[name] = time.monotonic()
        if sim_us is not None:
            self.sim[name] = int(sim_us)
        if name in _CPU_MARKS:
            self.cpu[name] = time.process_time()

    def lap(self, part: str) -> None:
        """Charge the thread CPU time since the previous lap to `part` (profile mode only)."""
        now = self._clock()
        self.parts[part] = self.parts.get(part, 0) + (now - self._last)
        self._last = now

    def restart(self) -> None:
        """Forget the time since the previous lap (e.g. before the loop starts)."""
        if self.profile:
            self._last = self._clock()

    def count(self, name: str, n: int = 1) -> None:
        if self.enabled:
            self.counts[name] = self.counts.get(name, 0) + n

    def write(self, **extra) -> str | None:
        """Write the JSON file once (idempotent); returns its path (None when off)."""
        if not self.enabled or self._written:
            return None
        self._written = True
        import resource

        ru = resource.getrusage(resource.RUSAGE_SELF)
        rec = {"role": self.role, "pid": os.getpid(), "marks": self.marks, "sim_us": self.sim,
               "cpu_at": self.cpu,
               "counts": self.counts, "parts_ns": self.parts, "profile": self.profile,
               "rss_peak_kb": ru.ru_maxrss, "cpu_s": ru.ru_utime + ru.ru_stime}
        rec.update(extra)
        try:
            os.makedirs(STATS_DIR, exist_ok=True)
            path = os.path.join(STATS_DIR, f"{self.role}-{os.getpid()}.json")
            tmp = path + ".tmp"
            with open(tmp, "w") as f:
                json.dump(rec, f)
            os.replace(tmp, path)
            return path
        except OSError:
            return None


def settle_heap() -> None:
    """Collect once, then freeze everything alive (gc.freeze) before a real-time loop starts.

    Measured (2-core VM): a full collection of the ~116 000 objects a process holds after start-up
    (numba, LLVM, pymavlink, the dialect) takes 17-23 ms, four to six control periods, whenever
    the collector decides to run one; after the freeze it takes < 0.1 ms. (The 10-min soaks
    before and after: 101 and 83 missed deadlines, most of them in host bursts 120 s apart, so
    the soak alone does not show the difference.) Frozen objects are never traversed again;
    start-up objects that die later are still freed by reference counting, only their cycles
    would stay."""
    import gc

    gc.collect()
    gc.freeze()


def pin_from_env() -> int | None:
    """Pin this process to the CPU named by AEROTOOL_PIN_CPU (set by `aerotool fly` for a
    lockstep pair, docs/PERFORMANCE.md rule 4). Called by each process once its start-up is done, so
    the two start-ups still run in parallel on a multi-core machine. Returns the CPU or None."""
    cpu = os.environ.get("AEROTOOL_PIN_CPU", "")
    if not cpu.strip():
        return None
    try:
        n = int(cpu)
        os.sched_setaffinity(0, {n})
        return n
    except (ValueError, AttributeError, OSError):
        return None

