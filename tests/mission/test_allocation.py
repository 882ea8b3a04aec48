"""mission.allocation (the feasibility pass's PX4 allocation) against the plant's replica of PX4's
ControlAllocationSequentialDesaturation (sitl_plant/px4.py `allocate`), and what it says."""

import random

import numpy as np
import pytest

from aerotool.mission import allocation as A
from aerotool.mission.model import default_mission_path, load_mission
from aerotool.sitl_plant import px4 as X4


def _replica(m, roll, pitch, yaw, thrust, airmode):
    m2 = m.replace("px4", MC_AIRMODE=airmode)
    Q = X4.setup(m2, m2.plant.physics_rate_hz)[0]
    X = X4.new_state()[0]
    X4.allocate(X, Q, roll, pitch, yaw, thrust)
    return tuple(X.u)


@pytest.mark.parametrize("airmode", [0, 1, 2])
def test_the_pure_allocation_equals_the_plants_replica(airmode):
    m = load_mission(default_mission_path())
    mix, eff_n, _ = A.mixer(m.vehicle)
    rng = random.Random(22 + airmode)
    for _ in range(300):
        r, p, y = (rng.uniform(-1.5, 1.5) for _ in range(3))
        t = rng.uniform(0.0, 1.0)
        got = A.allocate(mix, eff_n, r, p, y, t, airmode).u
        assert got == pytest.approx(_replica(m, r, p, y, t, airmode), abs=1e-9)


def test_airmode_0_gives_up_yaw_first_and_airmode_2_keeps_it():
    """A hover thrust with a large yaw and some pitch: airmode 0 keeps roll/pitch and thrust and
    cuts yaw; airmode 2 raises or lowers the thrust to give more of the yaw."""
    m = load_mission(default_mission_path())
    mix, eff_n, _ = A.mixer(m.vehicle)
    a0 = A.allocate(mix, eff_n, 0.0, 0.3, 1.0, 0.45, 0)
    assert a0.achieved[1] == pytest.approx(0.3, abs=1e-9)
    assert a0.achieved[3] == pytest.approx(0.45, abs=1e-9)
    assert a0.achieved[2] < 0.9
    a2 = A.allocate(mix, eff_n, 0.0, 0.3, 1.0, 0.45, 2)
    assert a2.achieved[2] >= a0.achieved[2]


def test_allocate_wrench_in_si_units_round_trips_a_feasible_demand():
    m = load_mission(default_mission_path())
    a, tau, thrust = A.allocate_wrench(m.vehicle, 0, (0.2, -0.5, 0.1), 16.0)
    assert tau == pytest.approx((0.2, -0.5, 0.1), abs=1e-9)
    assert thrust == pytest.approx(16.0, abs=1e-9)
    assert all(0.0 <= x <= 1.0 for x in a.u)
