"""The controller's one implementation, compiled (numba) against interpreted: the same numbers,
function by function (offboard.control, offboard.rules, mission.surfaces, mission.trajectories)
and step by step (offboard.kernels.ctrl_step, the one step OffboardCore runs, with its supervisor
acting at the reason codes: OffboardCore(accel=True) compiled against accel=False interpreted,
and ctrl_step against its py_func).
"""

from __future__ import annotations

import math
import random

import numba
import numpy as np
import pytest

from aerotool.mission.model import default_mission_path, load_mission
from aerotool.mission.surfaces import make_surface
from aerotool.mission import surfaces as SF
from aerotool.mission import trajectories as TJ
from aerotool.mission.trajectories import make_trajectory
from aerotool.offboard import control as C
from aerotool.offboard import kernels as K
from aerotool.offboard import rules as RU
from aerotool.offboard.core import OffboardCore

from ideal_plant import IdealPlant, fly
from paper_loop import paper_loop

BASE = paper_loop(load_mission(default_mission_path()))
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


# ------------------------------------------------------------------ the one implementation, compiled

def _compiled(fn):
    """fn compiled as offboard.kernels compiles it (its callees registered there)."""
    return numba.njit(fn)


def _same(a, b):
    """Equal numbers (NaN equal to NaN), nested tuples / named tuples."""
    if isinstance(a, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b or (a != a and b != b)


def _check(fn, cases):
    jf = _compiled(fn)
    for args in cases:
        want, got = fn(*args), jf(*args)
        assert _same(got, want), (fn.__name__, args, got, want)


def _vec(n=3, a=-2.0, b=2.0):
    return tuple(_rand(a, b) for _ in range(n))


@pytest.mark.flight
def test_control_laws_compile_to_the_same_numbers():
    d1, d3, al = C.sigma_consts((0.35, 0.0, -0.3))
    surf = make_surface(BASE.surface)
    cases = {k: [] for k in ("rot", "decode", "nu", "yaw", "stab", "ff", "tip", "body", "laws",
                            "laws_i", "fc", "od", "tilt")}
    for k in range(300):
        q = _quat()
        if k % 3 == 0:
            q = tuple(c * 1.01 for c in q)          # not unit: the renormalising branch
        R = C.quat_to_rot(q)
        w, u, nu = _vec(), _vec(a=-20.0, b=20.0), _vec()
        n1d, n2d, yaw = _rand(), _rand(), _rand(-3.0, 3.0)
        cases["rot"].append((q,))
        cases["decode"].append((R, w, u, d1, d3, al, 1.5, 9.81))
        cases["nu"].append((d1, d3, al, w))
        cases["yaw"].append((R, w, nu, n1d, n2d, yaw, d1, d3, al, 10.0, 2.0, 3.0))
        cases["stab"].append((nu, n1d, n2d, d1, d3, 2.0, 10.0))
        cases["ff"].append((_vec(), _vec(), R, _vec(), _vec(), _vec(), yaw, 1.5, 9.81, 3.0, 3.0,
                            8.0, RU.FREE_MAX_TILT_RAD, 5.0, 5.0))
        cases["tip"].append((_vec(), _vec(), R, w, (0.35, 0.0, -0.3)))
        cases["body"].append((R, w, nu, u, k % 3, yaw, d1, d3, al, 1.5, 9.81, 0.5 * (k % 2),
                              10.0, 2.0, 2.0, 3.0,
                              C.tilt_nu(R, w, d1, d3, al) if k % 4 == 1 else nu))
        cases["tilt"].append((R, w, d1, d3, al))
        dec = surf.decompose(_vec(), _vec(), 1.5)
        cases["laws"].append((dec, _vec(2), _vec(2), _vec(2), _vec(2), 1.5, 4.0, 4.0,
                              (k % 2 == 0, k % 3 == 0)))
        cases["laws_i"].append((dec, _vec(2), _vec(2), _vec(2), _vec(2), 1.5, 16.0, 8.0,
                                (k % 2 == 0, k % 3 == 0), _vec(2)))
        cases["fc"].append((R, _vec(), dec.n, dec.t1, dec.t2))
        cases["od"].append((k % 4 != 0, _vec(), _vec(), w, float(RNG.choice((4000, 60000))),
                            50000.0))
    _check(C.quat_to_rot, cases["rot"])
    _check(C.euler_zyx, [(C.quat_to_rot(a[0]),) for a in cases["rot"]])
    _check(C.tilt_rad, [(C.quat_to_rot(a[0]),) for a in cases["rot"]])
    _check(C.wrap_pi, [(_rand(-20.0, 20.0),) for _ in range(300)])
    _check(C.decode, cases["decode"])
    _check(C.omega_to_nu, cases["nu"])
    _check(C.nu_to_omega, cases["nu"])
    _check(C.nu3dot_yaw, cases["yaw"])
    _check(C.nu3dot_stabilize, cases["stab"])
    _check(C.free_flight, cases["ff"])
    _check(C.tip_state, cases["tip"])
    _check(C.body_command, cases["body"])
    _check(C.tilt_nu, cases["tilt"])
    _check(C.tangential_u_l, cases["laws"])
    _check(C.tangential_u_l, cases["laws_i"])
    _check(C.force_components, cases["fc"])
    _check(C.omega_d_next, cases["od"])


def test_core_rules_compile_to_the_same_numbers():
    _check(RU.approach_reference, [(_rand(-0.1, 1.0), _rand(-0.05, 0.05), _rand(0.0, 20.0), 6.0,
                                    0.5, 4.8) for _ in range(500)])
    _check(RU.minjerk_progress, [(float(RNG.randrange(0, 5_000_000)), 1e6, 2.5)
                                 for _ in range(500)])
    _check(RU.force_ramp, [(float(RNG.randrange(0, 3_000_000)), 5e5, RNG.choice((0.0, 1.0)),
                            _rand(0.0, 6.0), 6.0) for _ in range(500)])
    _check(RU.force_integral, [(_rand(-1, 1), RNG.choice((_rand(0, 9), math.nan)), 6.0,
                                RNG.choice((0.0, 4000.0)), 0.5) for _ in range(500)])
    _check(RU.tangential_integral, [(_rand(-1, 1), RNG.choice((_rand(-0.1, 0.1), math.nan)),
                                     RNG.choice((0.0, 4000.0, 10000.0)), 0.3)
                                    for _ in range(500)])
    _check(RU.carry_blend, [(RNG.choice((0.0, _rand())), float(RNG.randrange(0, 2_000_000)), 0.0,
                             RNG.choice((0.0, 1.0))) for _ in range(500)])


@pytest.mark.parametrize("surface", [
    dict(kind="plane", point_ned_m=(1.0, 0.2, -0.3), normal_ned=(-1.0, 0.3, 0.2)),
    dict(kind="sphere", center_ned_m=(1.5, 0.0, -1.3), radius_m=0.5),
    dict(kind="cylinder", center_ned_m=(1.5, 0.0, -1.3), radius_m=0.5),
], ids=["plane", "sphere", "cylinder"])
def test_decomposition_compiles_to_the_same_numbers(surface):
    surf = make_surface(_mission(surface=surface).surface)
    c = surface.get("center_ned_m", (0.0, 0.0, 0.0))
    ys = []
    for k in range(1000):
        y = (c[0] + _rand(), c[1] + _rand(), c[2] + _rand())
        if k % 50 == 0:
            y = (c[0], c[1], y[2])                  # on the axis: the guarded branches
        ys.append(y)
    g = surf.geometry()
    _check(SF.decompose_at, [(surf.code, g, y, _vec(), 1.5) for y in ys])
    _check(SF.q_l_at, [(surf.code, g, y) for y in ys])
    assert all(SF.q_l_at(surf.code, g, y) == surf.q_l(y) for y in ys)


@pytest.mark.parametrize("kind, extra", [
    ("hold", {}), ("line", {}), ("sine", {}), ("circle", {}),
    ("waypoints", {"trajectory_waypoints_q": ((0.1, 0.0), (0.1, 0.1), (0.0, 0.05))}),
])
@pytest.mark.flight
def test_trajectories_compile_to_the_same_numbers(kind, extra):
    task = BASE.task.__class__(**{**BASE.task.__dict__, "trajectory": kind, **extra})
    tr = make_trajectory(task, (0.1, -0.2))
    wp = np.zeros((K.MAX_WAYPOINTS, 2))             # the kernel's waypoint array
    for i, w in enumerate(tr.waypoints):
        wp[i] = w
    ts = [float(t) for t in np.linspace(-1.0, task.force_duration_s + 2.0, 1001)]
    _check(TJ.shape_at, [(tr.shape, wp, len(tr.waypoints), t) for t in ts])
    assert all(TJ.shape_at(tr.shape, wp, len(tr.waypoints), t) == tr.at(t) for t in ts)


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
@pytest.mark.flight
def test_compiled_steady_steps_give_the_reference_outputs(changes):
    m = _mission(**changes)
    m = m.replace("task", force_duration_s=min(m.task.force_duration_s, 4.0))
    (ref, _c0), (fast, core) = _fly_both(m)
    _same_outputs(ref, fast)
    assert ref[-1].done
    # the supervisor acted only at the discrete steps
    taken = sum(core.bails.values())
    assert taken < 0.1 * len(fast), core.bails


def test_every_reason_code_has_its_supervisor_action():
    """Each Y_* code the kernel returns is handled by OffboardCore._handle (or by step: the
    duplicate sample), and the codes are distinct."""
    import inspect

    codes = {n: v for n, v in vars(K).items() if n.startswith("Y_")}
    assert len(set(codes.values())) == len(codes)
    step_src = inspect.getsource(OffboardCore.step)
    handle_src = inspect.getsource(OffboardCore._handle)
    missing = [n for n in codes if f"KN.{n}" not in handle_src and f"KN.{n}" not in step_src]
    assert not missing, missing


@pytest.mark.flight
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


@pytest.mark.flight
def test_the_named_state_is_the_same_compiled_and_interpreted():
    """No copy to sync: the supervisor and the step share one state record (offboard.kernels
    STATE), a numpy table's row compiled and a __slots__ object interpreted, equal field by
    field."""
    m = _mission()
    (_ref, c0), (fast, c1) = _fly_both(m, seconds=14.0)      # stop inside the force phase
    assert c1.phase == "force" and c0.phase == "force"
    assert isinstance(c1.tables()[0], np.ndarray) and isinstance(c0.tables()[0], list)
    assert c1.state.f_d == c1.tables()[0][0].f_d        # the view is the step's own row
    assert c1.t_us == round(fast[-1].status["t_s"] * 1e6)       # the last sample's time
    assert c1.f_d == fast[-1].status["force_desired_n"] > 0.0
    for f in K.STATE.fields:
        a, b = getattr(c0.state, f.name), getattr(c1.state, f.name)
        a = list(a) if f.n else [a]
        b = [float(v) for v in b] if f.n else [b.item() if hasattr(b, "item") else b]
        assert all(u == v or (u != u and v != v) for u, v in zip(a, b)), f.name


@pytest.mark.flight
def test_ctrl_step_interpreted_is_ctrl_step_compiled(monkeypatch):
    """The one step, run by numba and interpreted (its py_func): the same outputs."""
    m = _mission(task=dict(force_duration_s=4.0))
    runs = []
    for step in (K.ctrl_step, K.ctrl_step.py_func):
        monkeypatch.setattr(K, "ctrl_step", step)
        core = OffboardCore(m, accel=True)
        runs.append(fly(core, IdealPlant(m, force_noise_n=0.05, seed=4), 60.0))
        assert sum(core.bails.values()) < 0.1 * len(runs[-1])
    _same_outputs(*runs)
    assert runs[0][-1].done


def test_free_flight_reference_and_debounce_compile_to_the_same_numbers():
    _check(RU.minjerk_at, [(_vec(), _vec(), 1e6, 2.5, float(RNG.randrange(0, 5_000_000)))
                           for _ in range(500)])
    _check(RU.debounce, [(RNG.random() < 0.5, float(RNG.randrange(0, 100_000)),
                          RNG.random() < 0.7, float(RNG.randrange(100_000, 200_000)), 40_000.0)
                         for _ in range(500)])


@pytest.mark.flight
def test_the_goto_turn_compiled_gives_the_reference_outputs():
    """Yaw planning: a vehicle starting 30 deg off the wall turns in the go-to (the free-flight
    heading reference, STATE ref_yaw0_rad / ref_yaw_d_rad); both kernels give the same steps, and
    the hybrid phases hold the planned heading (0 here)."""
    m = _mission(plant={"start_yaw_rad": 0.5236}, task={"force_duration_s": 3.0})
    (ref, _c0), (fast, core) = _fly_both(m, plant_kw={"force_noise_n": 0.05, "seed": 4,
                                                      "yaw": 0.5236})
    _same_outputs(ref, fast)
    assert ref[-1].done and ref[-1].outcome == "completed"
    assert core.yaw0 == pytest.approx(0.0, abs=1e-12)
    assert float(core.x.ref_yaw_d_rad) == 0.0            # the hold after the hybrid: no turn
