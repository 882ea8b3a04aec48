"""The passive decomposition of the three surfaces (THEORY 2.1-2.4, 3.1) against its definitions.

Every closed form is checked against finite differences of the definitions at random points:
Delta_T^T n = 0, Omega Delta = I (Omega = Delta^T), hdot = v_h, Q_l / Q_lh / Q_hl =
m Delta^T Deltadot with Deltadot the derivative of the basis along ydot, B = ((dq_l/dy) Delta_T)^-1, Bdot, and the
planning inverse point(q, h) <-> (q_l, h).
"""

import math
import random

import numpy as np
import pytest

from aerotool.mission.model import Surface
from aerotool.mission.surfaces import Cylinder, Plane, Sphere, make_surface

M = 1.5
EPS = 1e-6


def _surfaces():
    return [
        Plane((1.0, 0.2, -0.5), (-1.0, 0.3, 0.2)),
        Plane((0.0, 0.0, 0.0), (0.0, 0.05, -1.0)),          # near-vertical normal: a = e1 branch
        Sphere((2.0, 0.5, -1.0), 0.5),
        Cylinder((1.5, -0.3, 0.0), 0.4),
    ]


def _random_state(surf, rng):
    """A point near the surface (away from the sphere's poles) and a random velocity."""
    if surf.kind == "plane":
        q = (rng.uniform(-1, 1), rng.uniform(-1, 1))
    elif surf.kind == "sphere":
        q = (rng.uniform(0.4, math.pi - 0.4), rng.uniform(-math.pi, math.pi))
    else:
        q = (rng.uniform(-math.pi, math.pi), rng.uniform(-2, 0))
    y = surf.point(q, rng.uniform(-0.05, 0.4))
    yd = tuple(rng.uniform(-1.0, 1.0) for _ in range(3))
    return y, yd


def _delta(surf, y):
    dec = surf.decompose(y, (0.0, 0.0, 0.0), M)
    return np.column_stack([dec.t1, dec.t2, dec.n])


@pytest.mark.parametrize("surf", _surfaces(), ids=lambda s: s.kind)
def test_decomposition_identities(surf):
    rng = random.Random(42)
    for _ in range(40):
        y, yd = _random_state(surf, rng)
        dec = surf.decompose(y, yd, M)
        D = _delta(surf, y)
        # orthonormal frame, Delta_T^T n = 0, Omega Delta = I with Omega = Delta^T
        assert np.allclose(D[:, :2].T @ D[:, 2], 0.0, atol=1e-12)
        assert np.allclose(D.T @ D, np.eye(3), atol=1e-12)
        # h and n agree with the plant's h_n (n = grad h, |grad h| = 1)
        h, *n = surf.h_n(*y)
        assert dec.h_m == pytest.approx(h, abs=1e-12)
        assert np.allclose(dec.n, n, atol=1e-12)
        grad = [(surf.h_n(*(np.array(y) + EPS * e))[0] - surf.h_n(*(np.array(y) - EPS * e))[0])
                / (2 * EPS) for e in np.eye(3)]
        assert np.allclose(grad, n, atol=1e-7)
        # velocity split: v_l = Delta_T^T ydot, v_h = n^T ydot = hdot (finite difference)
        assert np.allclose(dec.v_l, D[:, :2].T @ yd, atol=1e-12)
        hdot = (surf.h_n(*(np.array(y) + EPS * np.array(yd)))[0]
                - surf.h_n(*(np.array(y) - EPS * np.array(yd)))[0]) / (2 * EPS)
        assert dec.v_h == pytest.approx(hdot, abs=1e-7)
        # Q = m Delta^T Deltadot, Deltadot along ydot by finite differences
        Dd = (_delta(surf, np.array(y) + EPS * np.array(yd))
              - _delta(surf, np.array(y) - EPS * np.array(yd))) / (2 * EPS)
        Q = M * D.T @ Dd
        assert np.allclose(np.array(dec.Q_l), Q[:2, :2], atol=1e-6)
        assert np.allclose(dec.Q_lh, Q[:2, 2], atol=1e-6)
        assert np.allclose(dec.Q_hl, Q[2, :2], atol=1e-6)
        assert abs(Q[2, 2]) < 1e-6                                   # Q_h = 0 (|grad h| = 1)
        # structure: Q_l skew, Q_hl = -Q_lh^T
        Ql = np.array(dec.Q_l)
        assert np.allclose(Ql, -Ql.T, atol=1e-12)
        assert np.allclose(dec.Q_hl, -np.array(dec.Q_lh), atol=1e-12)


@pytest.mark.parametrize("surf", _surfaces(), ids=lambda s: s.kind)
def test_local_coordinates_B_and_Bdot(surf):
    rng = random.Random(7)
    for _ in range(40):
        y, yd = _random_state(surf, rng)
        dec = surf.decompose(y, yd, M)
        assert np.allclose(dec.q_l, surf.q_l(y), atol=1e-12)
        # dq_l/dy by finite differences (angles unwrapped locally)

        def ql(p):
            return np.array(surf.q_l(p))
        J = np.column_stack([(ql(np.array(y) + EPS * e) - ql(np.array(y) - EPS * e)) / (2 * EPS)
                             for e in np.eye(3)])
        Dt = _delta(surf, y)[:, :2]
        n = np.array(dec.n)
        assert np.allclose(J @ n, 0.0, atol=1e-7)              # q_l constant along the normal
        B = np.linalg.inv(J @ Dt)
        assert np.allclose(np.array(dec.B), B, atol=1e-6)
        # v_l = B qdot_l
        qdot = J @ np.array(yd)
        assert np.allclose(np.array(dec.B) @ qdot, dec.v_l, atol=1e-6)
        # Bdot along ydot
        Bp = np.array(surf.decompose(tuple(np.array(y) + EPS * np.array(yd)), yd, M).B)
        Bm = np.array(surf.decompose(tuple(np.array(y) - EPS * np.array(yd)), yd, M).B)
        assert np.allclose(np.array(dec.Bdot), (Bp - Bm) / (2 * EPS), atol=1e-6)


@pytest.mark.parametrize("surf", _surfaces(), ids=lambda s: s.kind)
def test_point_is_the_inverse_of_q_l_and_h(surf):
    rng = random.Random(3)
    for _ in range(30):
        y, _ = _random_state(surf, rng)
        q = surf.q_l(y)
        h = surf.h_n(*y)[0]
        assert np.allclose(surf.point(q, h), y, atol=1e-12)
        n, t1, t2 = surf.frame(q)
        dec = surf.decompose(y, (0.0, 0.0, 0.0), M)
        assert np.allclose(n, dec.n, atol=1e-12)
        assert np.allclose(t1, dec.t1, atol=1e-12) and np.allclose(t2, dec.t2, atol=1e-12)
        on = surf.point(q)
        assert surf.h_n(*on)[0] == pytest.approx(0.0, abs=1e-12)


def test_plane_basis_and_coordinates_of_the_default_wall():
    s = make_surface(Surface())                      # wall north = 1 m, normal -e1 (free side)
    assert s.t1 == pytest.approx((0.0, 1.0, 0.0))    # east
    assert s.t2 == pytest.approx((0.0, 0.0, -1.0))   # up
    dec = s.decompose((0.7, 0.2, -1.3), (0.1, 0.2, 0.3), M)
    assert dec.h_m == pytest.approx(0.3)
    assert dec.q_l == pytest.approx((0.2, 1.3))      # q_l = Delta_T^T (y - p)
    assert dec.v_l == pytest.approx((0.2, -0.3)) and dec.v_h == pytest.approx(-0.1)


def test_sphere_centripetal_term():
    """Q_hl v_l = -m |v_l|^2 / rho (THEORY 2.4)."""
    s = Sphere((0.0, 0.0, 0.0), 1.0)
    dec = s.decompose((0.0, 1.2, 0.3), (0.4, -0.1, 0.2), M)
    rho = math.hypot(1.2, 0.3)
    qv = dec.Q_hl[0] * dec.v_l[0] + dec.Q_hl[1] * dec.v_l[1]
    assert qv == pytest.approx(-M * (dec.v_l[0] ** 2 + dec.v_l[1] ** 2) / rho, rel=1e-12)
    assert qv < 0.0


def test_h_n_kept_for_the_plant():
    """h_n and make_surface are unchanged: plain floats, signed distance toward the free side."""
    p = make_surface(Surface(kind="plane", point_ned_m=(1.0, 0.0, 0.0), normal_ned=(-1.0, 0, 0)))
    assert p.h_n(0.7, 0.0, -1.0) == pytest.approx((0.3, -1.0, 0.0, 0.0))
    sp = make_surface(Surface(kind="sphere", center_ned_m=(0.0, 0.0, 0.0), radius_m=0.5))
    assert sp.h_n(0.0, 0.0, 0.0) == (-0.5, 0.0, 0.0, -1.0)
    assert sp.h_n(0.0, 2.0, 0.0) == pytest.approx((1.5, 0.0, 1.0, 0.0))
    cy = make_surface(Surface(kind="cylinder", center_ned_m=(1.0, 1.0, 5.0), radius_m=0.5))
    assert cy.h_n(1.0, 3.0, -7.0) == pytest.approx((1.5, 0.0, 1.0, 0.0))
    assert all(type(v) is float for v in cy.h_n(1.0, 3.0, -7.0))
