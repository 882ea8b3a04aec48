"""The in-process runs: the plant core and the offboard core in one process, no sockets.

The counterpart of `aerotool fly`'s two processes (aerotool.fly), and the one place besides it
that imports both sides. `fly_in_process(mission, ...)` is the supported library call (what a
sweep and `aerotool bench` use); it reproduces the two-process lockstep run step for step.

- `aerotool.inprocess.loop`: `fly_in_process`, the lockstep loop over a perfect link, the wire
  emulation (`_Wire`: what the client decodes) and what a run records;
- `aerotool.inprocess.fastloop`: `FastLoop`, the steady steps of both cores fused into one
  compiled loop (perfect links);
- `aerotool.inprocess.linkloop`: `fly_linked`, the run over a faulty link (a mission with
  `[link]`), over the plant endpoint's own fault model (wire.faults.LinkShell).

The loops use the cores' public entry points only (no private attribute of another room) and
import no other module of the top layer (tests/test_imports.py).
"""

from .loop import InProcessResult, fly_in_process

__all__ = ["InProcessResult", "fly_in_process"]
