"""sitl_plant.physics: rigid body, tool contact, ground, actuators, events (pure core).

These tests check the rigid body and its contacts against closed forms, so their vehicle has no
aerodynamic drag (`[vehicle] drag_n_s_m = angular_damping_nm_s_rad = 0`); the drag itself is
tests/sitl_plant/test_drag.py's."""

from __future__ import annotations

import math

import pytest

from aerotool.mission.model import G_M_S2
from aerotool.mission.model import Mission as _Mission
from aerotool.sitl_plant.physics import Physics
from paper_loop import paper_loop

DT = 1e-3


def Mission():
    """The default mission without drag (the module doc)."""
    return _Mission().replace("vehicle", drag_n_s_m=0.0, angular_damping_nm_s_rad=0.0)

LEVEL = (1.0, 0.0, 0.0, 0.0)
FLIPPED = (0.0, 1.0, 0.0, 0.0)          # 180 deg about body x: body z points up
YAW_180 = (0.0, 0.0, 0.0, 1.0)


def mission(**sections):
    m = paper_loop(Mission())
    for name, changes in sections.items():
        m = m.replace(name, **changes)
    return m


def mat_vec(r, v):
    return tuple(r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2] for i in range(3))


def mat_t_vec(r, v):
    return tuple(r[0][i] * v[0] + r[1][i] * v[1] + r[2][i] * v[2] for i in range(3))


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def norm(a):
    return math.sqrt(sum(c * c for c in a))


def level_torque(phys, kp=2.0, kd=0.3):
    """Cancel tau_c and hold the attitude level (small-angle PD on the quaternion), FRD N m."""
    tau = phys.contact_torque_frd_nm
    q, w = phys.quat, phys.omega
    s = 1.0 if q[0] >= 0.0 else -1.0
    return tuple(-tau[i] - 2.0 * kp * s * q[i + 1] - kd * w[i] for i in range(3))


def run(phys, seconds, thrust, tau=(0.0, 0.0, 0.0), each=None):
    for _ in range(int(round(seconds / DT))):
        t = tau(phys) if callable(tau) else tau
        phys.step(thrust, t, DT)
        if each is not None:
            each(phys)


# ------------------------------------------------------------------ free flight

def test_free_fall_at_g_for_one_second():
    phys = Physics(Mission())
    phys.reset((-3.0, 2.0, -20.0), LEVEL)
    run(phys, 1.0, 0.0)
    assert phys.pos[2] == pytest.approx(-20.0 + 0.5 * G_M_S2, abs=1e-9)
    assert phys.vel[2] == pytest.approx(G_M_S2, abs=1e-9)
    assert phys.pos[:2] == pytest.approx([-3.0, 2.0], abs=1e-12)
    # an accelerometer in free fall reads zero
    assert norm(phys.specific_force_frd_m_s2) < 1e-9
    assert not phys.on_ground and not phys.in_contact and phys.events == []


def test_hover_at_mg_holds_altitude():
    m = Mission()
    phys = Physics(m)
    phys.reset((0.0, 0.0, -3.0), LEVEL)
    mg = m.vehicle.mass_kg * G_M_S2
    run(phys, 5.0, mg)
    assert phys.pos == pytest.approx([0.0, 0.0, -3.0], abs=1e-9)
    assert phys.thrust_n == mg
    assert phys.specific_force_frd_m_s2 == pytest.approx([0.0, 0.0, -G_M_S2], abs=1e-9)


def test_thrust_acts_along_minus_body_z():
    m = Mission()
    phys = Physics(m)
    ang = 0.3                                   # pitch up (nose up) by 0.3 rad about body y
    q = (math.cos(ang / 2), 0.0, math.sin(ang / 2), 0.0)
    phys.reset((0.0, 0.0, -50.0), q)
    lam = 20.0
    run(phys, 0.1, lam)
    r = phys.rotation()
    a_expected = tuple(-lam / m.vehicle.mass_kg * r[i][2] + (G_M_S2 if i == 2 else 0.0)
                       for i in range(3))
    assert phys.vel == pytest.approx([0.1 * a for a in a_expected], abs=1e-9)
    assert phys.vel[0] < -0.1                   # nose up tilts the thrust backwards (-north)


def test_torque_free_tumbling_conserves_momentum_and_energy():
    m = mission(vehicle={"inertia_kg_m2": (0.02, 0.03, 0.05)})
    phys = Physics(m)
    J = m.vehicle.inertia_kg_m2
    phys.reset((-50.0, 0.0, -200.0), (0.9, 0.1, -0.3, 0.2), omega=(0.1, 4.0, 0.1))

    def invariants(p):
        w = p.omega
        hb = tuple(J[i] * w[i] for i in range(3))
        return norm(hb), mat_vec(p.rotation(), hb), 0.5 * sum(J[i] * w[i] ** 2 for i in range(3))

    hb0, hw0, e0 = invariants(phys)
    min_wy = [phys.omega[1]]
    worst = [0.0, 0.0, 0.0]

    def check(p):
        hb, hw, e = invariants(p)
        worst[0] = max(worst[0], abs(hb - hb0) / hb0)
        worst[1] = max(worst[1], norm([hw[i] - hw0[i] for i in range(3)]) / hb0)
        worst[2] = max(worst[2], abs(e - e0) / e0)
        min_wy[0] = min(min_wy[0], p.omega[1])

    run(phys, 4.0, 0.0, each=check)
    assert min_wy[0] < -3.0          # it really tumbles: the intermediate-axis spin flips
    assert worst[0] < 1e-7 and worst[1] < 1e-7 and worst[2] < 1e-7
    assert abs(norm(phys.quat) - 1.0) < 1e-12


def test_derived_tip_kinematics_and_specific_force():
    m = Mission()
    phys = Physics(m)
    phys.reset((-2.0, 1.0, -10.0), (0.95, 0.1, 0.2, -0.2), vel=(0.3, -0.2, 0.1),
               omega=(0.4, -0.7, 1.1))
    tau = (0.05, -0.02, 0.01)
    run(phys, 0.2, 12.0, tau)
    d = m.tool.tip_offset_frd_m
    r = phys.rotation()
    rd = mat_vec(r, d)
    rwd = mat_vec(r, cross(phys.omega, d))
    assert phys.tip_ned_m == pytest.approx([phys.pos[i] + rd[i] for i in range(3)], abs=1e-12)
    assert phys.tip_vel_ned_m_s == pytest.approx([phys.vel[i] + rwd[i] for i in range(3)],
                                                 abs=1e-12)
    assert phys.h_m == pytest.approx(1.0 - phys.tip_ned_m[0], abs=1e-12)   # wall x = 1
    # specific force = R^T (xddot - g e3), xddot by a short forward difference of the velocity
    sf = phys.specific_force_frd_m_s2
    v0 = list(phys.vel)
    phys.step(12.0, tau, 1e-5)
    v_plus = list(phys.vel)
    acc = [(v_plus[i] - v0[i]) / 1e-5 for i in range(3)]
    acc[2] -= G_M_S2
    sf_fd = mat_t_vec(r, acc)
    assert sf == pytest.approx(sf_fd, abs=2e-3)
    assert sf[2] == pytest.approx(-12.0 / m.vehicle.mass_kg, abs=1e-12)


# ------------------------------------------------------------------ actuators

def test_thrust_and_torque_are_clamped():
    m = paper_loop(Mission())
    phys = Physics(m)
    phys.reset((0.0, 0.0, -5.0), LEVEL)
    phys.step(100.0, (5.0, -5.0, 5.0), DT)
    assert phys.thrust_n == m.vehicle.max_thrust_n == 30.0
    assert phys.torque_frd_nm == [2.0, -2.0, 1.0]
    phys.step(-5.0, (-0.5, 0.25, -3.0), DT)
    assert phys.thrust_n == 0.0
    assert phys.torque_frd_nm == [-0.5, 0.25, -1.0]


def test_motor_lag_reaches_63_percent_after_one_time_constant():
    tc = 0.05
    phys = Physics(mission(vehicle={"motor_time_constant_s": tc}))
    phys.reset((0.0, 0.0, -50.0), LEVEL)
    n = int(round(tc / DT))
    for _ in range(n):
        phys.step(20.0, (0.4, -0.2, 0.1), DT)
    assert phys.thrust_n / 20.0 == pytest.approx(1.0 - math.exp(-1.0), rel=1e-9)
    assert 0.630 < phys.thrust_n / 20.0 < 0.634
    assert phys.torque_frd_nm == pytest.approx([0.4 * 0.63212, -0.2 * 0.63212, 0.1 * 0.63212],
                                               rel=1e-4)
    for _ in range(n):
        phys.step(20.0, (0.4, -0.2, 0.1), DT)
    assert phys.thrust_n / 20.0 == pytest.approx(1.0 - math.exp(-2.0), rel=1e-9)
    ideal = Physics(Mission())
    ideal.reset((0.0, 0.0, -50.0), LEVEL)
    ideal.step(20.0, (0.4, -0.2, 0.1), DT)
    assert ideal.thrust_n == 20.0 and ideal.torque_frd_nm == [0.4, -0.2, 0.1]


# ------------------------------------------------------------------ tool contact

def _pushed_against_wall(m, push_n, extra=(0.0, 0.0, 0.0)):
    phys = Physics(m)
    d0 = m.tool.tip_offset_frd_m[0]
    phys.reset((1.0 - d0 - 0.001, 0.0, -1.5), LEVEL)
    phys.external_force_ned_n = [push_n + extra[0], extra[1], extra[2]]
    return phys


@pytest.mark.parametrize("push_n", [2.0, 6.0, 15.0])
def test_static_push_settles_at_the_expected_force_and_penetration(push_n):
    # tau_c = 0.3 F about body y must be cancelled: 15 N needs more than the default 2 N m
    m = mission(vehicle={"max_torque_nm": (6.0, 6.0, 1.0)})
    mg = m.vehicle.mass_kg * G_M_S2
    phys = _pushed_against_wall(m, push_n)
    run(phys, 3.0, mg, level_torque)
    K = m.surface.stiffness_n_m
    assert phys.in_contact
    assert -phys.h_m == pytest.approx(push_n / K, rel=1e-4)
    assert phys.normal_ned == pytest.approx([-1.0, 0.0, 0.0])
    assert phys.contact_force_ned_n == pytest.approx([-push_n, 0.0, 0.0], abs=1e-4)
    r = phys.rotation()
    fb = mat_t_vec(r, phys.contact_force_ned_n)
    assert phys.contact_force_frd_n == pytest.approx(fb, abs=1e-12)
    tau_c = cross(m.tool.tip_offset_frd_m, fb)
    assert phys.contact_torque_frd_nm == pytest.approx(tau_c, abs=1e-12)
    assert phys.contact_torque_frd_nm == pytest.approx([0.0, 0.3 * push_n, 0.0], abs=1e-4)
    assert norm(phys.vel) < 1e-5
    # (the levelling torque of the test's own controller may touch the clamp: "saturation")
    assert [k for k, _ in phys.events if k != "saturation"] == ["contact"]
    assert not phys.collision


def test_friction_stays_inside_the_cone_while_sliding():
    m = mission(surface={"friction_coefficient": 0.4})
    mu = 0.4
    mg = m.vehicle.mass_kg * G_M_S2
    phys = _pushed_against_wall(m, 6.0, extra=(0.0, 4.0, -1.0))   # sideways and up: it slides
    stats = {"steps": 0, "sliding": 0, "worst": 0.0}

    def check(p):
        f = p.contact_force_ned_n
        n = p.normal_ned
        N = sum(f[i] * n[i] for i in range(3))
        ft = [f[i] - N * n[i] for i in range(3)]
        yd = p.tip_vel_ned_m_s
        vn = sum(yd[i] * n[i] for i in range(3))
        vt = [yd[i] - vn * n[i] for i in range(3)]
        if not p.in_contact:
            return
        stats["steps"] += 1
        assert N >= 0.0
        assert norm(ft) <= mu * N * (1.0 + 1e-12) + 1e-12
        if norm(vt) > m.surface.stick_velocity_m_s:
            stats["sliding"] += 1
            assert norm(ft) == pytest.approx(mu * N, rel=1e-9)     # saturated: Coulomb
            assert sum(ft[i] * vt[i] for i in range(3)) < 0.0       # opposes the slip
        stats["worst"] = max(stats["worst"], norm(ft) / (mu * N) if N > 0 else 0.0)

    run(phys, 2.0, mg, level_torque, each=check)
    assert stats["steps"] >= 1900
    assert stats["sliding"] >= 0.9 * stats["steps"]
    assert stats["worst"] == pytest.approx(1.0, rel=1e-9)
    assert phys.vel[1] > 1.0                   # 4 N pull against ~2.4 N of friction


def _energy_trace(phys, seconds):
    energies = [phys.mechanical_energy_j()]
    run(phys, seconds, 0.0, each=lambda p: energies.append(p.mechanical_energy_j()))
    rises = [energies[i + 1] - energies[i] for i in range(len(energies) - 1)]
    return energies, max(rises)


# pitched so that d is horizontal: the wall's push at the tip passes through the CoM
ALIGNED = (math.cos(0.5 * math.atan2(-0.3, 0.35)), 0.0, math.sin(0.5 * math.atan2(-0.3, 0.35)),
           0.0)


@pytest.mark.parametrize("mu", [0.0, 0.2, 0.8])
def test_thrown_at_the_wall_bounces_and_never_gains_energy(mu):
    m = mission(surface={"friction_coefficient": mu})
    phys = Physics(m)
    reach = math.hypot(0.35, 0.3)
    phys.reset((1.0 - reach - 0.05, 0.0, -5.0), ALIGNED, vel=(2.0, 0.3, 0.0))
    energies, worst_rise = _energy_trace(phys, 0.3)
    assert worst_rise < 1e-9 * energies[0]
    assert energies[-1] < energies[0] - 0.5        # the contact damping took energy
    assert [k for k, _ in phys.events] == ["contact", "contact_lost"]
    # restitution of the spring-damper on the whole mass: exp(-zeta pi / sqrt(1 - zeta^2))
    zeta = 20.0 / (2.0 * math.sqrt(3000.0 * 1.5))
    e = math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta * zeta))
    assert -phys.vel[0] == pytest.approx(2.0 * e, rel=0.05)


@pytest.mark.parametrize("mu", [0.0, 0.2, 0.8])
def test_tumbling_impact_on_the_wall_never_gains_energy(mu):
    # off-axis hit: the vehicle spins, the tip hits again, the body sphere reaches the wall
    m = mission(surface={"friction_coefficient": mu})
    phys = Physics(m)
    phys.reset((1.0 - 0.35 - 0.05, 0.0, -5.0), LEVEL, vel=(2.0, 0.5, -0.3),
               omega=(0.2, -0.1, 0.3))
    energies, worst_rise = _energy_trace(phys, 0.6)
    assert worst_rise < 1e-9 * energies[0]
    kinds = [k for k, _ in phys.events]
    assert kinds[:2] == ["contact", "contact_lost"] and "collision" in kinds
    assert abs(phys.omega[1]) > 3.0                 # the off-axis push spun it up


def test_dropped_tip_first_on_a_floor_never_gains_energy():
    # an upward-facing plane 2 m above the ground; the vehicle upside down so the tip is below
    m = mission(surface={"kind": "plane", "point_ned_m": (0.0, 0.0, -2.0),
                         "normal_ned": (0.0, 0.0, -1.0), "friction_coefficient": 0.5})
    phys = Physics(m)
    phys.reset((0.0, 0.0, -2.0 - 0.3 - 0.2), FLIPPED, vel=(0.5, 0.0, 0.0))
    energies, worst_rise = _energy_trace(phys, 0.5)
    assert worst_rise < 1e-9 * energies[0]
    assert any(k == "contact" for k, _ in phys.events)
    assert energies[-1] < energies[0] - 0.05


def test_impact_on_a_sphere_never_gains_energy_and_pushes_radially():
    m = mission(surface={"kind": "sphere", "center_ned_m": (2.0, 0.0, -5.0), "radius_m": 0.5})
    phys = Physics(m)
    # tip 5 cm outside the sphere, off-centre, moving at it
    phys.reset((2.0 - 0.5 - 0.35 - 0.05, 0.1, -5.0 + 0.3), LEVEL, vel=(1.5, 0.0, 0.0))
    seen = {"contact": 0}

    def check(p):
        if p.in_contact:
            seen["contact"] += 1
            y = p.tip_ned_m
            c = m.surface.center_ned_m
            radial = [y[i] - c[i] for i in range(3)]
            rn = norm(radial)
            assert p.normal_ned == pytest.approx([x / rn for x in radial], abs=1e-12)
            assert p.h_m == pytest.approx(rn - 0.5, abs=1e-12)

    energies = [phys.mechanical_energy_j()]
    run(phys, 0.4, 0.0, each=lambda p: (check(p), energies.append(p.mechanical_energy_j())))
    assert seen["contact"] > 5
    assert max(energies[i + 1] - energies[i] for i in range(len(energies) - 1)) < 1e-9 * energies[0]


def test_stiff_contact_is_substepped_and_stays_passive():
    m = mission(surface={"stiffness_n_m": 2e5, "damping_n_s_m": 200.0})
    phys = Physics(m)
    phys.reset((1.0 - math.hypot(0.35, 0.3) - 0.01, 0.0, -5.0), ALIGNED, vel=(2.0, 0.0, 0.0))
    subs = []
    energies = [phys.mechanical_energy_j()]

    def rec(p):
        subs.append(p.substeps)
        energies.append(p.mechanical_energy_j())

    run(phys, 0.2, 0.0, each=rec)
    assert max(subs) > 4
    assert max(energies[i + 1] - energies[i] for i in range(len(energies) - 1)) < 1e-9 * energies[0]
    assert all(math.isfinite(c) for c in phys.vel + phys.omega)
    assert phys.vel[0] < 0.0


def test_default_wall_push_needs_no_substeps():
    m = Mission()
    mg = m.vehicle.mass_kg * G_M_S2
    phys = _pushed_against_wall(m, 6.0)
    subs = []
    run(phys, 1.0, mg, level_torque, each=lambda p: subs.append(p.substeps))
    assert phys.in_contact and subs[-500:] == [1] * 500


# ------------------------------------------------------------------ ground

def test_sits_on_the_ground_stably_for_5_s():
    m = Mission()
    phys = Physics(m)                      # start = ground: level at rest on the feet
    mg = m.vehicle.mass_kg * G_M_S2
    assert phys.landed and phys.on_ground and phys.feet_in_contact == 4
    flags = []
    run(phys, 5.0, 0.0, each=lambda p: flags.append((p.landed, p.substeps)))
    assert all(landed for landed, _ in flags)
    assert all(n == 1 for _, n in flags)              # no substeps needed at rest
    assert phys.pos[2] == pytest.approx(-m.vehicle.landing_gear_height_m
                                        + mg / (4 * m.ground.stiffness_n_m), abs=1e-9)
    assert norm(phys.vel) < 1e-9 and norm(phys.omega) < 1e-9
    assert phys.quat == pytest.approx([1.0, 0.0, 0.0, 0.0], abs=1e-12)
    assert phys.ground_force_ned_n == pytest.approx([0.0, 0.0, -mg], abs=1e-6)
    assert phys.specific_force_frd_m_s2 == pytest.approx([0.0, 0.0, -G_M_S2], abs=1e-6)
    assert phys.events == [] and not phys.collision


def test_small_drop_settles_on_the_feet_without_events():
    m = Mission()
    phys = Physics(m)
    phys.reset((0.0, 0.0, phys.ground_rest_z_m - 0.05), (0.9998, 0.02, -0.01, 0.0),
               vel=(0.1, 0.0, 0.5))
    run(phys, 3.0, 0.0)
    assert phys.landed and phys.feet_in_contact == 4
    assert phys.pos[2] == pytest.approx(phys.ground_rest_z_m, abs=1e-6)
    assert abs(phys.quat[1]) < 1e-6 and abs(phys.quat[2]) < 1e-6
    assert phys.events == []


def test_thrust_above_weight_lifts_off_and_below_weight_does_not():
    m = Mission()
    mg = m.vehicle.mass_kg * G_M_S2
    phys = Physics(m)
    run(phys, 1.0, 0.95 * mg)
    assert phys.landed
    assert phys.pos[2] == pytest.approx(-0.1 + 0.05 * mg / (4 * m.ground.stiffness_n_m),
                                        abs=1e-6)
    phys = Physics(m)
    run(phys, 0.5, 1.2 * mg)
    assert not phys.on_ground and not phys.landed
    v_half = phys.vel[2]
    run(phys, 0.5, 1.2 * mg)
    assert phys.vel[2] - v_half == pytest.approx(-0.2 * G_M_S2 * 0.5, abs=1e-9)   # 0.2 g up
    # about 0.2 g / 2 * 1 s^2 = 0.98 m, plus the push of the released landing-gear springs
    assert -0.1 - 1.05 < phys.pos[2] < -0.1 - 0.95
    assert phys.events == []


def test_ground_friction_stops_a_sliding_vehicle():
    m = Mission()
    phys = Physics(m)
    phys.reset((0.0, 0.0, phys.ground_rest_z_m), LEVEL, vel=(1.0, 0.0, 0.0))
    run(phys, 2.0, 0.0)
    mu = m.ground.friction_coefficient
    # Coulomb deceleration mu g: stops after v^2 / (2 mu g) = 6.4 cm (feet pitch a little)
    assert phys.pos[0] == pytest.approx(1.0 / (2 * mu * G_M_S2), rel=0.15)
    assert phys.landed and norm(phys.vel) < 1e-3


def test_fast_descent_makes_exactly_one_hard_landing():
    m = Mission()
    phys = Physics(m)
    phys.reset((0.0, 0.0, -0.6), LEVEL, vel=(0.0, 0.0, 4.0))
    run(phys, 2.0, 0.0)
    kinds = [k for k, _ in phys.events]
    assert kinds == ["hard_landing"]
    text = phys.events[0][1]
    speed = float(text.split("at ")[1].split(" m/s")[0])
    assert speed == pytest.approx(math.sqrt(4.0 ** 2 + 2 * G_M_S2 * 0.5), abs=0.05)
    assert phys.landed and not phys.collision


def test_gentle_descent_is_no_hard_landing():
    phys = Physics(Mission())
    phys.reset((0.0, 0.0, -0.15), LEVEL, vel=(0.0, 0.0, 1.0))
    run(phys, 1.0, 0.0)
    assert phys.events == [] and phys.landed


def test_upside_down_on_the_ground_is_one_collision():
    phys = Physics(Mission())
    phys.reset((0.0, 0.0, -0.3), FLIPPED)
    flags = []
    run(phys, 2.0, 0.0, each=lambda p: flags.append(p.collision))
    assert [k for k, _ in phys.events] == ["collision"]
    assert "ground" in phys.events[0][1]
    assert flags[-1] and not phys.on_ground
    # at rest on the arm ends and the tool tip (the tool points down now): the ground carries
    # the weight through both, and the tip is at the ground, not through it
    w = 1.5 * G_M_S2
    assert phys.ground_force_ned_n[2] + phys.contact_force_ned_n[2] == pytest.approx(-w, rel=1e-4)
    assert phys.contact_force_ned_n[2] < -0.1 * w
    assert 0.0 < phys.tip_ned_m[2] < 0.01


@pytest.mark.parametrize("com_x, hits", [(0.85, True), (0.75, False)])
def test_body_sphere_near_the_wall_is_a_collision(com_x, hits):
    m = Mission()
    phys = Physics(m)
    # the tool points away from the wall; drift 0.1 m toward the wall in 0.5 s
    phys.reset((com_x - 0.1, 0.0, -2.0), YAW_180, vel=(0.2, 0.0, 0.0))
    run(phys, 0.5, m.vehicle.mass_kg * G_M_S2)
    assert phys.pos[0] == pytest.approx(com_x, abs=1e-9)
    assert phys.collision is hits
    assert not phys.in_contact
    if hits:
        assert phys.events and phys.events[0][0] == "collision" and "surface" in phys.events[0][1]
    else:
        assert phys.events == []


@pytest.mark.parametrize("mu", [0.0, 0.5])
def test_the_body_is_stopped_by_the_wall_not_passed_through(mu):
    """Issue 14: the surface pushes on the body's contact points (arm ends, centre of mass), not
    only on the tool tip. Drifting into the wall tool-first-away, the vehicle bounces off it."""
    m = mission(surface={"friction_coefficient": mu})
    phys = Physics(m)
    wall_x = 1.0
    phys.reset((0.7, 0.0, -2.0), YAW_180, vel=(1.0, 0.2, 0.0))
    deepest, pushed = [-1.0], [0.0]

    def each(p):
        r = p.rotation()
        for b in p.arm_ends_frd_m + ((0.0, 0.0, 0.0),):
            deepest[0] = max(deepest[0], p.pos[0] + sum(r[0][k] * b[k] for k in range(3)) - wall_x)
        pushed[0] = min(pushed[0], p.body_contact_force_ned_n[0])

    energies = [phys.mechanical_energy_j()]
    run(phys, 0.6, 0.0, each=lambda p: (each(p), energies.append(p.mechanical_energy_j())))
    rises = max(energies[i + 1] - energies[i] for i in range(len(energies) - 1))
    assert rises < 1e-9 * energies[0]                         # passive
    assert pushed[0] < -5.0                                   # the wall pushed the body back (-x)
    assert 0.0 < deepest[0] < 0.03                            # the springs gave a little
    assert phys.vel[0] < 0.0                                  # bounced
    assert phys.pos[0] < wall_x - m.vehicle.arm_radius_m + 0.03
    assert [k for k, _ in phys.events][:1] == ["collision"]
    assert not any(k == "contact" for k, _ in phys.events)    # the tip never touched


def test_the_tool_tip_is_stopped_by_the_ground_and_the_sensor_feels_it():
    """Issue 14: the tip does not pass through the ground. A tool below the feet lands first."""
    m = mission(tool={"tip_offset_frd_m": (0.0, 0.0, 0.35)})
    phys = Physics(m)
    phys.reset((0.0, 0.0, -0.6), LEVEL)
    tip_z, sensed = [], []
    energies = [phys.mechanical_energy_j()]

    def each(p):
        tip_z.append(p.tip_ned_m[2])
        sensed.append(p.contact_force_frd_n[2])
        energies.append(p.mechanical_energy_j())

    run(phys, 0.5, 0.0, each=each)
    assert max(energies[i + 1] - energies[i] for i in range(len(energies) - 1)) \
        < 1e-9 * energies[0]
    assert 0.0 < max(tip_z) < 0.05                            # touched, did not sink through
    assert min(sensed) < -5.0                                 # the F/T sensor felt the ground push
    assert phys.pos[2] < -0.3                                 # the CoM stayed above the tip
    assert not any(k == "contact" for k, _ in phys.events)    # the ground is not the work surface


def test_resting_on_the_feet_the_ground_carries_the_weight_and_the_surface_nothing():
    phys = Physics(Mission())
    run(phys, 1.0, 0.0)
    w = Mission().vehicle.mass_kg * G_M_S2
    assert phys.ground_force_ned_n == pytest.approx((0.0, 0.0, -w), abs=1e-6)
    assert list(phys.body_contact_force_ned_n) == [0.0, 0.0, 0.0]
    assert list(phys.contact_force_ned_n) == [0.0, 0.0, 0.0]


def test_initial_state_follows_the_mission_start():
    m = mission(plant={"start": "hover", "start_position_ned_m": (1.0, -2.0, -3.0),
                       "start_yaw_rad": 0.5})
    phys = Physics(m)
    assert phys.pos == [1.0, -2.0, -3.0]
    assert phys.quat == pytest.approx([math.cos(0.25), 0.0, 0.0, math.sin(0.25)])
    assert not phys.on_ground and not phys.landed
    ground = Physics(mission(plant={"start_position_ned_m": (1.0, -2.0, 0.0)}))
    assert ground.pos == pytest.approx([1.0, -2.0, ground.ground_rest_z_m])
    assert ground.landed and ground.events == []


def test_reset_clears_events_and_actuators():
    phys = Physics(Mission())
    phys.reset((0.0, 0.0, -0.6), LEVEL, vel=(0.0, 0.0, 4.0))
    run(phys, 0.5, 10.0)
    assert phys.events
    phys.reset((0.0, 0.0, -3.0), (2.0, 0.0, 0.0, 0.0))
    assert phys.events == [] and phys.thrust_n == 0.0 and phys.quat == [1.0, 0.0, 0.0, 0.0]
    assert not phys.on_ground and not phys.collision


def test_tilted_plane_contact_matches_the_surface_model():
    # a sloped plane exercises the inlined plane formula against mission.surfaces' h_n
    m = mission(surface={"kind": "plane", "point_ned_m": (1.0, 0.0, -1.0),
                         "normal_ned": (-1.0, 0.3, -0.5)})
    phys = Physics(m)
    phys.reset((0.3, 0.1, -1.2), (0.98, 0.05, -0.1, 0.15), vel=(1.0, -0.3, -0.5))
    h_n = phys.surface.h_n
    touched = 0
    for _ in range(400):
        phys.step(0.0, (0.0, 0.0, 0.0), DT)
        h, *n = h_n(*phys.tip_ned_m)
        assert phys.h_m == pytest.approx(h, abs=1e-12)
        assert phys.normal_ned == pytest.approx(n, abs=1e-12)
        f = phys.contact_force_ned_n
        fh = sum(f[i] * n[i] for i in range(3))
        assert fh >= 0.0                                  # never pulls
        if phys.in_contact and fh > 0.0:
            touched += 1
        elif not phys.in_contact:
            assert f == [0.0, 0.0, 0.0]
    assert touched > 5


def test_with_px4_the_rotors_bound_the_torque_not_max_torque_nm():
    """rate_controller = px4: the motors in [0, 1] bound the torque (sitl_plant.px4), so the
    physics' clamp is the rotors' reach, above [vehicle] max_torque_nm."""
    from aerotool.sitl_plant.px4 import rotor_torque_bound_nm
    m = Mission()
    assert m.plant.rate_controller == "px4"
    bound = rotor_torque_bound_nm(m)
    # quad X at the arm ends: two rotors at full thrust on one side, ct (l / sqrt 2) each
    ct, a = m.vehicle.max_thrust_n / 4, m.vehicle.arm_radius_m / math.sqrt(2)
    assert bound[0] == pytest.approx(2 * ct * a) and bound[1] == pytest.approx(2 * ct * a)
    assert bound[2] == pytest.approx(2 * ct * m.vehicle.rotor_km_m)
    phys = Physics(m)
    phys.reset((0.0, 0.0, -5.0), LEVEL)
    phys.step(10.0, (5.0, -5.0, 5.0), DT)
    assert phys.torque_frd_nm == pytest.approx([bound[0], -bound[1], bound[2]], rel=1e-6)


def test_a_clamped_command_is_counted_and_reported_once_per_axis():
    m = mission()
    phys = Physics(m)
    phys.reset((0.0, 0.0, -5.0), LEVEL)
    for _ in range(3):
        phys.step(100.0, (0.0, 5.0, 0.0), DT)
    sat = phys.saturation_steps
    assert sat["saturated_steps_thrust"] == 3 and sat["saturated_steps_pitch"] == 3
    assert sat["saturated_steps_roll"] == 0 and sat["saturated_steps_yaw"] == 0
    texts = [t for k, t in phys.events if k == "saturation"]
    assert len(texts) == 2 and any("pitch saturated: 5.000 N m commanded" in t for t in texts)
