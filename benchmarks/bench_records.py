"""Named records against float slots: what issue 24's named state costs, compiled and from Python.

Compiled (numba nopython): a loop reading and writing a few fields of a `mission.jit.Record` row
(`X.f_d`, `X.pos[0]`) against the same arithmetic on a float64 array's slots (`X[0]`, `X[1]`).
From CPython: one attribute read of a numpy record field, of a `Record.Slots` object, and a list
slot. Dispatch: one call of a compiled function with a numpy record, a 1-row table, an array.

    .venv/bin/python benchmarks/bench_records.py
"""

from __future__ import annotations

import timeit

import numba
import numpy as np

from aerotool.mission.jit import Record, f8, i8

REC = Record("Bench", (f8("f_d", "N", "a force"), f8("pos", "m", "a point", 3),
                       i8("phase", "a code"), f8("i_f", "N s", "an integral")))


@numba.njit
def step_record(T, n):
    X = T[0]
    s = 0.0
    for _ in range(n):
        X.f_d = X.f_d + 1.0
        X.pos[0] = X.pos[0] + X.f_d * 1e-9
        X.pos[2] = X.pos[1] - X.pos[0]
        X.i_f = X.i_f * 0.5 + X.pos[2]
        if X.phase == 3:
            s += X.i_f
    return s


@numba.njit
def step_slots(X, n):
    s = 0.0
    for _ in range(n):
        X[0] = X[0] + 1.0
        X[1] = X[1] + X[0] * 1e-9
        X[3] = X[2] - X[1]
        X[5] = X[5] * 0.5 + X[3]
        if X[4] == 3.0:
            s += X[5]
    return s


@numba.njit
def touch_record(r):
    r.f_d += 1.0
    return 0


@numba.njit
def touch_table(T):
    T[0].f_d += 1.0
    return 0


@numba.njit
def touch_array(x):
    x[0] += 1.0
    return 0


def best(stmt, g, number):
    return min(timeit.repeat(stmt, globals=g, number=number, repeat=7)) / number * 1e9


def main() -> None:
    T = REC.table(1, True)
    T[0].phase = 3
    x = np.zeros(6)
    x[4] = 3.0
    n = 5_000_000
    step_record(T, 10), step_slots(x, 10)
    g = {"step_record": step_record, "step_slots": step_slots, "T": T, "x": x, "n": n}
    a = best("step_record(T, n)", g, 1) / n
    b = best("step_slots(x, n)", g, 1) / n
    print(f"compiled loop: record fields {a:.2f} ns/iteration, float slots {b:.2f} ns/iteration "
          f"(ratio {a / b:.2f})")
    r, s, lst = T[0], REC.Slots(), [0.0] * 6
    g = {"r": r, "s": s, "lst": lst}
    rf, sf, lf = best("r.f_d", g, 100_000), best("s.f_d", g, 100_000), best("lst[0]", g, 100_000)
    print(f"from CPython, one read: numpy record field {rf:.0f} ns, __slots__ attribute {sf:.0f} "
          f"ns, list slot {lf:.0f} ns (record / slots {rf / sf:.0f}x)")
    touch_record(r), touch_table(T), touch_array(x)
    g = {"touch_record": touch_record, "touch_table": touch_table, "touch_array": touch_array,
         "r": r, "T": T, "x": x}
    print("dispatch of one compiled call: record {:.0f} ns, 1-row table {:.0f} ns, float array "
          "{:.0f} ns".format(best("touch_record(r)", g, 20_000), best("touch_table(T)", g, 20_000),
                             best("touch_array(x)", g, 20_000)))


if __name__ == "__main__":
    main()
