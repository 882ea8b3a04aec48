"""sitl_plant.kernels compiled (numba) against the same functions interpreted (AEROTOOL_NUMBA=0):
the same numbers, step for step.

The plant's arithmetic exists once (sitl_plant.kernels); `mission.jit.njit` compiles it or,
with AEROTOOL_NUMBA=0 at import, leaves it plain Python. A subprocess with the switch off drives
the same scripted scenarios as this process (compiled), and every /truth record, telemetry
snapshot and event must be identical (IEEE arithmetic in the same order, no fastmath: bit for
bit, not just within 1e-12).
"""

from __future__ import annotations

import math
import os
import pickle
import random
import subprocess
import sys

import numpy as np
import pytest

from aerotool.mission.model import G_M_S2, default_mission_path, load_mission
from aerotool.mission import jit
from aerotool.sitl_plant import kernels as K
from aerotool.sitl_plant.core import PlantCore
from aerotool.sitl_plant.sensors import _stream

BASE = load_mission(default_mission_path())
HOVER_NORM = BASE.vehicle.mass_kg * G_M_S2 / BASE.vehicle.max_thrust_n


def _hover(x=0.0, z=-1.5, **sections):
    m = BASE.replace("plant", start="hover", start_position_ned_m=(x, 0.0, z))
    for name, kw in sections.items():
        m = m.replace(name, **kw)
    return m


def _drive(core, n, script):
    rec = []
    for k in range(n):
        script(core, k)
        core.step()
        rec.append((core.truth(), tuple(core.telemetry()),
                    [tuple(e) for e in core.drain_events()],
                    core.physics.substeps, core.physics.feet_in_contact,
                    tuple(core.physics.specific_force_frd_m_s2),
                    tuple(core.physics.ground_force_ned_n)))
    return rec


def _offboard_push(push_n=3.0, start=300, stop=700):
    """Setpoints all along, OFFBOARD at 1.04 s, a push toward the wall for a while."""
    def script(core, k):
        core.setpoint(0.01 * math.sin(k * 0.01), -0.02, 0.003,
                      HOVER_NORM * (1.0 + 0.05 * math.sin(k * 0.02)), core.t_us // 1000)
        if k == 260:
            core.command(176, (1.0, 6.0, 0.0))
        if k == start:
            core.physics.external_force_ned_n[:] = [push_n, 0.0, 0.0]
        if k == stop:
            core.physics.external_force_ned_n = [0.0, 0.0, 0.0]
    return script


def _idle(core, k):
    pass


def _drop(core, k):
    """Motors off in the air (forced disarm), rolled 60 deg: a hard landing on an arm end."""
    if k == 5:
        core.command(400, (0.0, 21196.0))
        half = math.radians(30.0)
        core.reset_state((0.0, 0.0, -2.0), (math.cos(half), math.sin(half), 0.0, 0.0))


def _reset_midway(core, k):
    core.setpoint(0.0, 0.0, 0.0, HOVER_NORM, core.t_us // 1000)
    if k == 150:
        core.reset_state((0.5, 0.1, -1.2), (0.99, 0.05, 0.0, 0.1), vel=(0.1, 0.0, 0.0))


SCENARIOS = {
    "wall push, paper rate loop": (_hover(x=0.64), 1200, _offboard_push()),
    "sensor delay, noise and bias": (
        _hover(x=0.64, sensors=dict(force_delay_s=0.013, position_noise_m=0.01,
                                    velocity_noise_m_s=0.02, attitude_noise_rad=0.01,
                                    rate_noise_rad_s=0.01, force_bias_n=(0.1, 0.2, -0.3))),
        900, _offboard_push()),
    "PID rate loop": (_hover(x=0.64, plant=dict(rate_controller="pid")), 900, _offboard_push()),
    "motor lag": (_hover(x=0.64, vehicle=dict(motor_time_constant_s=0.02)), 900,
                  _offboard_push()),
    "stiff wall (substeps)": (_hover(x=0.64, surface=dict(stiffness_n_m=60000.0)), 700,
                              _offboard_push(push_n=8.0)),
    "on the ground, idle": (BASE, 600, _idle),
    "hold in the air": (_hover(z=-0.5), 600, _idle),
    "dropped: hard landing and collision": (_hover(z=-2.0), 700, _drop),
    "reset_state midway": (_hover(x=0.3), 300, _reset_midway),
    "sphere": (BASE.replace("surface", kind="sphere", center_ned_m=(1.2, 0.0, -1.5),
                            radius_m=0.5).replace("plant", start="hover",
                                                  start_position_ned_m=(0.45, 0.0, -1.5)),
               900, _offboard_push(push_n=4.0)),
    "cylinder": (BASE.replace("surface", kind="cylinder", center_ned_m=(1.2, 0.0, -1.5),
                              radius_m=0.5).replace("plant", start="hover",
                                                    start_position_ned_m=(0.4, 0.0, -1.5)),
                 900, _offboard_push(push_n=4.0)),
}


def run_all(names=None) -> dict:
    """The scenarios' records (`names`, default all), the streams' next numbers, and which mode
    this process is in."""
    out = {"compiled": jit.ENABLED, "accelerated": PlantCore(BASE).accelerated,
           "period_is_plain_python": not hasattr(K.period, "py_func")}
    for name, (mission, n, script) in SCENARIOS.items():
        if names is not None and name not in names:
            continue
        core = PlantCore(mission)
        rec = _drive(core, n, script)
        out[name] = (rec, core.sensors.stream("torque").random(), core.sensors.imu(core.physics))
    return out


INTERPRETERS = 2
"""Subprocesses running the scenarios interpreted, side by side (each takes every
INTERPRETERS-th scenario by length), while this process runs them compiled."""


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    """(interpreted, compiled): every scenario's records both ways."""
    d = tmp_path_factory.mktemp("interp")
    env = dict(os.environ, AEROTOOL_NUMBA="0")
    by_length = sorted(SCENARIOS, key=lambda name: -SCENARIOS[name][1])
    shards = [by_length[i::INTERPRETERS] for i in range(INTERPRETERS)]
    procs = [subprocess.Popen([sys.executable, __file__, str(d / f"records{i}.pkl"), *names],
                              env=env) for i, names in enumerate(shards)]
    try:
        compiled = run_all()
        for p in procs:
            assert p.wait(timeout=1800) == 0, "an interpreted run failed (its output is above)"
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    interpreted = {}
    for i in range(INTERPRETERS):
        with open(d / f"records{i}.pkl", "rb") as f:
            interpreted.update(pickle.load(f))
    return interpreted, compiled


@pytest.fixture(scope="module")
def interpreted(both):
    return both[0]


@pytest.fixture(scope="module")
def compiled(both):
    return both[1]


@pytest.mark.flight
def test_the_switch_compiles_or_leaves_plain_python(interpreted, compiled):
    assert jit.ENABLED and compiled["compiled"] and compiled["accelerated"]
    assert not compiled["period_is_plain_python"]
    assert not interpreted["compiled"] and not interpreted["accelerated"]
    assert interpreted["period_is_plain_python"]


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_compiled_periods_equal_the_interpreted_ones(name, interpreted, compiled):
    a, b = interpreted[name], compiled[name]
    for k, (x, y) in enumerate(zip(a[0], b[0])):
        assert x == y, f"{name}: step {k} differs"
    assert len(a[0]) == len(b[0]) and a[1:] == b[1:]
    kinds = {e[3] for r in b[0] for e in r[2]}
    if "wall" in name or name in ("sphere", "cylinder", "PID rate loop", "motor lag"):
        assert "contact" in kinds                # the scenario reaches the contact code
    if "dropped" in name:
        assert {"hard_landing", "collision"} <= kinds
    if "stiff" in name:
        assert max(r[3] for r in b[0]) > 1       # substeps were needed


def test_mt_random_is_pythons_random_number_for_number():
    rng = random.Random("aerotool-sensors:7:gyro")
    st = np.array(rng.getstate()[1], dtype=np.uint32)
    got = [K.mt_random(st) for _ in range(3000)]         # crosses a twist (624 words)
    want = [rng.random() for _ in range(3000)]
    assert got == want
    assert tuple(int(x) for x in st) == rng.getstate()[1]


def test_normal3_is_box_muller_on_the_sensor_stream():
    rng = _stream(3, "force")
    st = np.array(rng.getstate()[1], dtype=np.uint32)
    for _ in range(500):
        u = [rng.random() for _ in range(4)]
        a = math.sqrt(-2.0 * math.log(1.0 - u[0]))
        b = math.sqrt(-2.0 * math.log(1.0 - u[2]))
        t = 2.0 * math.pi * u[1]
        assert K.normal3(st) == (a * math.cos(t), a * math.sin(t),
                                 b * math.cos(2.0 * math.pi * u[3]))


def test_external_force_is_read_every_period():
    core = PlantCore(_hover())
    core.physics.external_force_ned_n = [0.0, 1.0, 0.0]     # a new list, not a mutation
    for _ in range(50):
        core.step()
    assert core.physics.vel[1] > 0.0
    assert list(core.physics.external_force_ned_n) == [0.0, 1.0, 0.0]


def test_the_rate_loops_state_is_declared_once_by_name():
    """The plant's rate loop (kernels RATE_STATE / RATE_PARAMS) and PX4's (px4 STATE / PARAMS)
    are records: the compiled table and the interpreted row have the same fields, every one
    with a line of meaning; a field declared twice is refused; `clear` zeroes a row both ways."""
    from aerotool.sitl_plant import px4 as X4

    for rec in (K.RATE_STATE, K.RATE_PARAMS, X4.STATE, X4.PARAMS):
        assert rec.dtype.names == rec.names == rec.Slots.__slots__
        assert all(f.doc for f in rec.fields)
        for compiled in (True, False):
            row = rec.table(1, compiled)[0]
            for f in rec.fields:
                if f.n:
                    getattr(row, f.name)[f.n - 1] = 1
                else:
                    setattr(row, f.name, 1)
            rec.clear(row)
            assert all((getattr(row, f.name)[f.n - 1] if f.n else getattr(row, f.name)) == 0
                       for f in rec.fields)
    with pytest.raises(ValueError):
        jit.Record("Twice", (jit.f8("a", "", "one"), jit.f8("a", "", "two")))


def test_the_truth_record_is_the_logs():
    """The kernels' TRUTH declaration carries LOG.md's /truth names (runlog.schemas), in order,
    and truth_record / truth_of (floats or a row object) give the same dict."""
    from aerotool.runlog.schemas import TRUTH_FIELDS

    assert ("t_s",) + K.TRUTH.names == tuple(TRUTH_FIELDS)
    rows = K.TRUTH.table(1, True)
    v = rows.view(np.float64)
    v[:] = np.arange(1.0, K.TRUTH_SIZE + 1.0)
    slots = K.TRUTH.table(1, False)
    for name in K.TRUTH.names:
        val = getattr(K.TRUTH.view(rows), name)
        setattr(slots[0], name, val.tolist() if hasattr(val, "tolist") else val)
    a = K.truth_record(5_000_000, v.tolist())
    assert a == K.truth_of(5_000_000, slots[0]) == K.truth_dict(5_000_000, rows)
    assert a["t_s"] == 5.0 and a["position_ned_m"] == [1.0, 2.0, 3.0]
    assert a["in_contact"] is True and a["saturated_steps"][0] == int(a["saturated_steps"][0])


if __name__ == "__main__":
    # python test_plant_kernels.py OUT.pkl [scenario names...]: their records, pickled
    records = run_all(sys.argv[2:] or None)
    with open(sys.argv[1], "wb") as f:
        pickle.dump(records, f)
