"""mission.jit, the one compile switch: the on-disk numba cache of a kernel is invalidated when its
own source, or the source of a module it compiles in (`stamp_dependencies`), changes.

Each step runs in a fresh interpreter (as a new `aerotool fly` would), on two small modules
written to a temporary directory: `dep` (a constant and a function) and `kern` (a kernel that
compiles both in).
"""

from __future__ import annotations
import pytest

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

DEP = "SCALE = {scale}\n\n\ndef scaled(x):\n    return x * SCALE\n"
KERN = """import dep
from aerotool.mission.jit import jitable, njit, stamp_dependencies

OFFSET = {offset}
jitable(dep.scaled)


@njit
def kernel(x):
    return dep.scaled(x) + OFFSET


@njit
def unstamped(x):
    return dep.scaled(x) + OFFSET


if {stamp}:
    stamp_dependencies(kernel, (dep,))
"""


def _write(d: Path, scale: float | None = None, offset: float | None = None) -> None:
    if scale is not None:
        (d / "dep.py").write_text(DEP.format(scale=scale))
    if offset is not None:
        (d / "kern.py").write_text(KERN.format(offset=offset, stamp=True))


def _run(d: Path) -> tuple[float, float]:
    env = {**os.environ, "AEROTOOL_NUMBA": "1",
           "PYTHONPATH": os.pathsep.join([str(d), str(ROOT)])}
    r = subprocess.run([sys.executable, "-c",
                        "import kern; print(kern.kernel(3.0), kern.unstamped(3.0))"],
                       env=env, capture_output=True, text=True, timeout=300, check=True)
    a, b = r.stdout.split()
    return float(a), float(b)


@pytest.mark.flight
def test_the_cache_follows_the_kernels_dependencies(tmp_path):
    _write(tmp_path, 2.0, 1.0)
    assert _run(tmp_path) == (7.0, 7.0)
    cached = sorted(p.name for p in (tmp_path / "__pycache__").glob("kern.*.nbi"))
    assert any("kernel" in n for n in cached), cached           # cached on disk
    # a dependency's constant changes (kern.py untouched): the stamped kernel recompiles, the
    # unstamped one loads its stale cache (what stamp_dependencies is for)
    _write(tmp_path, scale=5.0)
    assert _run(tmp_path) == (16.0, 7.0)
    # the kernel's own constant changes: numba's own stamp (its file) recompiles both
    _write(tmp_path, offset=10.0)
    assert _run(tmp_path) == (25.0, 25.0)


def test_the_switch_off_runs_the_plain_functions(tmp_path):
    _write(tmp_path, 2.0, 1.0)
    env = {**os.environ, "AEROTOOL_NUMBA": "0",
           "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    r = subprocess.run([sys.executable, "-c",
                        "import sys, kern; print(kern.kernel(3.0), type(kern.kernel).__name__, "
                        "'numba' in sys.modules)"],
                       env=env, capture_output=True, text=True, timeout=300, check=True)
    assert r.stdout.split() == ["7.0", "function", "False"]


# ------------------------------------------------------------------ named records (issue 24)

def _record():
    from aerotool.mission.jit import Record, b1, f8, i8
    return Record("T", (f8("f_n", "N", "a force"), f8("p_m", "m", "a point", 3),
                        i8("code", "a code"), b1("ok", "a flag")))


@pytest.mark.flight
def test_a_record_is_one_declaration_for_both_paths():
    import numba
    import numpy as np
    import pytest

    rec = _record()
    assert rec.names == ("f_n", "p_m", "code", "ok")
    assert rec.dtype.fields["p_m"][0].shape == (3,) and rec.dtype["code"] == np.int64
    assert rec.offset("p_m") == 1 and rec.offset("code") == 4

    assign = rec.assign

    def body(T):                                   # the same source on both tables
        X, B = T[0], T[1]
        X.f_n = X.f_n + 2.5
        X.p_m[1] = X.f_n * 2.0
        X.code = 3
        X.ok = True
        assign(B, X)
        X.f_n = -1.0                               # the copy is a copy
        return B.f_n + B.p_m[1] + B.code

    compiled = numba.njit(body)
    for T, fn in ((rec.table(2, False), body), (rec.table(2, True), compiled)):
        assert fn(T) == pytest.approx(2.5 + 5.0 + 3)
        assert T[1].ok and T[0].f_n == -1.0 and list(T[1].p_m) == [0.0, 5.0, 0.0]
    assert isinstance(rec.table(1, False)[0], rec.Slots)
    with pytest.raises(AttributeError):
        rec.table(1, False)[0].undeclared = 1.0      # __slots__: only the declared names


def test_a_records_python_view_reads_and_writes_the_table():
    T = _record().table(2, True)
    v = _record().view(T, 1)
    v.f_n = 4.0
    v.p_m[:] = (1.0, 2.0, 3.0)
    v.code = 7
    assert T[1].f_n == 4.0 and list(T[1].p_m) == [1.0, 2.0, 3.0] and T[1].code == 7
    assert T[0].f_n == 0.0 and type(v.f_n) is float and type(v.code) is int


def test_a_deep_copy_of_a_view_views_the_copied_table():
    import copy

    T = _record().table(1, True)
    holder = {"T": T, "v": _record().view(T)}
    twin = copy.deepcopy(holder)
    twin["v"].f_n = 3.0
    assert twin["T"][0].f_n == 3.0 and T[0].f_n == 0.0
