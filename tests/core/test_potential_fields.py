"""Eqs 8-10: analytic gradients = finite differences; vectorised sums = per-pair loops."""

from __future__ import annotations

import math

import numpy as np
import pytest
from core_reference import attraction_gradient_ref, bump_ref, phi_ref, repulsion_sum_ref
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.core import potential_fields as pf
from guidance.core.light_transmission import near_pairs

B0, C0, RHO0 = 2.0, 0.5, 2.0
A_PAPER = np.array(
    [[0, 1, 1, 1, 1], [0, 0, 0, 0, 1], [0, 1, 0, 0, 1], [0, 0, 0, 0, 1], [0, 0, 0, 0, 0]], float
)
EPS = np.array([[-1.5, 1.5], [-1.5, -1.5], [-3, 1.5], [-3, -1.5], [0, 0]])


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(1e-12, float(np.max(np.abs(b)))))


@settings(max_examples=60, deadline=None)
@given(
    st.floats(0.05, 1.95),  # s = z - d_lim inside the domain
    st.floats(-math.pi, math.pi),
    st.floats(0.3, 2.0),  # d_lim
    st.floats(1.0, 5.0),  # w2
)
def test_obstacle_gradient_equals_finite_difference(s, ang, d_lim, w2) -> None:
    z = d_lim + s
    q = np.array([z * math.cos(ang), z * math.sin(ang)])
    h = 1e-6

    def u(point: np.ndarray) -> float:
        zz = np.array([math.hypot(point[0], point[1])])
        return float(pf.obstacle_potential(zz, np.array([d_lim]), np.array([w2]), B0, C0, RHO0)[0])

    fd = np.array([(u(q + h * e) - u(q - h * e)) / (2 * h) for e in np.eye(2)])
    g, _ = pf.obstacle_gradient(
        np.array([0]),
        q[None, :],
        np.array([z]),
        np.array([d_lim]),
        np.array([w2]),
        B0,
        C0,
        RHO0,
        1,
    )
    assert rel_err(g[0], fd) < 1e-5


@settings(max_examples=60, deadline=None)
@given(st.floats(0.02, 0.88), st.floats(-math.pi, math.pi), st.floats(1.0, 3.0))
def test_inter_uav_gradient_equals_finite_difference(s, ang, w3) -> None:
    d_lim_u, b1, c1, rho1 = 0.3, 1.0, 0.2, 0.9
    z = d_lim_u + s
    q = np.array([z * math.cos(ang), z * math.sin(ang)])
    h = 1e-7

    def u(point: np.ndarray) -> float:
        zz = np.array([math.hypot(*point)])
        return float(
            pf.obstacle_potential(zz, np.array([d_lim_u]), np.array([w3]), b1, c1, rho1)[0]
        )

    fd = np.array([(u(q + h * e) - u(q - h * e)) / (2 * h) for e in np.eye(2)])
    g, _ = pf.obstacle_gradient(
        np.array([0]),
        q[None, :],
        np.array([z]),
        np.array([d_lim_u]),
        np.array([w3]),
        b1,
        c1,
        rho1,
        1,
    )
    assert rel_err(g[0], fd) < 1e-5


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_attraction_gradient_equals_finite_difference(seed) -> None:
    rng = np.random.default_rng(seed)
    q = rng.uniform(-10, 10, size=(5, 2))
    w1 = rng.uniform(1.0, 1.3, size=5)
    grad = pf.attraction_gradient(q, EPS, A_PAPER, w1, 1.0)
    h = 1e-6
    for i in range(5):
        fd = np.zeros(2)
        for k in range(2):
            qp, qm = q.copy(), q.copy()
            qp[i, k] += h
            qm[i, k] -= h
            up = pf.attraction_potential(qp, EPS, A_PAPER, w1, 1.0)[i]
            um = pf.attraction_potential(qm, EPS, A_PAPER, w1, 1.0)[i]
            fd[k] = (up - um) / (2 * h)
        if np.max(np.abs(grad[i])) > 1e-9:
            assert rel_err(grad[i], fd) < 1e-5
        else:
            assert np.max(np.abs(fd)) < 1e-6


def test_c1_form_vanishes_at_the_domain_boundary() -> None:
    s = np.array([RHO0 - 1e-9, RHO0, RHO0 + 0.1])
    assert np.all(np.abs(pf.barrier_potential(s, B0, C0, RHO0)) < 1e-8)
    assert np.all(np.abs(pf.barrier_force(s, B0, C0, RHO0)) < 1e-7)
    # positive and decreasing inside
    inside = np.linspace(0.01, RHO0 - 0.01, 50)
    u = pf.barrier_potential(inside, B0, C0, RHO0)
    assert np.all(u > 0) and np.all(np.diff(u) < 0)


def test_phi_hand_value_and_finite_inside_the_barrier() -> None:
    # phi(s) = (b/c) e^{-s/c} / (1 - e^{-s/c})^2 at s = c: (b/c) e^-1 / (1 - e^-1)^2
    expected = (B0 / C0) * math.exp(-1) / (1 - math.exp(-1)) ** 2
    assert pf.barrier_phi(np.array([C0]), B0, C0)[0] == pytest.approx(expected)
    inside = pf.barrier_force(np.array([0.0, -0.5, -5.0]), B0, C0, RHO0)
    assert np.all(np.isfinite(inside)) and np.all(inside > 0)


def test_vectorised_repulsion_equals_per_pair_reference() -> None:
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.uniform(-6, 6, size=(8, 2))
        centre = rng.uniform(-6, 6, size=(6, 2))
        d_lim = rng.uniform(0.5, 1.5, size=6)
        w2 = rng.uniform(1.0, 4.0, size=8)
        pairs = near_pairs(q, centre, 5.0)
        _, total = pf.obstacle_gradient(
            pairs.i, pairs.d, pairs.z, d_lim[pairs.o], w2[pairs.i], B0, C0, RHO0, 8
        )
        ref = repulsion_sum_ref(q, centre, d_lim, w2, B0, C0, RHO0)
        assert np.allclose(-total, ref, rtol=1e-10, atol=1e-10)


def test_vectorised_attraction_equals_reference() -> None:
    rng = np.random.default_rng(8)
    q = rng.uniform(-5, 5, size=(5, 2))
    w1 = rng.uniform(1, 1.3, size=5)
    assert np.allclose(
        pf.attraction_gradient(q, EPS, A_PAPER, w1, 0.7),
        attraction_gradient_ref(q, EPS, A_PAPER, w1, 0.7),
    )


def test_bump_equals_reference_and_phi_matches() -> None:
    z = np.linspace(0.0, 4.0, 81)
    got = pf.bump(z, 1.25, RHO0)
    assert np.allclose(got, [bump_ref(x, 1.25, RHO0) for x in z])
    s = np.linspace(0.01, 2.0, 30)
    assert np.allclose(pf.barrier_phi(s, B0, C0), [phi_ref(x, B0, C0) for x in s])


def test_unit_normal_is_zero_at_zero_distance() -> None:
    n = pf.unit_normals(np.array([[0.0, 0.0], [3.0, 4.0]]), np.array([0.0, 5.0]))
    assert n[0].tolist() == [0.0, 0.0]
    assert n[1] == pytest.approx([0.6, 0.8])
