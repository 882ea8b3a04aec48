"""sitl_plant.kernels (numba) against the plain-Python reference: the same numbers, step for step.

PlantCore(accel=True) runs each control period in the compiled kernel, PlantCore(accel=False) in
physics.Physics / sensors.Sensors / Autopilot.rate_torque. Both are driven through the same
scripted inputs and every /truth record, telemetry snapshot and event must be identical (IEEE
arithmetic in the same order, no fastmath: bit for bit, not just within 1e-12).
"""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from mission.model import G_M_S2, default_mission_path, load_mission
from sitl_plant import kernels as K
from sitl_plant.core import PlantCore
from sitl_plant.sensors import _normal3, _stream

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
        rec.append((core.truth(), core.telemetry(), [tuple(e) for e in core.drain_events()],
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
            core.physics.external_force_ned_n[:] = [0.0, 0.0, 0.0]
    return script


def _idle(core, k):
    pass


def _drop(core, k):
    """Motors off in the air (forced disarm), rolled 60 deg: a hard landing on an arm end."""
    if k == 5:
        core.command(400, (0.0, 21196.0))
        half = math.radians(30.0)
        core.reset_state((0.0, 0.0, -2.0), (math.cos(half), math.sin(half), 0.0, 0.0))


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
    "sphere": (BASE.replace("surface", kind="sphere", center_ned_m=(1.2, 0.0, -1.5),
                            radius_m=0.5).replace("plant", start="hover",
                                                  start_position_ned_m=(0.45, 0.0, -1.5)),
               900, _offboard_push(push_n=4.0)),
    "cylinder": (BASE.replace("surface", kind="cylinder", center_ned_m=(1.2, 0.0, -1.5),
                              radius_m=0.5).replace("plant", start="hover",
                                                    start_position_ned_m=(0.4, 0.0, -1.5)),
                 900, _offboard_push(push_n=4.0)),
}


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_kernel_periods_equal_the_reference(name):
    mission, n, script = SCENARIOS[name]
    ref = PlantCore(mission, accel=False)
    fast = PlantCore(mission, accel=True)
    assert fast.accelerated and not ref.accelerated
    a = _drive(ref, n, script)
    b = _drive(fast, n, script)
    for k, (x, y) in enumerate(zip(a, b)):
        assert x == y, f"{name}: step {k} differs"
    events = [e for r in a for e in r[2]]
    kinds = {e[3] for e in events}
    if "wall" in name or name in ("sphere", "cylinder", "PID rate loop", "motor lag"):
        assert "contact" in kinds                # the scenario reaches the contact code
    if "dropped" in name:
        assert {"hard_landing", "collision"} <= kinds
    if "stiff" in name:
        assert max(r[3] for r in a) > 1          # substeps were needed


def test_mt_random_is_pythons_random_number_for_number():
    rng = random.Random("aerotool-sensors:7:gyro")
    st = np.array(rng.getstate()[1], dtype=np.uint32)
    got = [K.mt_random(st) for _ in range(3000)]         # crosses a twist (624 words)
    want = [rng.random() for _ in range(3000)]
    assert got == want
    assert tuple(int(x) for x in st) == rng.getstate()[1]


def test_normal3_draws_the_sensor_streams_numbers():
    rng = _stream(3, "force")
    st = np.array(rng.getstate()[1], dtype=np.uint32)
    ref = _normal3(_stream(3, "force"))
    for _ in range(500):
        assert K._normal3(st) == ref()


def test_reset_state_and_sync_keep_the_two_paths_together():
    m = _hover(x=0.3)
    cores = [PlantCore(m, accel=False), PlantCore(m, accel=True)]
    out = []
    for core in cores:
        for k in range(150):
            core.setpoint(0.0, 0.0, 0.0, HOVER_NORM, core.t_us // 1000)
            core.step()
        core.reset_state((0.5, 0.1, -1.2), (0.99, 0.05, 0.0, 0.1), vel=(0.1, 0.0, 0.0))
        for k in range(150):
            core.setpoint(0.0, 0.0, 0.0, HOVER_NORM, core.t_us // 1000)
            core.step()
        core.sync_sensors()           # the streams back in the Sensors object
        out.append((core.truth(), core.telemetry(), core.sensors.imu(core.physics),
                    core.sensors._rng["torque"].random()))
    assert out[0] == out[1]


def test_external_force_is_read_every_period():
    m = _hover()
    a, b = PlantCore(m, accel=False), PlantCore(m, accel=True)
    for core in (a, b):
        core.physics.external_force_ned_n = [0.0, 1.0, 0.0]     # a new list, not a mutation
        for _ in range(50):
            core.step()
    assert a.truth() == b.truth() and a.physics.vel[1] > 0.0


def test_accel_follows_the_environment_switch(monkeypatch):
    monkeypatch.setenv("AEROTOOL_NUMBA", "0")
    assert not PlantCore(BASE).accelerated
    monkeypatch.setenv("AEROTOOL_NUMBA", "1")
    assert PlantCore(BASE).accelerated
