"""(13)'s integral (`[controller] tangential_ki`) against an autopilot estimate's tilt error.

Through real PX4 (issue 20) EKF2's attitude carried the simulator IMU's accelerometer bias as a
~0.9 mrad tilt about the roll axis, which the paper's (13) (k = 4 N/m, no integral) turned into a
4-6 mm offset along the slide (docs/DEVNOTES.md). Here the ideal plant of tests/ideal_plant.py
flies the default mission with the same kind of error put into the samples the offboard gets
(its attitude rolled by a constant angle, the truth untouched): the paper's gains keep an offset
of about lambda delta / k, wall.toml's (k 16, b 8, k_i 4) take it out. No PX4 needed.
"""

import dataclasses
import math

import numpy as np
import pytest

from aerotool.mission.model import default_mission_path, load_mission
from aerotool.offboard import control as C
from aerotool.offboard import rules as RU
from aerotool.offboard.core import OffboardCore, Sample
from aerotool.mission.surfaces import make_surface

from ideal_plant import IdealPlant, fly
from paper_loop import paper_loop

TILT_RAD = 2e-3          # the estimate's roll error (PX4 measured ~0.9 mrad: doubled for margin)


def test_the_integral_accumulates_with_anti_windup():
    assert RU.tangential_integral(0.0, 0.01, 10_000.0, 1.0) == pytest.approx(1e-4)
    assert RU.tangential_integral(0.5, 0.01, 10_000.0, 0.5) == 0.5        # held at the limit
    assert RU.tangential_integral(-0.5, -1.0, 10_000.0, 0.5) == -0.5
    assert RU.tangential_integral(0.2, math.nan, 10_000.0, 0.5) == 0.2    # no error: no update
    assert RU.tangential_integral(0.2, 0.3, 0.0, 0.5) == 0.2              # no time: no update


def test_u_l_with_the_integral_closes_the_loop_with_it():
    """(11) with u_l of (13) and k_i I_q: m e'' + b e' + k e + k_i I_q = 0 in q (plane and a
    sphere's angle coordinates)."""
    import random
    rng = random.Random(5)
    m, k, b = 1.5, 16.0, 8.0
    for cfg in (dict(kind="plane", point_ned_m=(1.0, 0.0, 0.0), normal_ned=(-1.0, 0.2, 0.1)),
                dict(kind="sphere", center_ned_m=(1.5, 0.0, -1.3), radius_m=0.5)):
        from aerotool.mission.model import Surface
        surf = make_surface(Surface(**cfg))
        for _ in range(20):
            y = surf.point((rng.uniform(0.6, 1.4), rng.uniform(-1, 1)), rng.uniform(0, 0.2))
            dec = surf.decompose(y, tuple(rng.uniform(-1, 1) for _ in range(3)), m)
            q_d = tuple(a + rng.uniform(-0.1, 0.1) for a in dec.q_l)
            qd_d = (rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5))
            qdd_d = (rng.uniform(-1, 1), rng.uniform(-1, 1))
            f_l = (rng.uniform(-2, 2), rng.uniform(-2, 2))
            kiI = (rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5))
            u_l = np.array(C.tangential_u_l(dec, q_d, qd_d, qdd_d, f_l, m, k, b,
                                            (False, False), kiI))
            B, Bd = np.array(dec.B), np.array(dec.Bdot)
            vl = np.array(dec.v_l)
            vdot = (u_l + np.array(f_l) - np.array(dec.Q_l) @ vl
                    - np.array(dec.Q_lh) * dec.v_h) / m
            qdot = np.linalg.solve(B, vl)
            qdd = np.linalg.solve(B, vdot - Bd @ qdot)
            e = np.array(dec.q_l) - np.array(q_d)
            res = (m * (qdd - np.array(qdd_d)) + b * (qdot - np.array(qd_d)) + k * e
                   + np.array(kiI))
            assert np.allclose(res, 0.0, atol=1e-9)
            # and without it, (13) as before
            u0 = np.array(C.tangential_u_l(dec, q_d, qd_d, qdd_d, f_l, m, k, b))
            assert np.allclose(u_l - u0, -(B @ np.array(kiI)), atol=1e-12)


class TiltedEstimate(IdealPlant):
    """The ideal plant whose samples carry an estimator's constant roll error (the attitude the
    offboard gets is the truth rotated by `tilt_rad` about body x); physics and the force sensor
    are the truth."""

    tilt_rad = 0.0

    def sample(self) -> Sample:
        s = super().sample()
        h = 0.5 * self.tilt_rad
        q = s.quaternion_wxyz
        dq = (math.cos(h), math.sin(h), 0.0, 0.0)
        w0, x0, y0, z0 = q
        w1, x1, y1, z1 = dq
        qe = (w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1, w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1,
              w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1, w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1)
        return dataclasses.replace(s, quaternion_wxyz=qe)


def _mean_offset_mm(controller: dict, tilt_rad: float):
    """The mean and RMS of q_l1 - q_d1 (along the slide; the truth's tip, mm) over the last 6 s
    of the push, the default mission's sine slide held still (so the offset is the bias's)."""
    m = paper_loop(load_mission(default_mission_path()))
    m = m.replace("controller", **controller).replace(
        "task", trajectory_amplitude_q=(0.0, 0.0)).replace("vehicle", drag_n_s_m=0.0)
    core = OffboardCore(m)
    plant = TiltedEstimate(m, seed=3)
    plant.tilt_rad = tilt_rad
    surf = make_surface(m.surface)
    d = m.tool.tip_offset_frd_m
    rec = []

    def on(s, o, p):
        st = o.status
        if st["phase"] == "force" and st["q_d_m"][0] is not None:
            R = C.quat_to_rot(p.q)
            y, _ = C.tip_state(p.x, p.v, R, p.w, d)
            rec.append((st["t_s"], surf.q_l(y)[0] - st["q_d_m"][0]))
    fly(core, plant, 60.0, on_step=on)
    r = np.array(rec)
    last = r[r[:, 0] > r[-1, 0] - 6.0, 1]
    return 1e3 * float(last.mean()), 1e3 * float(np.sqrt(np.mean(last ** 2)))


@pytest.mark.flight
def test_the_integral_takes_out_an_estimate_tilt_offset():
    paper = dict(tangential_k=4.0, tangential_b=4.0, tangential_ki=0.0)
    mean_p, _ = _mean_offset_mm(paper, TILT_RAD)
    # the offset is the tilt's: lambda delta / k along the slide (lambda ~ 15.6 N at the push)
    assert 4.0 < abs(mean_p) < 12.0, mean_p
    wall = load_mission(default_mission_path()).controller
    assert wall.tangential_ki > 0.0             # the default mission flies with the integral
    ours = dict(tangential_k=wall.tangential_k, tangential_b=wall.tangential_b,
                tangential_ki=wall.tangential_ki)
    mean_o, rms_o = _mean_offset_mm(ours, TILT_RAD)
    assert abs(mean_o) < 0.15 * abs(mean_p), (mean_o, mean_p)   # k 16 alone: 0.31
    assert rms_o < 1.0, rms_o
