"""The one compile switch of the package: numba, or the same code interpreted.

`njit` compiles with numba unless AEROTOOL_NUMBA is "0" (or false/no/off) when this module is
first imported: then kernels run interpreted and nothing imports numba (`ENABLED` says which).
`jitable`, `layout` and `stamp_dependencies` are the helpers compiled code needs. It lives in the
shared leaf so both sides and aerotool.fastloop use it without importing each other
(tests/test_imports.py); DEVNOTES "offboard/" (`mission.jit`) and "sitl_plant/" (`jit.py`).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

__all__ = ["ENABLED", "njit", "jitable", "layout", "stamp_dependencies"]

ENABLED = os.environ.get("AEROTOOL_NUMBA", "1").strip().lower() not in ("0", "false", "no", "off")
"""Whether `njit` compiles (read once, at import)."""


def njit(fn=None, **options):
    """numba.njit(cache=True, **options) when ENABLED, else the function itself; as `@njit` or
    `@njit(option=...)`. Cached: compiled once, then loaded from __pycache__. Interpreted, the
    plain function runs on the same arrays with the same IEEE arithmetic (no fastmath)."""
    options.setdefault("cache", True)

    def wrap(f):
        if not ENABLED:
            return f
        import numba

        return numba.njit(**options)(f)

    return wrap(fn) if fn is not None else wrap


def jitable(*fns) -> None:
    """Make the plain functions fns callable from compiled code (numba register_jitable)."""
    if not ENABLED:
        return
    from numba.extending import register_jitable

    for fn in fns:
        register_jitable(fn)


def layout(namespace: dict, prefix: str, fields) -> int:
    """Define namespace[prefix + name] = offset for each field, "NAME" (size 1) or (name, size),
    laid end to end; return the total size. Also records namespace[prefix + "FIELDS"] =
    {name: (offset, size)}. Module ints, so no slot is numbered by hand: numba freezes module ints
    into the compiled code."""
    off = 0
    table = {}
    for f in fields:
        name, size = (f, 1) if isinstance(f, str) else f
        key = prefix + name
        if key in namespace:
            raise ValueError(f"layout {prefix}: {key} defined twice")
        if int(size) < 1:
            raise ValueError(f"layout {prefix}: {name} has size {size}")
        namespace[key] = off
        table[name] = (off, int(size))
        off += int(size)
    namespace[prefix + "FIELDS"] = table
    return off


def stamp_dependencies(dispatcher, modules) -> None:
    """Make `dispatcher`'s cache key depend on the source of `modules` as well (no-op when not
    ENABLED).

    numba keys a function's on-disk cache on its own source file only; the functions and
    constants it compiles in from other modules would leave a stale cache when edited, so the
    stamp also hashes those modules' sources. It relies on a numba detail (the cache file's source
    stamp); without it the function is simply not cached (compiled once per process), never wrong
    (tests/test_jit.py edits a dependency and sees the recompile)."""
    if not ENABLED:
        return
    try:
        cf = dispatcher._cache._cache_file
        h = hashlib.sha256(repr(cf._source_stamp).encode())
        for mod in modules:
            h.update(Path(mod.__file__).read_bytes())
        cf._source_stamp = h.hexdigest()
    except (AttributeError, OSError):
        from numba.core.caching import NullCache

        dispatcher._cache = NullCache()
