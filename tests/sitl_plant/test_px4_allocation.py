"""PX4's control allocation and motor output as the plant runs them (sitl_plant/px4.py).

The cases of PX4's own ControlAllocationSequentialDesaturationTest.cpp (its "standard" quad: rotors
at (+-1, +-1) m, thrust coefficient 1, moment ratio +-0.05, plain pseudo-inverse), with PX4's
expected actuator values, and the normalised mix of a multirotor."""

import math

import numpy as np
import pytest

from aerotool.mission import airframe as AF
from aerotool.mission.model import parse_mission
from aerotool.sitl_plant import px4 as X4

PX4_QUAD = ((1.0, 1.0, 0.05), (-1.0, -1.0, 0.05), (1.0, -1.0, -0.05), (-1.0, 1.0, -0.05))
MARGIN = X4.MINIMUM_YAW_MARGIN


def _allocate(roll, pitch, yaw, thrust_z_total, airmode=0, normalize=False, rotors=PX4_QUAD):
    """PX4's allocator with thrust_z = thrust_z_total (negative = up) -> the 4 motor values."""
    mix, eff_n, eff = AF.allocation_matrices(rotors, 1.0, normalize=normalize)
    Q = X4.PARAMS.table(1, X4.ENABLED)[0]
    Q.mix[:] = mix.ravel()
    Q.eff_n[:] = eff_n.ravel()
    Q.airmode = int(airmode)
    X = X4.new_state()[0]
    X4.allocate(X, Q, roll, pitch, yaw, -thrust_z_total)
    return np.array(X.u, dtype=float), np.array(X.unalloc, dtype=float)


def test_only_yaw_at_zero_thrust_gives_zero():
    u, _ = _allocate(0.0, 0.0, 1.0, 0.0)
    assert np.all(u == 0.0)


def test_thrust_z_splits_evenly():
    u, un = _allocate(0.0, 0.0, 0.0, -0.75)
    assert u == pytest.approx([0.1875] * 4, abs=1e-4)
    assert np.abs(un).max() < 1e-12


def test_thrust_and_yaw():
    u, _ = _allocate(0.0, 0.0, 0.02, -0.75)
    hi, lo = 0.75 / 4 + 0.02 * 5, 0.75 / 4 - 0.02 * 5
    assert u == pytest.approx([hi, hi, lo, lo], abs=1e-4)


def test_thrust_and_saturated_yaw_keeps_thrust_on_two_motors():
    u, un = _allocate(0.0, 0.0, 0.25, -0.75)
    assert u == pytest.approx([0.375, 0.375, 0.0, 0.0], abs=1e-4)
    assert un[2] > 0.0                      # yaw not achieved: the rate loop's integrator is clipped


def test_thrust_and_pitch():
    u, _ = _allocate(0.0, 0.1, 0.0, -0.75)
    hi, lo = 0.75 / 4 + 0.1 / 4, 0.75 / 4 - 0.1 / 4
    assert u == pytest.approx([hi, lo, hi, lo], abs=1e-4)


def test_reduced_thrust_and_yaw():
    u, _ = _allocate(0.0, 0.0, 1.0, -0.8 * 4)
    diff = 1.0 + MARGIN - 0.8
    hi, lo = 0.8 + diff - MARGIN, 0.8 - diff - MARGIN
    assert u == pytest.approx([hi, hi, lo, lo], abs=1e-4)


def test_reduced_thrust_and_pitch():
    u, un = _allocate(0.0, 2.0, 0.0, -0.75 * 4)
    over = 0.75 + 2.0 / 4 - 1.0
    hi, lo = 0.75 + 2.0 / 4 - over, 0.75 - 2.0 / 4 - over
    assert u == pytest.approx([hi, lo, hi, lo], abs=1e-4)


def test_normalised_mix_of_a_symmetric_quad():
    mix, _, eff = AF.allocation_matrices(AF.quad_x_rotors(0.2, 0.05), 7.5)
    # PX4 normalises roll/pitch entries to +-1/sqrt(2), yaw to +-1, thrust to 1
    assert np.abs(mix[:, AF.ROLL]) == pytest.approx([math.sqrt(0.5)] * 4)
    assert np.abs(mix[:, AF.YAW]) == pytest.approx([1.0] * 4)
    assert mix[:, AF.THRUST] == pytest.approx([1.0] * 4)
    phys = eff @ mix
    # one unit of normalised roll: 2 sqrt(2) ct d (d = 0.2 / sqrt 2), yaw 4 ct km, thrust 4 ct
    assert phys[AF.ROLL, AF.ROLL] == pytest.approx(2 * math.sqrt(2) * 7.5 * 0.2 / math.sqrt(2))
    assert phys[AF.YAW, AF.YAW] == pytest.approx(4 * 7.5 * 0.05)
    assert phys[AF.THRUST, AF.THRUST] == pytest.approx(30.0)
    assert abs(phys[AF.ROLL, AF.PITCH]) < 1e-12 and abs(phys[AF.YAW, AF.THRUST]) < 1e-12


def test_x500_scale_uses_the_shorter_arm():
    """The x500's CA geometry: roll and pitch share the larger scale (the pitch axis, 0.13 m)."""
    x500 = ((0.13, 0.22, 0.05), (-0.13, -0.20, 0.05), (0.13, -0.22, -0.05), (-0.13, 0.20, -0.05))
    mix, _, eff = AF.allocation_matrices(x500, 6.5)
    assert np.max(np.abs(mix[:, AF.PITCH])) == pytest.approx(math.sqrt(0.5), abs=1e-3)
    assert np.max(np.abs(mix[:, AF.ROLL])) < 0.5
    phys = eff @ mix
    assert phys[AF.ROLL, AF.ROLL] == pytest.approx(phys[AF.PITCH, AF.PITCH], rel=1e-6)


@pytest.mark.parametrize("fac", [0.0, 0.3, 0.7, 1.0])
def test_thr_mdl_fac_inverts_its_curve(fac):
    for c in np.linspace(0.0, 1.0, 21):
        x = AF.thrust_curve_inverse(float(c), fac)
        assert 0.0 <= x <= 1.0 + 1e-12
        assert AF.thrust_curve(x, fac) == pytest.approx(c, abs=1e-12)


def test_motors_are_linear_when_thr_mdl_fac_matches_them():
    m = parse_mission("", "<t>")
    Q = X4.setup(m, 1000)[0]
    X = X4.new_state()[0]
    for t in (0.2, 0.49, 0.8):
        X.x[:] = [X4.thrust_curve_inverse(t, m.px4.THR_MDL_FAC)] * 4
        thrust, *tau = X4.motor_wrench(X, Q)
        assert thrust == pytest.approx(t * m.vehicle.max_thrust_n, rel=1e-12)
        assert max(abs(v) for v in tau) < 1e-12
    m2 = m.replace("px4", THR_MDL_FAC=0.0)     # PX4's default with curved motors: not linear
    X.x[:] = [X4.thrust_curve_inverse(0.49, m2.px4.THR_MDL_FAC)] * 4
    thrust, *_ = X4.motor_wrench(X, X4.setup(m2, 1000)[0])
    assert thrust < 0.49 * m.vehicle.max_thrust_n * 0.9
