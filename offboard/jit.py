"""The one numba switch of the offboard side: `njit(fn)` compiles fn, unless AEROTOOL_NUMBA=0.

The controller's arithmetic is written once, in plain Python that numba can compile
(`offboard.control`, `mission.surfaces`, `mission.trajectories`, the pure functions of
`offboard.core`); `offboard.kernels` compiles those same functions with `njit` (no fastmath, on-disk
cache) and the steady step built from them. With AEROTOOL_NUMBA=0 (or "false", "no", "off") `njit`
returns the plain function and nothing imports numba: the same code runs interpreted.
"""

from __future__ import annotations

import os

__all__ = ["ENABLED", "njit", "jitable", "stamp_dependencies"]

ENABLED = os.environ.get("AEROTOOL_NUMBA", "1").strip().lower() not in ("0", "false", "no", "off")
"""Whether `njit` compiles (read once, at import)."""


def njit(fn):
    """fn compiled with numba.njit(cache=True), or fn itself when AEROTOOL_NUMBA=0."""
    if not ENABLED:
        return fn
    import numba

    return numba.njit(cache=True)(fn)


def jitable(*fns) -> None:
    """Make the plain functions fns callable from compiled code (numba register_jitable: they
    stay plain Python functions for Python callers and compile into each compiled caller)."""
    if not ENABLED:
        return
    from numba.extending import register_jitable

    for fn in fns:
        register_jitable(fn)


def stamp_dependencies(dispatcher, modules) -> None:
    """mission.jitcache.stamp_dependencies (the cache depends on `modules` too); no-op when
    AEROTOOL_NUMBA=0."""
    if not ENABLED:
        return
    from mission.jitcache import stamp_dependencies as stamp

    stamp(dispatcher, modules)
