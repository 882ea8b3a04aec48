"""Aerodynamic drag in the plant's physics (issue 21 item 1): linear drag -kdv v on the centre
of mass (NED, still air) and angular damping -kdw omega (body FRD), PX4 SIH's first-order model
(simulator_sih/sih.cpp: _Fa_E = -_KDV * _v_E; _Ma_B = -_KDW * _w_B). One implementation, the
RK4 derivative in sitl_plant/kernels.py, used by every path."""

from __future__ import annotations

import math

import pytest

from aerotool.mission.model import G_M_S2, Mission
from aerotool.sitl_plant.physics import Physics

DT = 1e-3


def physics(kdv=1.0, kdw=0.025, **vehicle):
    m = Mission()
    m = m.replace("vehicle", drag_n_s_m=kdv, angular_damping_nm_s_rad=kdw, **vehicle)
    return m, Physics(m)


def run(phys, seconds, thrust, tau=(0.0, 0.0, 0.0)):
    for _ in range(int(round(seconds / DT))):
        phys.step(thrust, tau, DT)


def test_the_defaults_are_sih_s():
    v = Mission().vehicle
    assert v.drag_n_s_m == 1.0                      # SIH_KDV default, N s/m
    assert v.angular_damping_nm_s_rad == 0.025      # SIH_KDW default, N m s/rad


@pytest.mark.parametrize("tilt_deg,kdv", [(10.0, 1.0), (20.0, 0.5), (30.0, 2.0)])
def test_a_tilted_vehicle_reaches_its_terminal_speed(tilt_deg, kdv):
    """Rolled by phi with thrust m g / cos phi (vertical balance), no torque: the horizontal
    thrust m g tan phi is balanced by drag at v = m g tan phi / kdv (east for a right roll)."""
    m, phys = physics(kdv=kdv)
    mass = m.vehicle.mass_kg
    phi = math.radians(tilt_deg)
    phys.reset((-100.0, 0.0, -500.0), (math.cos(phi / 2), math.sin(phi / 2), 0.0, 0.0))
    run(phys, 25.0 * mass / kdv, mass * G_M_S2 / math.cos(phi))
    v_t = mass * G_M_S2 * math.tan(phi) / kdv
    assert phys.vel[1] == pytest.approx(v_t, rel=1e-5)
    assert abs(phys.vel[0]) < 1e-9 and abs(phys.vel[2]) < 1e-6
    # the accelerometer feels thrust and drag: at terminal speed they hold the weight, so it
    # reads R^T (0, 0, -g) as at rest (without the drag term its y would be 0)
    f = phys.specific_force_frd_m_s2
    assert f == pytest.approx([0.0, -G_M_S2 * math.sin(phi), -G_M_S2 * math.cos(phi)], abs=1e-4)


def test_free_fall_tends_to_m_g_over_kdv_as_sih_documents():
    m, phys = physics(kdv=1.0)
    phys.reset((-100.0, 0.0, -2000.0), (1.0, 0.0, 0.0, 0.0))
    mass = m.vehicle.mass_kg
    tau_s = mass / 1.0
    run(phys, tau_s, 0.0)                 # one time constant: (1 - 1/e) of terminal speed
    assert phys.vel[2] == pytest.approx(mass * G_M_S2 * (1.0 - math.exp(-1.0)), rel=1e-6)
    run(phys, 20.0 * tau_s, 0.0)
    assert phys.vel[2] == pytest.approx(mass * G_M_S2 / 1.0, rel=1e-6)


def test_angular_damping_decays_a_spin_about_a_principal_axis():
    m, phys = physics(kdw=0.025)
    jz = m.vehicle.inertia_kg_m2[2]
    phys.reset((-100.0, 0.0, -100.0), (1.0, 0.0, 0.0, 0.0), omega=(0.0, 0.0, 3.0))
    run(phys, 2.0, 0.0)
    assert phys.omega[2] == pytest.approx(3.0 * math.exp(-0.025 * 2.0 / jz), rel=1e-8)


def test_drag_dissipates_exactly_kdv_v2_plus_kdw_w2():
    """No thrust, no torque, a tumbling throw far from the wall: the mechanical energy falls
    at the rate kdv |v|^2 + kdw |omega|^2 (drag does no other work) and never rises."""
    m, phys = physics(kdv=0.8, kdw=0.02, inertia_kg_m2=(0.02, 0.03, 0.05))
    phys.reset((-100.0, 0.0, -300.0), (0.9, 0.1, -0.3, 0.2), vel=(4.0, -2.0, -6.0),
               omega=(1.0, 4.0, 0.5))
    e = phys.mechanical_energy_j()
    for _ in range(300):
        v, w = phys.vel, phys.omega
        p0 = 0.8 * sum(c * c for c in v) + 0.02 * sum(c * c for c in w)
        phys.step(0.0, (0.0, 0.0, 0.0), DT)
        v, w = phys.vel, phys.omega
        p1 = 0.8 * sum(c * c for c in v) + 0.02 * sum(c * c for c in w)
        e1 = phys.mechanical_energy_j()
        assert e1 < e
        assert (e - e1) == pytest.approx(0.5 * (p0 + p1) * DT, rel=1e-5)
        e = e1


def test_zero_drag_is_the_rigid_body_alone():
    m, phys = physics(kdv=0.0, kdw=0.0)
    phys.reset((-100.0, 0.0, -20.0), (1.0, 0.0, 0.0, 0.0), vel=(3.0, 0.0, 0.0),
               omega=(0.0, 0.0, 2.0))
    run(phys, 1.0, 0.0)
    assert phys.vel == pytest.approx([3.0, 0.0, G_M_S2], abs=1e-9)
    assert phys.omega[2] == pytest.approx(2.0, abs=1e-12)
