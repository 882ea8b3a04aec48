"""offboard.kernels (numba) against the plain-Python reference (offboard.control, offboard.core,
mission.surfaces, mission.trajectories): the same numbers, function by function and step by step.
"""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from mission.model import default_mission_path, load_mission
from mission.surfaces import make_surface
from mission.trajectories import make_trajectory
from offboard import control as C
from offboard import core as OC
from offboard import kernels as K
from offboard.core import OffboardCore

from ideal_plant import IdealPlant, fly

BASE = load_mission(default_mission_path())
RNG = random.Random(11)


def _rand(a=-2.0, b=2.0):
    return RNG.uniform(a, b)


def _quat():
    q = [RNG.gauss(0.0, 1.0) for _ in range(4)]
    n = math.sqrt(sum(c * c for c in q))
    return tuple(c / n for c in q)


def _mission(**changes):
    m = BASE
    for section, kw in changes.items():
        m = m.replace(section, **kw)
    return m


# ------------------------------------------------------------------ the pure functions

def test_rotation_helpers_are_the_references():
    for _ in range(2000):
        q = _quat()
        if RNG.random() < 0.3:
            q = tuple(c * 1.01 for c in q)          # not unit: the renormalising branch
        R = C.quat_to_rot(q)
        assert K.quat_to_rot(*q) == R
        assert K.euler_zyx(R) == C.euler_zyx(R)
        assert K.tilt_rad(R) == C.tilt_rad(R)
        a = _rand(-20.0, 20.0)
        assert K.wrap_pi(a) == C.wrap_pi(a)
        v = (_rand(), _rand(), _rand())
        assert K.mat_vec(R, *v) == C.mat_vec(R, v)


def test_laws_and_decoding_are_the_references():
    d1, d3, al = C.sigma_consts((0.35, 0.0, -0.3))
    for _ in range(2000):
        R = C.quat_to_rot(_quat())
        w = (_rand(), _rand(), _rand())
        u = (_rand(-20, 20), _rand(-20, 20), _rand(-20, 20))
        assert K.decode(R, *w, *u, d1, d3, al, 1.5, 9.81) == C.decode(R, w, u, d1, d3, al, 1.5,
                                                                       9.81)
        nu = C.omega_to_nu(d1, d3, al, w)
        assert K.omega_to_nu(d1, d3, al, *w) == nu
        assert K.nu_to_omega(d1, d3, al, *nu) == C.nu_to_omega(d1, d3, al, nu)
        n1d, n2d = _rand(), _rand()
        yaw = _rand(-3, 3)
        assert (K.nu3dot_yaw(R, *w, *nu, n1d, n2d, yaw, d1, d3, al, 10.0, 2.0, 3.0)
                == C.nu3dot_yaw(R, w, nu, n1d, n2d, yaw, d1, d3, al, 10.0, 2.0, 3.0))
        assert (K.nu3dot_stabilize(*nu, n1d, n2d, d1, d3, 2.0, 10.0)
                == C.nu3dot_stabilize(nu, n1d, n2d, d1, d3, 2.0, 10.0))
        p, v = (_rand(), _rand(), _rand()), (_rand(), _rand(), _rand())
        sp, sv, sa = (_rand(), _rand(), _rand()), (_rand(), _rand(), _rand()), \
            (_rand(), _rand(), _rand())
        ref_r, ref_l = C.free_flight(p, v, R, sp, sv, sa, yaw, 1.5, 9.81, 3.0, 3.0, 8.0,
                                     OC.FREE_MAX_TILT_RAD)
        assert K.free_flight(*p, *v, R, *sp, *sv, *sa, yaw, 1.5, 9.81, 3.0, 3.0, 8.0,
                             OC.FREE_MAX_TILT_RAD, 5.0, 5.0) == (*ref_r, ref_l)
        assert K.tip_state(*p, *v, R, *w, 0.35, 0.0, -0.3) == C.tip_state(p, v, R, w,
                                                                          (0.35, 0.0, -0.3))


def test_approach_reference_is_the_reference():
    for _ in range(2000):
        h0, hs, t = _rand(-0.1, 1.0), _rand(-0.05, 0.05), _rand(0.0, 20.0)
        assert (K.approach_reference(h0, hs, t, 6.0, 0.5, 4.8, OC.APPROACH_SPEED_M_S,
                                     OC.CREEP_SPEED_M_S, OC.CREEP_FORCE_FACTOR)
                == OC.approach_reference(h0, hs, t, 6.0, 0.5, 4.8))


def _kernel_params(mission):
    return K.CtrlAccel(OffboardCore(mission, accel=False)).P


@pytest.mark.parametrize("surface", [
    dict(kind="plane", point_ned_m=(1.0, 0.2, -0.3), normal_ned=(-1.0, 0.3, 0.2)),
    dict(kind="sphere", center_ned_m=(1.5, 0.0, -1.3), radius_m=0.5),
    dict(kind="cylinder", center_ned_m=(1.5, 0.0, -1.3), radius_m=0.5),
], ids=["plane", "sphere", "cylinder"])
def test_decomposition_is_the_surface_models(surface):
    m = _mission(surface=surface)
    P = _kernel_params(m)
    surf = make_surface(m.surface)
    c = surface.get("center_ned_m", (0.0, 0.0, 0.0))
    for k in range(2000):
        y = (c[0] + _rand(), c[1] + _rand(), c[2] + _rand())
        if k % 50 == 0:
            y = (c[0], c[1], y[2])                  # on the axis: the guarded branches
        yd = (_rand(), _rand(), _rand())
        d = surf.decompose(y, yd, 1.5)
        flat = (d.h_m, *d.n, *d.t1, *d.t2, *d.v_l, d.v_h, *d.q_l, *d.B[0], *d.B[1],
                *d.Bdot[0], *d.Bdot[1], *d.Q_l[0], *d.Q_l[1], *d.Q_lh, *d.Q_hl)
        assert K.decompose(P, *y, *yd, 1.5) == flat
        assert K.q_l(P, *y) == tuple(surf.q_l(y))


@pytest.mark.parametrize("kind, extra", [
    ("hold", {}), ("line", {}), ("sine", {}), ("circle", {}),
    ("waypoints", {"trajectory_waypoints_q": ((0.1, 0.0), (0.1, 0.1), (0.0, 0.05))}),
])
def test_trajectories_are_the_references(kind, extra):
    task = BASE.task.__class__(**{**BASE.task.__dict__, "trajectory": kind, **extra})
    tr = make_trajectory(task, (0.1, -0.2))
    core = OffboardCore(BASE, accel=False)
    core.traj, core.traj_t0_us = tr, 0
    acc = K.CtrlAccel(core)
    acc.pack(core)
    for t in np.linspace(-1.0, task.force_duration_s + 2.0, 3001):
        (q0, q1), (d0, d1), (a0, a1) = tr.at(float(t))
        assert K.traj_at(acc.S, acc.WP, float(t)) == (q0, q1, d0, d1, a0, a1)


# ------------------------------------------------------------------ whole runs

def _same_outputs(a, b):
    assert len(a) == len(b)
    for k, (x, y) in enumerate(zip(a, b)):
        assert (x.rates_sp_frd_rad_s, x.thrust_norm, x.requests, x.events, x.done, x.outcome) \
            == (y.rates_sp_frd_rad_s, y.thrust_norm, y.requests, y.events, y.done, y.outcome), k
        for key, v in x.status.items():
            w = y.status[key]
            if isinstance(v, float) and v != v:
                assert w != w, (k, key)
            elif isinstance(v, list):
                assert all((p == q) or (p != p and q != q) for p, q in zip(v, w)), (k, key)
            else:
                assert v == w, (k, key)


def _fly_both(m, seconds=60.0, on_step=None, plant_kw=None):
    runs = []
    for accel in (False, True):
        core = OffboardCore(m, accel=accel)
        assert core.accelerated == accel
        plant = IdealPlant(m, **(plant_kw or {"force_noise_n": 0.05, "seed": 4}))
        runs.append((fly(core, plant, seconds, on_step=on_step), core))
    return runs


@pytest.mark.parametrize("changes", [
    {},
    {"surface": {"kind": "sphere", "center_ned_m": (1.5, 0.0, -1.3), "radius_m": 0.5},
     "controller": {"nu3_mode": "zero", "internal_damping_1_s": 0.0},
     "task": {"trajectory": "circle", "trajectory_amplitude_q": (0.1, 0.0)}},
    {"surface": {"kind": "cylinder", "center_ned_m": (1.5, 0.0, -1.3), "radius_m": 0.5},
     "controller": {"nu3_mode": "stabilize"},
     "task": {"trajectory": "line", "trajectory_amplitude_q": (0.3, 0.05)}},
], ids=["plane-yaw-sine", "sphere-zero-circle", "cylinder-stabilize-line"])
def test_compiled_steady_steps_give_the_reference_outputs(changes):
    m = _mission(**changes)
    m = m.replace("task", force_duration_s=min(m.task.force_duration_s, 4.0))
    (ref, _c0), (fast, core) = _fly_both(m)
    _same_outputs(ref, fast)
    assert ref[-1].done
    # the compiled step really carried the run: the reference took only the discrete steps
    taken = sum(core._accel.bails.values())
    assert taken < 0.1 * len(fast), core._accel.bails


def test_stale_force_fallback_and_recovery_match_the_reference():
    """The carry-over blend after a stale stream, the warnings and the re-contact."""
    m = _mission(task=dict(force_duration_s=6.0))
    state = {}

    def on(s, o, p):
        for e in o.events:
            if e[1] == "contact" and "tc" not in state:
                state["tc"] = s.t_us
        tc = state.get("tc")
        p.wrench_ok = not (tc is not None and tc + 3_000_000 <= p.t_us < tc + 3_300_000)

    runs = []
    for accel in (False, True):
        state.clear()
        core = OffboardCore(m, accel=accel)
        runs.append(fly(core, IdealPlant(m, force_noise_n=0.05, seed=4), 60.0, on_step=on))
    _same_outputs(*runs)
    names = [e[1] for o in runs[1] for e in o.events]
    assert "force_stale" in names and "contact_lost" in names


def test_sync_gives_the_attributes_back():
    m = _mission()
    (_ref, c0), (_fast, c1) = _fly_both(m, seconds=14.0)     # stop inside the force phase
    c1.sync()
    for name in ("t_us", "phase", "law", "omega_d", "wdot_prev", "I_f", "on_since",
                 "off_since", "stale_warned", "h0", "f_d", "u_h_last", "carry_u", "hold_p"):
        a, b = getattr(c0, name), getattr(c1, name)
        assert a == b or (a != a and b != b), name
