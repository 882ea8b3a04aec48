"""benchmarks/px4_side_by_side.py's pure parts (the benchmark itself runs PX4 SIH and is not a
test): the plant's airframe matched to PX4 SIH's quadrotor X (simulator_sih/sih.cpp
generate_force_and_torques with sih_params.c's defaults), the step figures, the mode names."""

from __future__ import annotations

import importlib.util
import math
import random
from pathlib import Path

import pytest

from aerotool.mission.airframe import rotors_of
from aerotool.mission.model import G_M_S2, load_mission

_SPEC = importlib.util.spec_from_file_location(
    "px4_side_by_side", Path(__file__).resolve().parents[2] / "benchmarks" / "px4_side_by_side.py")
B = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(B)

# sih_params.c defaults
SIH_MASS, SIH_T_MAX, SIH_Q_MAX, SIH_L_ROLL, SIH_L_PITCH = 1.0, 5.0, 0.1, 0.2, 0.2


def test_the_matched_vehicle_gives_sih_s_forces_and_torques(tmp_path):
    m = load_mission(B.sih_mission(tmp_path / "sih.toml"))
    v = m.vehicle
    assert v.mass_kg == SIH_MASS and v.inertia_kg_m2 == (0.025, 0.025, 0.030)
    assert (v.drag_n_s_m, v.angular_damping_nm_s_rad, v.motor_time_constant_s) == (
        1.0, 0.025, 0.05)
    assert m.px4.MPC_THR_HOVER == pytest.approx(SIH_MASS * G_M_S2 / (4 * SIH_T_MAX))   # 0.4905
    rotors = rotors_of(v)
    rng = random.Random(3)
    for _ in range(20):
        u = [rng.random() for _ in range(4)]
        thrust = [r.ct_n * (v.motor_thrust_curve * x * x + (1 - v.motor_thrust_curve) * x)
                  for r, x in zip(rotors, u)]
        # a rotor at (px, py) pushing T along -z body: r x F = (-py T, px T, 0), km T about z
        ours = (sum(-r.py_m * t for r, t in zip(rotors, thrust)),
                sum(r.px_m * t for r, t in zip(rotors, thrust)),
                sum(r.km_m * t for r, t in zip(rotors, thrust)), sum(thrust))
        sih = (SIH_L_ROLL * SIH_T_MAX * (-u[0] + u[1] + u[2] - u[3]),
               SIH_L_PITCH * SIH_T_MAX * (u[0] - u[1] + u[2] - u[3]),
               SIH_Q_MAX * (u[0] + u[1] - u[2] - u[3]), SIH_T_MAX * sum(u))
        assert ours == pytest.approx(sih, abs=1e-12)
    # PX4 main's default gains, the rate loop at SIH's 250 Hz IMU
    assert (m.px4.MC_ROLLRATE_P, m.px4.MC_ROLLRATE_I, m.px4.MC_ROLLRATE_D) == (0.15, 0.2, 0.003)
    assert m.px4.IMU_GYRO_RATEMAX == 250 and m.px4.THR_MDL_FAC == 0.0


def test_rise_and_overshoot_of_a_sampled_step():
    t = [0.01 * k for k in range(101)]
    wn, z = 10.0, 0.5                       # a second-order step: 16.3 % overshoot
    wd = wn * math.sqrt(1 - z * z)
    y = [1 - math.exp(-z * wn * s) * (math.cos(wd * s) + z / math.sqrt(1 - z * z)
                                        * math.sin(wd * s)) for s in t]
    rise, over = B.rise_overshoot(t, [2 * v for v in y], 0.0, 2.0)
    assert over == pytest.approx(100 * math.exp(-z * math.pi / math.sqrt(1 - z * z)), abs=0.2)
    assert rise == pytest.approx(0.16, abs=0.011)     # 10-90 %: 1.6 / wn at z = 0.5


def test_mode_names_from_px4_s_custom_mode():
    assert B.mode_name(6 << 16) == "Offboard"
    assert B.mode_name((4 << 16) | (5 << 24)) == "RTL"
    assert B.mode_name(0x3040000) == "Hold"
    assert B.mode_name((4 << 16) | (6 << 24)) == "Land"
