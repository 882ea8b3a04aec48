"""The plant's one compile switch and its array layouts (shared by the kernels and the views).

`njit` compiles a kernel with numba (`cache=True`: compiled once, then loaded from __pycache__)
unless the environment variable AEROTOOL_NUMBA is "0" (or false/no/off) when the module is first
imported: then it returns the plain function, which runs interpreted on the same arrays with the
same IEEE arithmetic (the tests compare the two). `ENABLED` says which.

`layout(namespace, prefix, fields)` turns a list of named fields with sizes into module int
constants (offsets) and returns the total size, so no array slot is ever numbered by hand:

    S_SIZE = layout(globals(), "S_", [("POS", 3), ("VEL", 3), ("QUAT", 4)])
    # defines S_POS = 0, S_VEL = 3, S_QUAT = 6 and returns 10

numba freezes module-level ints into the compiled code, and the layouts live in the kernels' own
file, so changing one invalidates the on-disk cache.
"""

from __future__ import annotations

import os

__all__ = ["ENABLED", "njit", "layout", "enabled_from_environment"]


def enabled_from_environment() -> bool:
    """AEROTOOL_NUMBA unset or anything but 0/false/no/off: compile."""
    return os.environ.get("AEROTOOL_NUMBA", "1").strip().lower() not in ("0", "false", "no",
                                                                          "off")


ENABLED = enabled_from_environment()


def njit(fn=None, **options):
    """numba.njit(cache=True, **options) when ENABLED, else the function itself."""
    options.setdefault("cache", True)

    def wrap(f):
        if not ENABLED:
            return f
        import numba

        return numba.njit(**options)(f)

    return wrap(fn) if fn is not None else wrap


def layout(namespace: dict, prefix: str, fields) -> int:
    """Define namespace[prefix + name] = offset for each (name, size) in order; return the size.

    Also records the layout as namespace[prefix + "FIELDS"] = {name: (offset, size)}."""
    off = 0
    table = {}
    for name, size in fields:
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
