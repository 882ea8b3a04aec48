"""A child process never outlives the `aerotool fly` that started it (issue 14).

`preexec_die_with_parent` (prctl PR_SET_PDEATHSIG = SIGHUP, set between fork and exec) and
`watch_parent` (a thread polling getppid), both needed: docs/DEVNOTES.md "Hard edges".
Shell helper (like wire.perf): no import of sitl_plant/, offboard/ or aerotool/.
"""

from __future__ import annotations

import os
import signal
import threading

__all__ = ["PARENT_ENV", "PARENT_DEATH_SIGNAL", "POLL_S", "preexec_die_with_parent",
           "watch_parent"]

PARENT_ENV = "AEROTOOL_PARENT_PID"
PARENT_DEATH_SIGNAL = signal.SIGHUP
POLL_S = 0.25
"""How often a child checks that its parent still lives (wall s)."""
_PR_SET_PDEATHSIG = 1


def _prctl():
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl
    except (OSError, AttributeError):
        return None


def preexec_die_with_parent(parent_pid: int, signum: int = PARENT_DEATH_SIGNAL):
    """A `preexec_fn` for subprocess.Popen: the child gets `signum` (PARENT_DEATH_SIGNAL; SIGTERM
    for a PX4 SITL, which shuts down and closes its ULog on SIGINT / SIGTERM only) when its parent
    (`parent_pid`, the caller's os.getpid()) dies; it exits at once if that already happened."""
    prctl = _prctl()          # resolved before the fork: the child only calls it

    def preexec() -> None:
        if prctl is not None:
            prctl(_PR_SET_PDEATHSIG, int(signum), 0, 0, 0)
        if os.getppid() != parent_pid:
            os._exit(1)
    return preexec


def watch_parent(on_gone, environ=os.environ) -> threading.Thread | None:
    """When `environ[PARENT_ENV]` names our parent, call `on_gone()` (from a daemon thread) once
    os.getppid() is not that pid any more. None (no thread) when the variable is unset."""
    try:
        parent = int(environ.get(PARENT_ENV, ""))
    except ValueError:
        return None
    if os.getppid() != parent:
        on_gone()
        return None
    stop = threading.Event()

    def loop() -> None:
        while not stop.wait(POLL_S):
            if os.getppid() != parent:
                on_gone()
                return
    t = threading.Thread(target=loop, name="aerotool-parent-watch", daemon=True)
    t.start()
    return t
