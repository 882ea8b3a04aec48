"""The one compile switch of the package: numba, or the same code interpreted.

`njit` compiles with numba unless AEROTOOL_NUMBA is "0" (or false/no/off) when this module is
first imported: then kernels run interpreted and nothing imports numba (`ENABLED` says which).
`jitable` and `stamp_dependencies` are the helpers compiled code needs; `Record` declares a
state, parameter set or output once by name (the compiled path's structured dtype, the
interpreted path's `__slots__` class). It lives in the shared leaf so both sides and
aerotool.inprocess.fastloop use it without importing each other (tests/test_imports.py);
DEVNOTES "mission/" (`jit`) and "The compiled fast paths".
"""

from __future__ import annotations

import copy
import hashlib
import os
from pathlib import Path

import numpy as np

__all__ = ["ENABLED", "njit", "jitable", "stamp_dependencies", "Record", "Field", "f8", "i8",
           "b1"]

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


def stamp_dependencies(dispatcher, modules) -> None:
    """Make `dispatcher`'s cache key depend on the source of `modules` as well (no-op when not
    ENABLED).

    numba keys a function's on-disk cache on its own source file only; the functions and
    constants it compiles in from other modules would leave a stale cache when edited, so the
    stamp also hashes those modules' sources. It relies on a numba detail (the cache file's source
    stamp); without it the function is simply not cached (compiled once per process), never wrong
    (tests/mission/test_jit.py edits a dependency and sees the recompile)."""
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


# ---------------------------------------------------------------------------------------------
# named records: one declaration, the compiled path's structured dtype and the interpreted path's
# __slots__ class

class Field:
    """One declared quantity of a record: name, shape (0: a scalar, n: a vector of n), kind
    ("f8" float64, "i8" int64, "b1" bool), unit and one line of meaning."""

    __slots__ = ("name", "n", "kind", "unit", "doc")

    def __init__(self, name: str, n: int = 0, unit: str = "", doc: str = "", kind: str = "f8"):
        if kind not in ("f8", "i8", "b1"):
            raise ValueError(f"field {name}: kind {kind!r}, expected f8, i8 or b1")
        self.name, self.n, self.kind, self.unit, self.doc = name, int(n), kind, unit, doc

    def zero(self):
        z = {"f8": 0.0, "i8": 0, "b1": False}[self.kind]
        return [z] * self.n if self.n else z


def f8(name, unit, doc, n=0):
    """A float64 field (n > 0: a vector of n)."""
    return Field(name, n, unit, doc, "f8")


def i8(name, doc, n=0):
    """An int64 field (a code: one of a set of named integer constants)."""
    return Field(name, n, "", doc, "i8")


def b1(name, doc):
    """A bool field (a flag; numba has no vector of bools in a record)."""
    return Field(name, 0, "", doc, "b1")


class Record:
    """A record type declared once from its fields: `dtype` (numpy structured, the compiled
    path's: numba nopython reads and writes `X.name` / `X.name[i]` of a row as fast as an array
    slot) and `Slots` (the interpreted path's `__slots__` class: vectors are lists; a numpy
    record field costs ~50x a slot attribute from CPython). `table(rows, compiled)` makes a table
    of rows, numpy's or a list of Slots objects: the same kernel source indexes either
    (`T[0].name`). `assign(dst, src)` copies a row, `clear(dst)` zeroes one (the same functions
    both ways, callable from compiled code)."""

    def __init__(self, name: str, fields, doc: str = ""):
        self.name, self.doc = name, doc
        self.fields = tuple(fields)
        names = [f.name for f in self.fields]
        if len(set(names)) != len(names):
            raise ValueError(f"record {name}: a field declared twice")
        self.names = tuple(names)
        self.dtype = np.dtype((np.record, [(f.name, f.kind, (f.n,)) if f.n else (f.name, f.kind)
                                           for f in self.fields]))
        zeros = {f.name: f.zero() for f in self.fields}

        def __init__(obj):
            for k, v in zeros.items():
                setattr(obj, k, list(v) if isinstance(v, list) else v)

        def __repr__(obj):
            return f"{name}(" + ", ".join(f"{k}={getattr(obj, k)!r}" for k in names) + ")"

        self.Slots = type(name, (), {"__slots__": self.names, "__init__": __init__,
                                     "__repr__": __repr__, "__doc__": doc})
        lines = ["def assign(dst, src):"]
        for f in self.fields:
            lines.append(f"    dst.{f.name}[:] = src.{f.name}" if f.n else
                         f"    dst.{f.name} = src.{f.name}")
        ns: dict = {}
        exec(compile("\n".join(lines), f"<record {name}>", "exec"), ns)   # noqa: S102
        self.assign = ns["assign"]
        self.assign.__doc__ = f"Copy every field of a {name} row src into dst."
        jitable(self.assign)
        lines = ["def clear(dst):"]
        for f in self.fields:
            z = {"f8": "0.0", "i8": "0", "b1": "False"}[f.kind]
            lines.append(f"    for i in range({f.n}):\n        dst.{f.name}[i] = {z}" if f.n
                         else f"    dst.{f.name} = {z}")
        ns = {}
        exec(compile("\n".join(lines), f"<record {name} clear>", "exec"), ns)   # noqa: S102
        self.clear = ns["clear"]
        self.clear.__doc__ = f"Zero every field of a {name} row dst (in place)."
        jitable(self.clear)
        self._View = self._view_class()

    def view(self, table, row: int = 0):
        """A fast Python view of row `row` of a numpy table: fields by name as Python scalars
        (vectors: the row's numpy subarray, written in place). The supervisor's way into a
        compiled table (a numpy record's field costs ~10x this from CPython)."""
        return self._View(table, row)

    def _view_class(self):
        lines = ["class View:", "    __slots__ = ('_t', '_r', " +
                 "".join(f"'_{f.name}', " for f in self.fields) + ")",
                 "    def __init__(self, table, row):",
                 "        self._t, self._r = table, row"]
        lines += [f"        self._{f.name} = table['{f.name}']" for f in self.fields]
        lines += ["    def __deepcopy__(self, memo):",       # a view of the copied table
                  "        return View(_deepcopy(self._t, memo), self._r)"]
        for f in self.fields:
            if f.n:
                lines += ["    @property", f"    def {f.name}(self):",
                          f"        return self._{f.name}[self._r]"]
            else:
                lines += ["    @property", f"    def {f.name}(self):",
                          f"        return self._{f.name}.item(self._r)",
                          f"    @{f.name}.setter", f"    def {f.name}(self, v):",
                          f"        self._{f.name}[self._r] = v"]
        ns: dict = {"_deepcopy": copy.deepcopy}
        exec(compile("\n".join(lines), f"<record {self.name} view>", "exec"), ns)  # noqa: S102
        return ns["View"]

    def table(self, rows: int, compiled: bool):
        """`rows` zeroed rows: a numpy structured array (compiled) or a list of Slots."""
        if compiled:
            return np.zeros(rows, self.dtype)
        return [self.Slots() for _ in range(rows)]

    def offset(self, name: str) -> int:
        """The float64 index of field `name` in a row seen as float64 (every field f8)."""
        return self.dtype.fields[name][1] // 8

    def describe(self) -> str:
        """The declaration as a table (name, shape, unit, meaning), for docs and errors."""
        return "\n".join(f"{f.name:24s} {f.n or '':>3} {f.kind} {f.unit:10s} {f.doc}"
                         for f in self.fields)
