"""Wall-clock stamps of the real-time loop for benchmarks/soak.py (`aerotool plant --timing`);
off by default (then nothing is stamped), never in the log."""

from __future__ import annotations

import time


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
