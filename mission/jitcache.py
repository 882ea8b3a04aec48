"""numba's on-disk cache of a compiled function, made to depend on other source files too.

numba checks only the source file of the function it caches; the functions it calls from other
modules are compiled into it, so an edit there would leave a stale cache. Both sides' compile
switches (sitl_plant.jit, offboard.jit) and the fused loop (aerotool.fastloop) use this one helper.
It relies on a numba detail (the cache file's source stamp); without it the function is simply
not cached (compiled once per process), never wrong.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

__all__ = ["stamp_dependencies"]


def stamp_dependencies(dispatcher, modules) -> None:
    """Make `dispatcher`'s cache key depend on the source of `modules` as well."""
    try:
        cf = dispatcher._cache._cache_file
        h = hashlib.sha256(repr(cf._source_stamp).encode())
        for mod in modules:
            h.update(Path(mod.__file__).read_bytes())
        cf._source_stamp = h.hexdigest()
    except (AttributeError, OSError):
        from numba.core.caching import NullCache

        dispatcher._cache = NullCache()
